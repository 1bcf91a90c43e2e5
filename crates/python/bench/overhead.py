"""Overhead of the Python bindings, and the constraint fit against what Python users have.

One run, one process, the same arrays:

1. A Table I-sized constraint fit (one constraint set of the wiping task: 100
   configurations x 150 points = 15000 samples, s = 3, t = 9, q = 7) called from Python,
   against the same library call timed inside Rust (`nullspace._native`'s timing helper,
   on the already converted arrays). Target: within 5%.
2. Predicting 1e5 states with a learned policy, Python against Rust. Target: at most 10%
   more.
3. The same constraint fit with numpy (`eigh` of M = sum_n v_n v_n^T, the s eigenvectors
   of the smallest eigenvalues) and with scipy's SLSQP on the paper's QCQP (SPEC 3:
   min 1/2 tr(Lambda M Lambda^T) s.t. Lambda Lambda^T = I), beside nullspace's learners:
   time and log10 nPPE.

Usage: python crates/python/bench/overhead.py [--repeats R] [--seeds S] [--json OUT]
(needs numpy and scipy besides the installed package).
"""

import argparse
import json
import statistics
import sys
import time

import numpy as np
import scipy.optimize

import nullspace as ns
from nullspace import _native


def median_pair(python_call, rust_call, repeats):
    """Median seconds of `python_call` (timed here) and of `rust_call` (timed in Rust),
    alternated so drifts of the machine hit both alike."""
    py, rs = [], []
    python_call()  # warm-up: page faults, first allocations
    for _ in range(repeats):
        start = time.perf_counter()
        python_call()
        py.append(time.perf_counter() - start)
        rs.extend(rust_call())
    return statistics.median(py), statistics.median(rs)


def projectors_numpy(lam, jac):
    """N̂_n = I - A_n^+ A_n, A_n = Lambda J_n, with numpy (independent of the library)."""
    a = lam @ jac
    return np.eye(jac.shape[2]) - np.linalg.pinv(a) @ a


def lambda_eigh(jac, u, s):
    v = np.einsum("ntq,nq->nt", jac, u)
    m = v.T @ v
    _, vectors = np.linalg.eigh(m)
    return vectors[:, :s].T


def lambda_slsqp(jac, u, s, seed):
    v = np.einsum("ntq,nq->nt", jac, u)
    m = v.T @ v
    t = m.shape[0]
    scale = np.trace(m) / t  # conditions the objective like the library's scaled M
    m = m / scale
    rng = np.random.default_rng(seed)
    x0 = np.linalg.qr(rng.standard_normal((t, s)))[0].T.ravel()
    iu = np.triu_indices(s)

    def objective(x):
        lam = x.reshape(s, t)
        return 0.5 * np.sum((lam @ m) * lam), (lam @ m).ravel()

    def constraints(x):
        lam = x.reshape(s, t)
        return (lam @ lam.T - np.eye(s))[iu]

    def constraints_jac(x):
        lam = x.reshape(s, t)
        rows = []
        for i, j in zip(*iu):
            g = np.zeros((s, t))
            g[i] += lam[j]
            g[j] += lam[i]
            rows.append(g.ravel())
        return np.array(rows)

    res = scipy.optimize.minimize(objective, x0, jac=True, method="SLSQP",
                                  constraints=[{"type": "eq", "fun": constraints,
                                                "jac": constraints_jac}],
                                  options={"maxiter": 500, "ftol": 1e-14})
    lam = res.x.reshape(s, t)
    return lam, float(np.abs(constraints(res.x)).max())


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--json", help="also write the numbers to this JSON file")
    a = p.parse_args()

    sim = ns.simulate_wiping(configs=100, constraints=4, points=150, noise=0.0, seed=1)
    g0 = sim["group"] == 0
    jac = np.ascontiguousarray(sim["jacobian"][g0])
    u = np.ascontiguousarray(sim["u"][g0])
    pi = sim["pi"][g0]
    n_true = ns.ConstraintModel.from_lambdas(sim["lambda"][:1]).projectors(jac)
    out = {"samples": int(len(u)), "t": int(jac.shape[1]), "q": int(jac.shape[2]), "s": 3}

    # 1. Constraint fit: Python call against the Rust call.
    fits = {}
    for method in ("al-newton", "eigen"):
        py, rs = median_pair(
            lambda: ns.learn_constraint(jac, u, rows=3, method=method),
            lambda: _native._rust_seconds_learn_constraint(jac, u, rows=3, method=method),
            a.repeats)
        fits[method] = {"python_s": py, "rust_s": rs, "overhead": py / rs - 1}
    # The fixed cost of a call (conversion, GIL release, the model object): a tiny fit.
    small_jac, small_u = jac[:100].copy(), u[:100].copy()
    py, rs = median_pair(
        lambda: ns.learn_constraint(small_jac, small_u, rows=3, method="eigen"),
        lambda: _native._rust_seconds_learn_constraint(small_jac, small_u, rows=3,
                                                       method="eigen"),
        a.repeats)
    fits["eigen, 100 samples"] = {"python_s": py, "rust_s": rs, "overhead": py / rs - 1}
    out["fit"] = fits

    # 2. Predicting 1e5 states.
    model = ns.learn_constraint(sim["jacobian"], sim["u"], group=sim["group"], rows=3)
    policy = ns.learn_policy(sim["x"], sim["u"], constraints=model, jacobian=sim["jacobian"],
                             group=sim["group"])
    rng = np.random.default_rng(0)
    x = sim["x"][rng.integers(0, len(sim["x"]), 100_000)]
    x = x + 1e-3 * rng.standard_normal(x.shape)
    py, rs = median_pair(lambda: policy.predict(x),
                         lambda: _native._rust_seconds_predict(policy, x), a.repeats)
    out["predict"] = {"states": len(x), "models": policy.models, "python_s": py, "rust_s": rs,
                      "overhead": py / rs - 1}

    # 3. Against numpy eigh and scipy SLSQP, same data: time and log10 nPPE.
    def nppe(n_hat):
        return float(np.log10(max(ns.nppe(pi, n_true, n_hat, u), 1e-300)))

    rows = []
    for method in ("al-newton", "eigen", "spherical-lm"):
        times, errors = [], []
        for seed in range(a.seeds):
            start = time.perf_counter()
            m = ns.learn_constraint(jac, u, rows=3, method=method, seed=seed)
            times.append(time.perf_counter() - start)
            errors.append(nppe(m.projectors(jac)))
        rows.append((f"nullspace {method}", times, errors, ""))
    times, errors = [], []
    for _ in range(a.seeds):
        start = time.perf_counter()
        lam = lambda_eigh(jac, u, 3)
        times.append(time.perf_counter() - start)
        errors.append(nppe(projectors_numpy(lam, jac)))
    rows.append(("numpy eigh (smallest 3)", times, errors, ""))
    times, errors, violations = [], [], []
    for seed in range(a.seeds):
        start = time.perf_counter()
        lam, violation = lambda_slsqp(jac, u, 3, seed)
        times.append(time.perf_counter() - start)
        errors.append(nppe(projectors_numpy(lam, jac)))
        violations.append(violation)
    rows.append(("scipy SLSQP (QCQP)", times, errors,
                 f"max|Lambda Lambda^T - I| up to {max(violations):.1e}"))

    print(f"# Python bindings: overhead and peers ({out['samples']} samples, s = 3, t = "
          f"{out['t']}, q = {out['q']}; medians of {a.repeats})\n")
    print("| call | Python (ms) | Rust (ms) | overhead | target |")
    print("|---|---|---|---|---|")
    for method, f in fits.items():
        print(f"| learn_constraint {method} | {1e3 * f['python_s']:.3f} | "
              f"{1e3 * f['rust_s']:.3f} | {100 * f['overhead']:+.1f}% "
              f"({1e6 * (f['python_s'] - f['rust_s']):+.0f} us) | "
              f"{'fixed cost per call' if 'samples' in method else 'within 5%'} |")
    pr = out["predict"]
    print(f"| predict 1e5 states ({pr['models']} models) | {1e3 * pr['python_s']:.2f} | "
          f"{1e3 * pr['rust_s']:.2f} | {100 * pr['overhead']:+.1f}% | at most +10% |")
    print(f"\n| constraint learner | time (ms), mean of {a.seeds} | log10 nPPE, mean (min, max) | note |")
    print("|---|---|---|---|")
    out["peers"] = []
    for name, times, errors, note in rows:
        print(f"| {name} | {1e3 * statistics.mean(times):.2f} | {statistics.mean(errors):.2f} "
              f"({min(errors):.2f}, {max(errors):.2f}) | {note} |")
        out["peers"].append({"method": name, "time_s": statistics.mean(times),
                             "log10_nppe": errors, "note": note})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    ok = fits["al-newton"]["overhead"] <= 0.05 and pr["overhead"] <= 0.10
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
