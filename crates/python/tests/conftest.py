"""Shared fixtures: a small wiping data set, and the `nullspace` CLI to compare with."""

import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import nullspace as ns

ROOT = pathlib.Path(__file__).resolve().parents[3]

# One simulation shared by the tests: small enough to fit in a second, large enough
# for every learner (3 configurations x 2 surfaces x 60 points = 360 samples).
SIM = dict(configs=3, constraints=2, points=60, noise=0.1, seed=5)


@pytest.fixture(scope="session")
def cli():
    """The `nullspace` binary: $NULLSPACE_CLI (set by .ci/run), else a cargo build."""
    path = os.environ.get("NULLSPACE_CLI")
    if path:
        return path
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.fail("set NULLSPACE_CLI to the nullspace binary (no cargo on PATH to build it)")
    subprocess.run([cargo, "build", "-q", "--release", "-p", "nullspace-cli"], cwd=ROOT, check=True)
    return str(ROOT / "target" / "release" / "nullspace")


def run(cli, *args):
    """Runs the CLI, failing the test with its stderr when it fails."""
    done = subprocess.run([cli, *map(str, args)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.fixture(scope="session")
def wiping():
    return ns.simulate_wiping(**SIM)


@pytest.fixture(scope="session")
def wiping_file(tmp_path_factory, cli):
    """The CLI's file of the same simulation as `wiping`."""
    path = tmp_path_factory.mktemp("data") / "wiping.npz"
    run(cli, "simulate", "wiping", "--configs", SIM["configs"], "--constraints",
        SIM["constraints"], "--points", SIM["points"], "--noise", SIM["noise"],
        "--seed", SIM["seed"], "--threads", 1, "--out", path)
    return path
