"""The Python API gives the CLI's results to the bit on the same data and seed."""

import json

import numpy as np
import pytest

import nullspace as ns
from conftest import run


def same(a, b):
    """Equal shapes, dtypes and bits (NaN never appears: the data are checked finite)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b)


def test_simulate_wiping_equals_the_cli_file(wiping, wiping_file):
    from_cli = ns.read(wiping_file)
    assert sorted(from_cli) == sorted(wiping)
    for name in wiping:
        assert same(wiping[name], from_cli[name]), name
    # `read` gives what numpy itself reads from the file.
    with np.load(wiping_file) as raw:
        for name in ("x", "u", "jacobian", "group", "lambda"):
            assert same(raw[name], from_cli[name]), name


def test_fk_equals_the_cli_json(cli):
    q = [0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7]
    out = json.loads(run(cli, "fk", "--robot", "iiwa7", "--q", ",".join(map(repr, q)), "--json"))
    ours = ns.fk("iiwa7", q)
    for name in ("position", "rotation", "geometric_jacobian", "frame_jacobian"):
        assert same(np.array(out[name]), ours[name]), name


def test_jacobians_equal_the_cli_file(cli, wiping_file, tmp_path):
    out = tmp_path / "with_jacobian.npz"
    run(cli, "jacobians", "--robot", "iiwa7", "--data", wiping_file, "--out", out)
    data = ns.read(wiping_file)
    assert same(ns.jacobians("iiwa7", data["x"]), ns.read(out)["jacobian"])


@pytest.mark.parametrize("method", ["al-newton", "eigen", "spherical-lm"])
def test_learn_constraint_equals_the_cli_model(cli, wiping, wiping_file, tmp_path, method):
    out = tmp_path / "model.json"
    run(cli, "learn-constraint", "--data", wiping_file, "--rows", 3, "--method", method,
        "--seed", 7, "--out", out)
    model = ns.learn_constraint(wiping["jacobian"], wiping["u"], group=wiping["group"], rows=3,
                                method=method, seed=7)
    stored = json.loads(out.read_text())
    assert [g["group"] for g in stored["groups"]] == model.groups
    for g, lam, report in zip(stored["groups"], model.lambdas, model.reports):
        assert same(np.array(g["lambda"]), lam)
        assert g["report"] == report
    # The file read back is the same model, and `save` writes the CLI's file less its scores.
    loaded = ns.ConstraintModel.load(out)
    for a, b in zip(loaded.lambdas, model.lambdas):
        assert same(a, b)
    mine = json.loads(model.to_json())
    for g in stored["groups"]:
        g.pop("nppe"), g.pop("npoe")
    assert mine == stored


@pytest.mark.parametrize("method", ["cpl", "ccl"])
def test_learn_policy_and_predict_equal_the_cli(cli, wiping, wiping_file, tmp_path, method):
    model_file = tmp_path / "model.json"
    run(cli, "learn-constraint", "--data", wiping_file, "--rows", 3, "--out", model_file)
    policy_file = tmp_path / "policy.bin"
    extra = ["--constraints", model_file] if method == "cpl" else []
    run(cli, "learn-policy", "--data", wiping_file, "--method", method, *extra, "--seed", 3,
        "--out", policy_file)

    model = ns.learn_constraint(wiping["jacobian"], wiping["u"], group=wiping["group"], rows=3)
    policy = ns.learn_policy(wiping["x"], wiping["u"], method=method,
                             constraints=model if method == "cpl" else None,
                             jacobian=wiping["jacobian"], group=wiping["group"], seed=3)
    ours = tmp_path / "ours.bin"
    policy.save(ours)
    assert ours.read_bytes() == policy_file.read_bytes()

    predicted = tmp_path / "predicted.npz"
    run(cli, "predict", "--policy", policy_file, "--data", wiping_file, "--out", predicted)
    assert same(policy.predict(wiping["x"]), ns.read(predicted)["pi_hat"])
    assert same(ns.Policy.load(policy_file).predict(wiping["x"]), ns.read(predicted)["pi_hat"])


@pytest.mark.parametrize("weights", ["squared-norm", "uniform"])
def test_ccl_weights_equal_the_cli(cli, wiping, wiping_file, tmp_path, weights):
    policy_file = tmp_path / "policy.bin"
    run(cli, "learn-policy", "--data", wiping_file, "--method", "ccl", "--ccl-weights", weights,
        "--ridge", "1e-3", "--width", "0.6", "--model", "local-linear", "--out", policy_file)
    policy = ns.learn_policy(wiping["x"], wiping["u"], method="ccl", ridge=1e-3, width=0.6,
                             model="local-linear", ccl_weights=weights)
    ours = tmp_path / "ours.bin"
    policy.save(ours)
    assert ours.read_bytes() == policy_file.read_bytes()


def test_ccl_weights_are_checked(wiping):
    with pytest.raises(ValueError, match="ccl_weights"):
        ns.learn_policy(wiping["x"], wiping["u"], method="ccl", ccl_weights="squared")


def test_metrics_equal_the_cli_report(cli, wiping, wiping_file, tmp_path):
    """nPPE / nPOE as `learn-constraint` stores them, nUPE / nCPE / nCCE as `predict` prints."""
    out = tmp_path / "model.json"
    # The literature baseline: its nPPE is well above round-off, so the values mean something.
    run(cli, "learn-constraint", "--data", wiping_file, "--rows", 3, "--method", "spherical-lm",
        "--out", out)
    stored = json.loads(out.read_text())
    model = ns.ConstraintModel.load(out)
    truth = ns.ConstraintModel.from_lambdas(wiping["lambda"])
    for g in stored["groups"]:
        k = wiping["group"] == g["group"]
        jac, group = wiping["jacobian"][k], wiping["group"][k]
        n_hat, n_true = model.projectors(jac, group), truth.projectors(jac, group)
        assert g["nppe"] > 1e-20
        # The CLI sums N̂ pi sample by sample inside the model; ns.nppe from the stacks.
        assert ns.nppe(wiping["pi"][k], n_true, n_hat, wiping["u"][k]) == pytest.approx(
            g["nppe"], rel=1e-9)
        assert ns.npoe(wiping["ns_u"][k], n_hat, wiping["u"][k]) == pytest.approx(
            g["npoe"], rel=1e-9)

    policy_file, predicted = tmp_path / "policy.bin", tmp_path / "predicted.npz"
    run(cli, "learn-policy", "--data", wiping_file, "--method", "cpl", "--constraints", out,
        "--out", policy_file)
    printed = run(cli, "predict", "--policy", policy_file, "--data", wiping_file,
                  "--out", predicted)
    # Rust prints `{:.6e}` (7.526815e-1): compare the numbers at that precision.
    lines = {name: float(value) for name, value in
             (line.split() for line in printed.splitlines() if line.startswith("n"))}
    pi_hat, pi, ns_u = ns.read(predicted)["pi_hat"], wiping["pi"], wiping["ns_u"]
    n_true = truth.projectors(wiping["jacobian"], wiping["group"])
    assert lines == {
        "nUPE": float(f"{ns.nupe(pi, pi_hat):.6e}"),
        "nCPE": float(f"{ns.ncpe(ns_u, pi_hat, n_true, pi):.6e}"),
        "nCCE": float(f"{ns.ncce(ns_u, pi_hat, pi):.6e}"),
    }
