"""Checks that the workspace's rust-version is at least every rust_version of the locked
dependency tree (cargo metadata), so the MSRV we state is one the tree can build."""
import json
import subprocess
import sys


def version(v):
    return tuple(int(x) for x in v.split("."))


def padded(v, n=3):
    return v + (0,) * (n - len(v))


meta = json.loads(
    subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--locked"],
        check=True, capture_output=True, text=True,
    ).stdout
)
members = set(meta["workspace_members"])
ours = {p["rust_version"] for p in meta["packages"] if p["id"] in members}
if len(ours) != 1 or None in ours:
    sys.exit(f"workspace members disagree on rust-version: {sorted(map(str, ours))}")
stated = padded(version(ours.pop()))
needed = [(padded(version(p["rust_version"])), p["name"], p["version"])
          for p in meta["packages"] if p["id"] not in members and p.get("rust_version")]
worst = max(needed)
if worst[0] > stated:
    sys.exit(f"rust-version {stated} is below {worst[1]} {worst[2]}'s {worst[0]}")
print(f"rust-version {'.'.join(map(str, stated))} covers the locked tree "
      f"(highest: {worst[1]} {worst[2]} at {'.'.join(map(str, worst[0]))})")
