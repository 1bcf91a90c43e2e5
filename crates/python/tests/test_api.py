"""The SPEC 11 API on arrays: shapes, memory orders, dtypes, errors, laws of the results."""

import threading
import time

import numpy as np
import pytest

import nullspace as ns


@pytest.fixture(scope="module")
def model(wiping):
    return ns.learn_constraint(wiping["jacobian"], wiping["u"], group=wiping["group"], rows=3)


def test_fk_shapes_and_rotation(wiping):
    out = ns.fk("lwr4", np.zeros(7))
    assert out["position"].shape == (3,)
    assert out["geometric_jacobian"].shape == (6, 7)
    assert out["frame_jacobian"].shape == (9, 7)
    r = out["rotation"]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


def test_jacobian_rows_of_fk_and_jacobians_agree(wiping):
    q = wiping["x"][:4, :7]
    batch = ns.jacobians("iiwa7", q)
    for i in range(4):
        np.testing.assert_allclose(batch[i], ns.fk("iiwa7", q[i])["frame_jacobian"],
                                   rtol=0, atol=1e-14)


def test_model_shapes_and_projector_laws(wiping, model):
    assert model.groups == [0, 1]
    assert [lam.shape for lam in model.lambdas] == [(3, 9), (3, 9)]
    for lam in model.lambdas:
        np.testing.assert_allclose(lam @ lam.T, np.eye(3), atol=1e-12)
    assert all(r["rows"] == 3 and r["method"] == "al-newton" for r in model.reports)
    n = model.projectors(wiping["jacobian"], wiping["group"])
    assert n.shape == (len(wiping["u"]), 7, 7)
    # N̂ is an orthogonal projector: symmetric and idempotent, and A N̂ = 0.
    np.testing.assert_allclose(n, np.transpose(n, (0, 2, 1)), atol=1e-12)
    np.testing.assert_allclose(n @ n, n, atol=1e-12)
    lam = np.stack(model.lambdas)[wiping["group"]]
    a = lam @ wiping["jacobian"]
    np.testing.assert_allclose(a @ n, 0.0, atol=1e-10)


def test_fortran_order_strided_and_float32_inputs(wiping, model):
    jac, u, g = wiping["jacobian"], wiping["u"], wiping["group"]
    c = ns.learn_constraint(jac, u, group=g, rows=3)
    f = ns.learn_constraint(np.asfortranarray(jac), np.asfortranarray(u), group=g, rows=3)
    for a, b in zip(c.lambdas, f.lambdas):
        assert np.array_equal(a, b)
    # A strided view (every other sample) equals its copy.
    s = ns.learn_constraint(jac[::2], u[::2], group=g[::2], rows=3)
    t = ns.learn_constraint(jac[::2].copy(), u[::2].copy(), group=g[::2].copy(), rows=3)
    for a, b in zip(s.lambdas, t.lambdas):
        assert np.array_equal(a, b)
    # float32 is converted to float64, exactly as numpy converts it.
    x32 = ns.learn_constraint(jac.astype(np.float32), u.astype(np.float32), group=g, rows=3)
    x64 = ns.learn_constraint(jac.astype(np.float32).astype(np.float64),
                              u.astype(np.float32).astype(np.float64), group=g, rows=3)
    for a, b in zip(x32.lambdas, x64.lambdas):
        assert np.array_equal(a, b)
    assert all(lam.dtype == np.float64 for lam in x32.lambdas)


def test_policy_predicts_and_scores_in_order(wiping, model, tmp_path):
    x, u, jac, g = wiping["x"], wiping["u"], wiping["jacobian"], wiping["group"]
    policy = ns.learn_policy(x, u, method="cpl", constraints=model, jacobian=jac, group=g)
    pi_hat = policy.predict(x)
    assert pi_hat.shape == u.shape and pi_hat.dtype == np.float64
    assert policy.state_dim == x.shape[1] and policy.action_dim == 7 and policy.models >= 1
    # Same predictions from the file and from a Fortran-ordered x.
    policy.save(tmp_path / "p.bin")
    assert np.array_equal(ns.Policy.load(tmp_path / "p.bin").predict(x), pi_hat)
    assert np.array_equal(policy.predict(np.asfortranarray(x)), pi_hat)
    # The metrics' lower bounds (SPEC 2) hold; nUPE >= nCPE >= nCCE needs noise-free ns_u.
    n_true = ns.ConstraintModel.from_lambdas(wiping["lambda"]).projectors(jac, g)
    n_hat = model.projectors(jac, g)
    pi, ns_u = wiping["pi"], wiping["ns_u"]
    nupe = ns.nupe(pi, pi_hat)
    ncpe = ns.ncpe(ns_u, pi_hat, n_true, pi)
    ncce = ns.ncce(ns_u, pi_hat, pi)
    assert nupe >= ncpe >= ncce >= 0.0
    # nPPE >= nPOE holds in exact arithmetic; a constraint learned to round-off puts both
    # near 1e-31, where their rounding decides the order.
    nppe, npoe = ns.nppe(pi, n_true, n_hat, u), ns.npoe(ns_u, n_hat, u)
    assert nppe + 1e-28 >= npoe >= 0.0
    assert nppe < 1e-20
    # The model as a path works as well as the model itself.
    model.save(tmp_path / "m.json")
    by_path = ns.learn_policy(x, u, constraints=str(tmp_path / "m.json"), jacobian=jac, group=g)
    assert np.array_equal(by_path.predict(x), pi_hat)
    ccl = ns.learn_policy(x, u, method="ccl")
    assert ccl.report["method"] != policy.report["method"]


@pytest.mark.parametrize("suffix", [".npz", ".bin"])
def test_read_write_round_trip(wiping, tmp_path, suffix):
    path = tmp_path / ("d" + suffix)
    ns.write(path, wiping)
    back = ns.read(path)
    assert sorted(back) == sorted(wiping)
    for name in wiping:
        assert np.array_equal(back[name], wiping[name]), name


def test_errors_are_value_errors_with_the_rust_message(wiping, tmp_path):
    jac, u = wiping["jacobian"], wiping["u"]
    with pytest.raises(ValueError, match="`u`: expected a 2-D array"):
        ns.learn_constraint(jac, u[:, 0])
    with pytest.raises(ValueError, match="jacobian"):
        ns.learn_constraint(jac[:-1], u)
    bad = u.copy()
    bad[4, 2] = np.nan
    with pytest.raises(ValueError, match="u: non-finite value at sample 4"):
        ns.learn_constraint(jac, bad)
    with pytest.raises(ValueError, match=r"`pi`: entry \[4, 2\] is NaN"):
        ns.nupe(bad, wiping["pi"])
    x = wiping["x"].copy()
    x[3, 1] = np.inf
    policy = ns.learn_policy(wiping["x"], u, method="ccl")
    with pytest.raises(ValueError, match="state: non-finite value at row 3, column 1"):
        policy.predict(x)
    with pytest.raises(ValueError, match="method"):
        ns.learn_constraint(jac, u, method="newton")
    with pytest.raises(ValueError, match="needs constraints"):
        ns.learn_policy(wiping["x"], u, method="cpl")
    with pytest.raises(ValueError, match="width"):
        ns.learn_policy(wiping["x"], u, method="ccl", width=0.0)
    with pytest.raises(ValueError, match="pi_hat"):
        ns.nupe(wiping["pi"], wiping["pi"][:-1])
    with pytest.raises(ValueError, match="not an array of numbers"):
        ns.nupe(wiping["pi"], "abc")
    with pytest.raises(ValueError, match="joints"):
        ns.fk("iiwa7", [0.1, 0.2])
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="junk.npz"):
        ns.read(junk)
    with pytest.raises(ValueError, match="junk.npz"):
        ns.Policy.load(junk)
    with pytest.raises(ValueError, match="unknown array"):
        ns.write(tmp_path / "x.npz", {"x": wiping["x"], "u": u, "velocity": u})
    with pytest.raises(ValueError, match="group"):
        ns.write(tmp_path / "x.npz", {"x": wiping["x"], "u": u, "group": -wiping["group"] - 1})


def test_import_csv(tmp_path):
    lines = ["t,a,b"] + [f"{0.01 * i},{np.sin(0.01 * i)},{np.cos(0.01 * i)}" for i in range(50)]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    one = ns.import_(tmp_path / "r.csv")
    assert one["x"].shape == (50, 2) and one["u"].shape == (50, 2) and "group" not in one
    # Differentiated velocities of sin/cos are close to cos/-sin.
    np.testing.assert_allclose(one["u"][5:-5, 0], np.cos(one["t"][5:-5]), atol=1e-3)
    two = ns.import_([tmp_path / "r.csv", tmp_path / "r.csv"], joints=["b", "a"])
    assert np.array_equal(two["group"], np.repeat([0, 1], 50))
    assert np.array_equal(two["x"][:50], one["x"][:, ::-1])
    with pytest.raises(ValueError, match="mcap"):
        ns.import_(tmp_path / "r.txt")


def test_fits_release_the_gil(wiping):
    """A Python thread keeps running while another thread fits."""
    x = np.tile(wiping["x"], (100, 1))
    u = np.tile(wiping["u"], (100, 1))
    start = time.perf_counter()
    ns.learn_policy(x, u, method="ccl", models=100)
    alone = time.perf_counter() - start
    ticks = []
    worker = threading.Thread(target=ns.learn_policy, args=(x, u),
                              kwargs=dict(method="ccl", models=100))
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    worker.join()
    gaps = np.diff(ticks)
    # Holding the GIL would freeze this loop for the whole fit.
    assert alone > 0.05, alone
    assert len(ticks) > 10 and gaps.max() < 0.5 * alone, (alone, gaps.max())


def test_ctrl_c_stops_a_fit_at_its_next_stage(wiping):
    """SIGINT during the fit raises KeyboardInterrupt from the call, with no result."""
    import os
    import signal

    x = np.tile(wiping["x"], (100, 1))
    u = np.tile(wiping["u"], (100, 1))
    timer = threading.Timer(0.05, lambda: os.kill(os.getpid(), signal.SIGINT))
    out = []
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        out.append(ns.learn_policy(x, u, method="ccl", models=100))
        time.sleep(5)  # only reached if the call ignored the signal: fail below, not hang
    timer.join()
    assert out == []
