"""numpy/scipy peer of the task-velocity separation (nullspace-separation, src/task.rs):
the same objective on the same data, timed in the same benchmark run.

usage: python3 separate_peer.py DATA.npz WINDOW DEGREE ROWS REPEATS
prints: seconds (best of REPEATS) and the relative error of w_hat against ns_u.
"""
import sys
import time

import numpy as np
import scipy.linalg


def windows(idx, t, window):
    """Demonstrations (index jump or t not increasing), cut into windows; a remainder
    shorter than window/2 joins the window before it."""
    breaks = np.flatnonzero((np.diff(idx) != 1) | (np.diff(t[idx]) <= 0)) + 1
    out = []
    for demo in np.split(idx, breaks):
        chunks = [demo[k:k + window] for k in range(0, len(demo), window)]
        if len(chunks) > 1 and len(chunks[-1]) < window // 2:
            chunks[-2:] = [np.concatenate(chunks[-2:])]
        out.extend(chunks)
    return out


def separate(x, u, jac, group, t, window, degree, rows):
    w_hat = np.empty_like(u)
    v_all = np.einsum("ntq,nq->nt", jac, u)
    for g in np.unique(group):
        idx = np.flatnonzero(group == g)
        tdim = jac.shape[1]
        m = np.zeros((tdim, tdim))
        by_len = {}
        for w in windows(idx, t, window):
            by_len.setdefault(len(w), []).append(w)
        for length, ws in by_len.items():
            ws = np.array(ws)                                  # (W, L)
            tau = t[ws]
            lo, hi = tau.min(axis=1, keepdims=True), tau.max(axis=1, keepdims=True)
            tau = (tau - 0.5 * (lo + hi)) / np.maximum(0.5 * (hi - lo), 1e-300)
            vand = tau[:, :, None] ** np.arange(min(degree, length - 1) + 1)  # (W, L, p+1)
            qmat, _ = np.linalg.qr(vand)
            v = v_all[ws]                                      # (W, L, t)
            v = v - qmat @ (np.swapaxes(qmat, 1, 2) @ v)
            m += np.einsum("wla,wlb->ab", v, v)
        jg = jac[idx]
        gmat = np.einsum("naq,nbq->ab", jg, jg)
        d, r = scipy.linalg.eigh(gmat)
        keep = d > 1e-10 * d.max()
        basis = r[:, keep] / np.sqrt(d[keep])
        mu, y = scipy.linalg.eigh(basis.T @ m @ basis)
        spectrum = np.maximum(mu, 0) / max(np.maximum(mu, 0).sum(), 1e-300)
        floored = np.maximum(spectrum, 1e-14)
        s = rows + int(np.argmax(floored[rows:] / floored[rows - 1:-1]))
        lam, _ = np.linalg.qr(basis @ y[:, :s])               # t x s, orthonormal columns
        a = np.einsum("ts,ntq->nsq", lam, jg)                  # A_n = Lambda J_n
        au = np.einsum("nsq,nq->ns", a, u[idx])
        gram = a @ np.swapaxes(a, 1, 2)
        z = np.linalg.solve(gram, au[:, :, None])[:, :, 0]
        w_hat[idx] = u[idx] - np.einsum("nsq,ns->nq", a, z)
    return w_hat


def main():
    path, window, degree, rows, repeats = sys.argv[1], *map(int, sys.argv[2:6])
    f = np.load(path)
    x, u, jac, group, t = f["x"], f["u"], f["jacobian"], f["group"], f["t"]
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        w_hat = separate(x, u, jac, group, t, window, degree, rows)
        best = min(best, time.perf_counter() - start)
    ns_u = f["ns_u"]
    err = np.sqrt(((w_hat - ns_u) ** 2).sum() / (ns_u ** 2).sum())
    print(f"{best:.6f} {err:.6e}")


if __name__ == "__main__":
    main()
