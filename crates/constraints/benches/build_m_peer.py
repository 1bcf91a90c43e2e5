"""numpy peer of building M and G (nullspace-constraints, src/problem.rs), on the same
arrays, timed in the same benchmark run (benches/constraints.rs starts it).

    v_n = J_n u_n           np.einsum("ntq,nq->nt", J, u)
    M   = sum_n v_n v_n^T   v.T @ v                  (a BLAS matmul)
    G   = sum_n J_n J_n^T   W = X^T X for X = J as (N, t q) (a BLAS matmul), then
                            G_ab = sum_k W[aq + k, bq + k]

The fastest of the numpy forms tried for G on 15 000 x 9 x 7: X^T X 3.2 ms, A A^T with
A = J as t x (N q) 1.3 ms but 20 ms for the transposed copy A, einsum("naq,nbq->ab")
54 ms, tensordot 46 ms (one thread, loaded machine). BLAS threads as numpy defaults.

usage: python3 build_m_peer.py JACOBIANS.f64 U.f64 T Q REPEATS
  (raw little-endian float64: the (N, T, Q) Jacobians and the (N, Q) actions)
prints: seconds (best of REPEATS), then M and G row-major (t*t numbers each).
"""
import sys
import time

import numpy as np


def build(jac, u):
    v = np.einsum("ntq,nq->nt", jac, u)
    m = v.T @ v
    n, t, q = jac.shape
    x = jac.reshape(n, t * q)
    w = x.T @ x
    g = w.reshape(t, q, t, q).trace(axis1=1, axis2=3)
    return m, g


def main():
    jfile, ufile, t, q, repeats = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
    jac = np.fromfile(jfile, dtype="<f8").reshape(-1, t, q)
    u = np.fromfile(ufile, dtype="<f8").reshape(-1, q)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        m, g = build(jac, u)
        best = min(best, time.perf_counter() - start)
    print(best)
    print(" ".join(repr(x) for x in m.ravel().tolist()))
    print(" ".join(repr(x) for x in g.ravel().tolist()))


if __name__ == "__main__":
    main()
