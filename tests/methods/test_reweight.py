"""Renormalization, hyper-renormalization, iterative reweight, HEIV, projective
Gauss-Newton: slow-loop references and defining properties."""

from __future__ import annotations

import numpy as np
import pytest

import geomfit
from _helpers import unit_distance
from geomfit.synth import ellipse_points, noisy, seed003_setup

F0 = 600.0


# --- slow references: one point at a time, numpy.linalg / scipy.linalg only -----------------
def _xi(x, y):
    return np.array([x * x, 2 * x * y, y * y, 2 * F0 * x, 2 * F0 * y, F0 * F0])


def _v0(x, y):
    t = np.array([[2 * x, 0], [2 * y, 2 * x], [0, 2 * y], [2 * F0, 0], [0, 2 * F0], [0, 0]])
    return t @ t.T


E_VEC = np.array([1.0, 0, 1.0, 0, 0, 0])


def _pinv5(m):
    w, v = np.linalg.eigh(m)
    order = np.argsort(-np.abs(w))[:5]
    return sum(np.outer(v[:, k], v[:, k]) / w[k] for k in order)


def _gen_max(nm, mm):
    import scipy.linalg

    w, v = scipy.linalg.eig(nm, mm)
    w = np.real(w)
    k = np.argmax(np.where(np.isfinite(w), np.abs(w), -1))
    u = np.real(v[:, k])
    return u / np.linalg.norm(u)


def _ref_loop(pts, kind, iters=200, tol=1e-13):
    xis = [_xi(*p) for p in pts]
    vs = [_v0(*p) for p in pts]
    n = len(pts)
    wts = np.ones(n)
    u_old = None
    for _ in range(iters):
        m = sum(wts[a] * np.outer(xis[a], xis[a]) for a in range(n))
        if kind == "iterative_reweight":
            w, v = np.linalg.eigh(m)
            u = v[:, 0]
        elif kind == "renormalization":
            nm = sum(wts[a] * vs[a] for a in range(n))
            u = _gen_max(nm, m)
        elif kind == "hyper_renormalization":
            mi = _pinv5(m)
            nm = np.zeros((6, 6))
            for a in range(n):
                s = np.outer(xis[a], E_VEC)
                nm += wts[a] * (vs[a] + s + s.T)
                z = mi @ xis[a]
                t = vs[a] @ np.outer(z, xis[a])
                nm -= wts[a] ** 2 * ((xis[a] @ z) * vs[a] + t + t.T)
            u = _gen_max(nm, m)
        else:  # heiv / pgn start from Taubin and need L
            raise ValueError(kind)
        if u_old is not None:
            u = u * np.sign(u @ u_old)
            if np.linalg.norm(u - u_old) < tol:
                break
        u_old = u
        wts = np.array([1.0 / (u @ vs[a] @ u) for a in range(n)])
    return u


def _normalized_arc(seed, sigma=0.5, n=25):
    pts = ellipse_points((30.0, -20.0), (110.0, 60.0), 0.3, n, (0.2, 2.6))
    x = noisy(pts, sigma, rng=seed)
    xn, _, _ = geomfit.ConicModel().similarity_normalize(x, np.ones(n))
    return xn


@pytest.mark.parametrize("kind", ["iterative_reweight", "renormalization", "hyper_renormalization"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_against_slow_reference(kind, seed):
    xn = _normalized_arc(seed)
    f = geomfit.fit_conic(xn, method=kind, normalize_data=False, tol=1e-13, max_iter=300)
    ref = _ref_loop(xn, kind)
    assert f.status == 0
    assert unit_distance(f.u, ref) < 1e-8


def _ref_heiv_pgn(pts, kind, u0, iters=500, tol=1e-14):
    import scipy.linalg

    xis = np.array([_xi(*p) for p in pts])
    vs = np.array([_v0(*p) for p in pts])
    u = u0 / np.linalg.norm(u0)
    for _ in range(iters):
        w = np.array([1 / (u @ v @ u) for v in vs])
        m = sum(w[a] * np.outer(xis[a], xis[a]) for a in range(len(pts)))
        lm = sum(w[a] ** 2 * (xis[a] @ u) ** 2 * vs[a] for a in range(len(pts)))
        if kind == "heiv":
            lam, vec = scipy.linalg.eig(m, lm)
            lam = np.real(lam)
            k = np.argmin(np.where(np.isfinite(lam) & (lam > 0), lam, np.inf))
            un = np.real(vec[:, k])
        else:
            p = np.eye(6) - np.outer(u, u)
            pm = p @ m @ p
            un = u - _pinv5(pm) @ ((m - lm) @ u)
        un = un / np.linalg.norm(un)
        un = un * np.sign(un @ u)
        if np.linalg.norm(un - u) < tol:
            return un
        u = un
    return u


@pytest.mark.parametrize("kind", ["heiv", "pgn"])
def test_heiv_pgn_against_slow_reference(kind):
    xn = _normalized_arc(5, sigma=0.3)
    u0 = geomfit.fit_conic(xn, method="taubin", normalize_data=False).u
    ref = _ref_heiv_pgn(xn, kind, u0)
    f = geomfit.fit_conic(xn, method=kind, normalize_data=False, tol=1e-13, max_iter=300)
    assert f.status == 0
    assert unit_distance(f.u, ref) < 1e-8


def test_fns_heiv_pgn_same_minimizer():
    pts, _ = seed003_setup()
    x = noisy(pts, 0.4, 200, rng=11)
    us = {}
    for m in ("fns", "heiv", "pgn"):
        f = geomfit.fit_conic(x, method=m, tol=1e-12, max_iter=500, safeguard=False)
        assert np.all(f.status == 0), m
        us[m] = f.u
    for m in ("heiv", "pgn"):
        assert np.max(np.linalg.norm(us[m] - us["fns"], axis=-1)) < 1e-8, m
    # and it is a minimizer of J: perturbations never lower the Sampson cost
    from geomfit.fit import build_problem

    prob = build_problem(geomfit.ConicModel(), x, np.ones((200, 31)), None)
    _, j0 = prob.sampson(us["fns"])
    rng = np.random.default_rng(3)
    for _ in range(5):
        up = us["fns"] + 1e-5 * rng.standard_normal(us["fns"].shape)
        _, j1 = prob.sampson(up / np.linalg.norm(up, axis=-1, keepdims=True))
        assert np.all(j1 >= j0 * (1 - 1e-12))


def test_renormalization_agrees_with_fns_to_first_order():
    pts, ut = seed003_setup()
    x = noisy(pts, 0.05, 300, rng=4)
    fr = geomfit.fit_conic(x, method="renormalization")
    ff = geomfit.fit_conic(x, method="fns")
    diff = np.linalg.norm(geomfit.tangent_error(fr.u, ut) - geomfit.tangent_error(ff.u, ut), axis=-1)
    err = np.linalg.norm(geomfit.tangent_error(ff.u, ut), axis=-1)
    assert np.mean(diff) < 0.05 * np.mean(err)
    # the difference is second order: halving sigma quarters it
    x2 = pts + 0.5 * (x - pts)
    fr2 = geomfit.fit_conic(x2, method="renormalization")
    ff2 = geomfit.fit_conic(x2, method="fns")
    diff2 = np.linalg.norm(fr2.u - ff2.u, axis=-1)
    assert 0.15 < np.mean(diff2) / np.mean(np.linalg.norm(fr.u - ff.u, axis=-1)) < 0.35


@pytest.mark.slow
def test_hyper_renormalization_beats_hyper_ls():
    pts, ut = seed003_setup()
    x = noisy(pts, 0.5, 1000, rng=2026)
    dh, bh = geomfit.rms_bias(geomfit.fit_conic(x, method="hyper_renormalization").u, ut)
    dl, bl = geomfit.rms_bias(geomfit.fit_conic(x, method="hyper_ls").u, ut)
    dr, br = geomfit.rms_bias(geomfit.fit_conic(x, method="renormalization").u, ut)
    assert dh <= dl
    assert bh < br  # hyper-renormalization removes renormalization's second-order bias


def test_registered_and_documented():
    for name in ("iterative_reweight", "renormalization", "hyper_renormalization", "heiv", "pgn"):
        spec = geomfit.METHODS[name]
        assert spec.iterative
        assert spec.reference and spec.minimizes
        assert spec.func.__doc__


def test_batch_and_counts():
    pts, _ = seed003_setup()
    x = noisy(pts, 0.3, (2 * 3), rng=0).reshape(2, 3, 31, 2)
    for m in ("iterative_reweight", "renormalization", "hyper_renormalization", "heiv", "pgn"):
        f = geomfit.fit_conic(x, method=m)
        assert f.u.shape == (2, 3, 6)
        assert f.n_iter.shape == (2, 3) and np.all(f.n_iter >= 1)
        assert np.all(f.status == 0)


def test_iterative_reweight_far_from_the_origin():
    """On normalized data with the user's constraint (problem.metric), iterative reweight
    is solvable with centres up to 1e5 px (in user coordinates 241 of these 300 fits were
    NUMERICAL and 55 MAX_ITER); both backends reach the same fixed point."""
    rng = np.random.default_rng(0)
    c = rng.uniform(-1e5, 1e5, (300, 1, 2))
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    x = c + np.stack([150 * np.cos(t), 80 * np.sin(t)], -1)[None] + rng.normal(0, 0.5, (300, 50, 2))
    ref = geomfit.fit_conic(x, "iterative_reweight", backend="numpy", errors="nan")
    nat = geomfit.fit_conic(x, "iterative_reweight", backend="native", errors="nan")
    assert np.all(ref.ok) and np.all(nat.ok)
    assert np.max(unit_distance(ref.u, nat.u)) < 1e-8
    np.testing.assert_allclose(ref.ellipse.semi_axes, nat.ellipse.semi_axes, rtol=1e-7)
