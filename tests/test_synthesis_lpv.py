"""Tests for the quasi-LPV H∞ synthesis (paper §3, §4, §6.1, eqs. 17–19)."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coopmanip.synthesis.cache as cache
import coopmanip.synthesis.lpv.solve as lpv_solve
from coopmanip.synthesis.cache import synthesize_lpv_cached
from coopmanip.synthesis.checks import hinf_norm
from coopmanip.synthesis.errors import SynthesisError
from coopmanip.synthesis.lpv import (
    LpvOptions,
    affine_basis,
    constant_basis,
    grid_axes,
    grid_points,
    lmi_blocks,
    lmi_max_eigenvalue,
    paper_basis,
    sign_combinations,
    synthesize_lpv,
)

DEG = math.pi / 180
B = np.vstack([np.eye(3), np.zeros((3, 3))])  # B1 = B2 = [I3; 0] (paper §6.1)
C1 = np.eye(6)
C2 = np.zeros((3, 6))
MATS = dict(B1=B, B2=B, C1=C1, C2=C2)
V_BAR = np.array([0.2, 0.2, 0.5])  # fixed object velocity (m/s, m/s, rad/s)


# ---------------------------------------------------------------------------
# A synthetic, physically shaped quasi-LPV model (eq. 22):
# A(ρ) = [[−M(ρ)⁻¹ C(ρ, v̄), 0], [I3, 0]], M SPD, C the Christoffel form at v̄.
# ---------------------------------------------------------------------------
def inertia(r):
    c, s = math.cos(r[2]), math.sin(r[2])
    return np.array(
        [
            [1.6 + 0.8 * r[0], 0.2 * r[1], 0.02 * s],
            [0.2 * r[1], 1.6 + 0.8 * r[1], 0.02 * c],
            [0.02 * s, 0.02 * c, 0.03],
        ]
    )


def inertia_gradient(r):
    """dM[k] = ∂M/∂ρ_k."""
    c, s = math.cos(r[2]), math.sin(r[2])
    d0 = np.zeros((3, 3))
    d0[0, 0] = 0.8
    d1 = np.array([[0.0, 0.2, 0.0], [0.2, 0.8, 0.0], [0.0, 0.0, 0.0]])
    d2 = np.array([[0.0, 0.0, 0.02 * c], [0.0, 0.0, -0.02 * s], [0.02 * c, -0.02 * s, 0.0]])
    return np.array([d0, d1, d2])


def coriolis(r, v):
    """C_ij = Σ_k Γ_ijk v_k, Γ_ijk = ½(∂M_ij/∂ρ_k + ∂M_ik/∂ρ_j − ∂M_jk/∂ρ_i)."""
    dM = inertia_gradient(r)  # dM[k, i, j]
    gam = 0.5 * (np.transpose(dM, (1, 2, 0)) + np.transpose(dM, (1, 0, 2)) - dM)
    return gam @ v


def a_of_rho(r):
    out = np.zeros((6, 6))
    out[:3, :3] = -np.linalg.solve(inertia(r), coriolis(r, V_BAR))
    out[3:, :3] = np.eye(3)
    return out


@pytest.fixture(scope="module")
def paper_setup():
    """The paper's set-up: 3 points per axis, 27 × 8 = 216 LMIs (§6.1)."""
    return synthesize_lpv(a_of_rho, **MATS, options=LpvOptions())


@pytest.fixture(scope="module")
def coarse():
    return synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2))


# ---------------------------------------------------------------------------
# The test model itself
# ---------------------------------------------------------------------------
def test_test_model_is_mechanical():
    rng = np.random.default_rng(0)
    opts = LpvOptions()
    for _ in range(20):
        r = rng.uniform(opts.rho_lower, opts.rho_upper)
        M = inertia(r)
        assert np.linalg.eigvalsh(M)[0] > 0
        Mdot = np.einsum("kij,k->ij", inertia_gradient(r), V_BAR)
        N = Mdot - 2 * coriolis(r, V_BAR)
        np.testing.assert_allclose(N, -N.T, atol=1e-15)  # Ṁ − 2C skew
        h = 1e-6
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            fd = (inertia(r + e) - inertia(r - e)) / (2 * h)
            np.testing.assert_allclose(fd, inertia_gradient(r)[k], atol=1e-8)


# ---------------------------------------------------------------------------
# Small pure functions
# ---------------------------------------------------------------------------
def test_grid_points_layout():
    g = grid_points([-1.0, 0.0], [1.0, 2.0], 3)
    assert g.shape == (9, 2)
    np.testing.assert_array_equal(g[:3], [[-1, 0], [-1, 1], [-1, 2]])  # last axis fastest
    g2 = grid_points([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], (2, 3, 4))
    assert g2.shape == (24, 3)
    assert sign_combinations(3).shape == (8, 3)
    assert {tuple(s) for s in sign_combinations(2)} == {(-1, -1), (-1, 1), (1, -1), (1, 1)}


@settings(max_examples=50, deadline=None)
@given(
    lo=st.floats(-10, 10),
    width=st.floats(1e-3, 10),
    n=st.integers(2, 6),
    factor=st.integers(2, 4),
)
def test_synthesis_axis_is_an_exact_subset_of_the_check_axis(lo, width, n, factor):
    hi = lo + width
    (coarse_axis,) = grid_axes([lo], [hi], n)
    (dense_axis,) = grid_axes([lo], [hi], (n - 1) * factor + 1)
    np.testing.assert_array_equal(dense_axis[::factor], coarse_axis)
    assert coarse_axis[0] == lo and coarse_axis[-1] == hi
    assert np.all(np.diff(dense_axis) > 0)


def test_lmi_blocks_matches_eq_19_assembled_by_hand():
    rng = np.random.default_rng(1)
    N, k = 6, 3
    A = a_of_rho(np.array([0.05, -0.02, 0.1]))
    Xr = rng.standard_normal((N, N))
    X = Xr @ Xr.T + N * np.eye(N)
    dX = rng.standard_normal((k, N, N))
    dX = dX + np.swapaxes(dX, 1, 2)
    nu = np.array([0.06, 0.06, 6 * DEG])
    s = np.array([1.0, -1.0, 1.0])
    C2r = rng.standard_normal((3, N))
    gamma = 1.7
    Ahat = A - B @ C2r
    E = -sum(s[i] * nu[i] * dX[i] for i in range(k)) - B @ B.T + Ahat @ X + X @ Ahat.T
    expected = np.block(
        [
            [E, X @ C1.T, B],
            [C1 @ X, -np.eye(6), np.zeros((6, 3))],
            [B.T, np.zeros((3, 6)), -(gamma**2) * np.eye(3)],
        ]
    )
    L = lmi_blocks(A, X, dX, B1=B, B2=B, C1=C1, C2=C2r, gamma=gamma, rate_bounds=nu, signs=s)
    np.testing.assert_allclose(L, expected, atol=1e-13)
    np.testing.assert_allclose(L, L.T, atol=1e-13)
    # broadcasting over points and signs gives the same matrices
    Lb = lmi_blocks(
        np.stack([A, A])[:, None], np.stack([X, X])[:, None], np.stack([dX, dX])[:, None],
        B1=B, B2=B, C1=C1, C2=C2r, gamma=gamma, rate_bounds=nu, signs=sign_combinations(3)[None],
    )
    assert Lb.shape == (2, 8, 15, 15)
    i = [tuple(v) for v in sign_combinations(3)].index(tuple(s))
    np.testing.assert_allclose(Lb[1, i], expected, atol=1e-13)
    lam = lmi_max_eigenvalue(
        A, X, dX, B1=B, B2=B, C1=C1, C2=C2r, gamma=gamma, rate_bounds=nu, signs=s
    )
    assert lam == pytest.approx(np.linalg.eigvalsh(expected)[-1])


def test_basis_gradients_match_finite_differences():
    rng = np.random.default_rng(2)
    for basis in (paper_basis(), affine_basis(3), constant_basis()):
        for _ in range(5):
            r = rng.uniform(-0.2, 0.2, 3)
            f, df = basis.evaluate(r)
            h = 1e-6
            fd = np.array([(basis.evaluate(r + h * e)[0] - basis.evaluate(r - h * e)[0]) / (2 * h)
                           for e in np.eye(3)])
            np.testing.assert_allclose(df, fd, atol=1e-8)


# ---------------------------------------------------------------------------
# The paper's set-up on the test model
# ---------------------------------------------------------------------------
def test_paper_setup_is_certified(paper_setup):
    res = paper_setup
    assert res.n_lmis == 216  # 27 points × 2³ sign combinations (paper §6.1, SPEC §2)
    assert res.n_lmis_solved == 180  # at ρ_φ = 0, sin ρ_φ = 0: 9 points × 4 duplicates
    assert res.grid.shape[0] >= 27
    cert = res.certificate
    assert cert.passed
    assert cert.max_lmi_eig_grid < 0 and cert.max_lmi_eig_dense < 0
    assert cert.n_lmis_dense == 125 * 8  # 5 points per axis
    assert res.solver == "CLARABEL"
    assert np.isfinite(res.gain_norm) and res.gain_norm > 0


def test_lmis_hold_on_an_even_denser_grid(paper_setup):
    """Oracle: eq. (19) re-evaluated on a 7×7×7 grid (not the certificate grid)."""
    res = paper_setup
    opts = res.options
    pts = grid_points(opts.rho_lower, opts.rho_upper, 7)
    A = np.array([a_of_rho(r) for r in pts])
    X = np.array([res.X(r) for r in pts])
    dX = np.array([res.dX(r) for r in pts])
    lam = lmi_max_eigenvalue(
        A[:, None], X[:, None], dX[:, None], **MATS, gamma=res.gamma,
        rate_bounds=opts.rate_bounds, signs=sign_combinations(3)[None],
    )
    assert lam < 0
    assert min(np.linalg.eigvalsh(x)[0] for x in X) > 0


def test_frozen_parameter_closed_loops_meet_gamma(paper_setup):
    """At frozen ρ the closed loop A + B2 F(ρ) is Hurwitz and ‖w → z‖∞ ≤ γ.

    Averaging eq. (19) over the sign combinations cancels the rate term, which
    leaves the bounded-real LMI of the frozen LTI plant; the H∞ norm is
    computed independently by Hamiltonian bisection.
    """
    res = paper_setup
    opts = res.options
    rng = np.random.default_rng(3)
    pts = np.vstack([res.grid, rng.uniform(opts.rho_lower, opts.rho_upper, (8, 3))])
    for r in pts:
        F = res.gain(r)
        Acl = a_of_rho(r) + B @ F
        assert np.max(np.linalg.eigvals(Acl).real) < 0
        Cz = np.vstack([C1, C2 + F])  # z = [C1 x; C2 x + u]
        assert hinf_norm(Acl, B, Cz) <= res.gamma * (1 + 1e-6)


def test_gamma_is_at_least_one_when_w_and_u_share_B(paper_setup):
    """With B1 = B2 and the position integrators of eq. (22), γ ≥ 1.

    A constant w is rejected only by u = −w (the rows of Ax = 0 force zero
    velocity and then u + w = 0), so T_{z2 w}(0) = −I and ‖T_zw‖∞ ≥ 1. γ_min
    approaches 1 only as the bound on X lets the gain grow (module docstring).
    """
    res = paper_setup
    assert 1.0 < res.gamma_min <= res.gamma <= res.options.backoff * res.gamma_min * (1 + 1e-6)
    r = res.grid[5]
    F = res.gain(r)
    Acl = a_of_rho(r) + B @ F
    T_uw0 = F @ np.linalg.solve(-Acl, B)  # u = F x, x(0) = (−Acl)⁻¹ B w
    np.testing.assert_allclose(T_uw0, -np.eye(3), atol=1e-9)


def test_gain_is_minus_B2T_X_inverse(paper_setup):
    r = np.array([0.03, -0.07, 4 * DEG])
    X = paper_setup.X(r)
    np.testing.assert_allclose(paper_setup.gain(r), -B.T @ np.linalg.inv(X), rtol=1e-10, atol=1e-12)
    assert paper_setup.gain(r).shape == (3, 6)
    f = paper_basis().evaluate(r)[0]
    np.testing.assert_allclose(X, np.einsum("j,jab->ab", f, paper_setup.X_basis))
    np.testing.assert_allclose(paper_setup.X_basis, np.swapaxes(paper_setup.X_basis, 1, 2))
    with pytest.raises(ValueError):
        paper_setup.gain([0.0, 0.0])


def test_result_is_json_serialisable(paper_setup):
    d = json.loads(json.dumps(paper_setup.to_dict()))
    assert d["gamma"] == paper_setup.gamma
    assert d["options"]["basis"] == "paper"
    assert d["certificate"]["passed"] is True
    np.testing.assert_array_equal(np.array(d["X_basis"]), paper_setup.X_basis)


# ---------------------------------------------------------------------------
# Role of the bounds and of the back-off
# ---------------------------------------------------------------------------
def test_backoff_trades_attenuation_for_a_smaller_gain(coarse):
    no_backoff = synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2, backoff=1.0))
    assert no_backoff.gamma == pytest.approx(no_backoff.gamma_min)
    assert no_backoff.epsilon == no_backoff.options.x_min
    assert coarse.gamma_min == pytest.approx(no_backoff.gamma_min, rel=1e-6)
    assert coarse.gamma > no_backoff.gamma
    assert coarse.gain_norm < 0.1 * no_backoff.gain_norm  # X better conditioned
    assert coarse.epsilon > 10 * coarse.options.x_min


@pytest.mark.slow
def test_a_looser_floor_on_X_lowers_gamma_min(coarse):
    """γ_min → 1 as x_min → 0 (B1 = B2): a larger floor gives a larger γ_min."""
    tight = synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2, x_min=0.05))
    assert tight.gamma_min > coarse.gamma_min > 1.0


@pytest.mark.slow
def test_cvxpy_interface_agrees_with_direct_clarabel(coarse):
    """A second formulation path (cvxpy's canonicalisation) gives the same optimum.

    Tolerances: both solves stop at a duality gap of 1e-6 (relative), so the
    optima agree to that order, not to round-off.
    """
    opts = LpvOptions(grid_points=2, interface="cvxpy")
    via_cvxpy = synthesize_lpv(a_of_rho, **MATS, options=opts)
    assert via_cvxpy.certificate.passed
    assert via_cvxpy.gamma_min == pytest.approx(coarse.gamma_min, rel=1e-5)
    assert via_cvxpy.epsilon == pytest.approx(coarse.epsilon, rel=1e-4)


# ---------------------------------------------------------------------------
# Refinement of the grid by the certificate
# ---------------------------------------------------------------------------
def _bumped(r):
    """Test model with anti-damping that peaks between grid points (ρ_x = 0.05)."""
    a = a_of_rho(r)
    a[:3, :3] += 5.0 * math.exp(-(((r[0] - 0.05) / 0.02) ** 2)) * np.eye(3)
    return a


@pytest.mark.slow
def test_failing_check_points_are_added_and_resolved():
    res = synthesize_lpv(_bumped, **MATS, options=LpvOptions(grid_points=2))
    assert res.refinements >= 1
    assert res.grid.shape[0] > 8
    assert np.any(np.isclose(res.grid[:, 0], 0.0))  # the mid-points of ρ_x were added
    assert res.certificate.passed


@pytest.mark.slow
def test_uncertifiable_gain_is_refused():
    with pytest.raises(SynthesisError, match="no certified gain.*check grid"):
        synthesize_lpv(_bumped, **MATS, options=LpvOptions(grid_points=2, max_refinements=0))


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(rho_lower=(0.1, -0.1, -0.1)), "P is empty.*rho_lower\\[0\\]"),
        (dict(rho_upper=(0.1, -0.1, 0.1)), "P is empty.*rho_lower\\[1\\]"),
        (dict(rate_bounds=(0.06, -0.06, 0.1)), "rate_bounds must be ≥ 0"),
        (dict(rate_bounds=(0.06, 0.06)), "same length"),
        (dict(rho_lower=(-0.1, -0.1, np.nan)), "finite"),
        (dict(grid_points=1), "grid_points must be an integer ≥ 2"),
        (dict(grid_points=(3, 3)), "grid_points must have 3 entries"),
        (dict(backoff=0.9), "backoff must be ≥ 1"),
        (dict(x_min=1.0, x_max=1.0), "x_min = 1.0 must be below x_max"),
        (dict(x_min=0.0), "x_min must be finite and > 0"),
        (dict(check_factor=1), "check_factor must be an integer ≥ 2"),
        (dict(time_limit_s=-1), "time_limit_s"),
        (dict(interface="magic"), "interface"),
        (
            dict(rho_lower=(-1, -1), rho_upper=(1, 1), rate_bounds=(1, 1)),
            "basis 'paper' is written for 3",
        ),
    ],
)
def test_bad_options_are_refused(kwargs, message):
    with pytest.raises(SynthesisError, match=message):
        LpvOptions(**kwargs)


def test_bad_inputs_are_refused():
    opts = LpvOptions(grid_points=2)
    with pytest.raises(SynthesisError, match="a_of_rho returned shape"):
        synthesize_lpv(lambda r: np.eye(5), **MATS, options=opts)
    with pytest.raises(SynthesisError, match="non-finite"):
        synthesize_lpv(lambda r: np.full((6, 6), np.nan), **MATS, options=opts)
    with pytest.raises(SynthesisError, match="inconsistent shapes"):
        synthesize_lpv(a_of_rho, **{**MATS, "C1": np.eye(5)}, options=opts)
    with pytest.raises(SynthesisError, match="B1 is zero"):
        synthesize_lpv(a_of_rho, **{**MATS, "B1": np.zeros((6, 3))}, options=opts)
    with pytest.raises(SynthesisError, match="not installed"):
        synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2, solver="NO_SUCH_SOLVER"))


def test_uncontrollable_unstable_mode_is_infeasible():
    """ṗ = p, decoupled from u: averaged over the signs, the position block of
    the Schur complement of (19) is 2 X22 + (X²)22 > 0 for every X > 0."""

    def a_bad(r):
        a = np.zeros((6, 6))
        a[3:, 3:] = np.eye(3)
        return a

    with pytest.raises(SynthesisError, match=r"infeasible on the 2×2×2 grid.*stabilisable"):
        synthesize_lpv(a_bad, **MATS, options=LpvOptions(grid_points=2))


def test_too_narrow_bounds_on_X_are_infeasible():
    """0.9 I ≤ X ≤ I at the grid points admits no solution.

    Averaged over the sign combinations (which removes the rate term), the
    position block of the Schur complement of (19) is X12 + X12ᵀ + (X²)22,
    and 0.9 I ≤ X ≤ I gives ‖X12‖ ≤ 0.05 and X22² ≥ 0.81 I, so that block is
    ≥ 0.71 I instead of negative definite.
    """
    with pytest.raises(SynthesisError, match=r"infeasible.*0\.9 I ≤ X\(ρ\) ≤ 1 I"):
        synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2, x_min=0.9, x_max=1.0))


def test_time_limit_is_reported():
    with pytest.raises(SynthesisError, match="time_limit_s"):
        synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(time_limit_s=1e-3))


# ---------------------------------------------------------------------------
# Disk cache (coopmanip.synthesis.cache; the numerical synthesis touches no file)
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_the_numerical_synthesis_writes_no_file(tmp_path, monkeypatch):
    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    res = synthesize_lpv(a_of_rho, **MATS, options=LpvOptions(grid_points=2))
    assert res.certificate.passed and not res.cache_hit and res.versions == {}
    assert list(tmp_path.iterdir()) == []


def test_cache_round_trip_skips_the_solver(tmp_path, monkeypatch):
    opts = LpvOptions(grid_points=2)
    first = synthesize_lpv_cached(a_of_rho, **MATS, options=opts, cache_dir=tmp_path)
    assert not first.cache_hit
    assert set(first.versions) >= {"cvxpy", "clarabel", "numpy", "coopmanip"}  # recorded with the entry
    files = sorted(p.suffix for p in tmp_path.iterdir())
    assert files == [".json", ".npz"]  # plain data, no pickle
    with np.load(next(tmp_path.glob("*.npz")), allow_pickle=False) as z:
        np.testing.assert_array_equal(z["X_basis"], first.X_basis)

    def no_solver(*args, **kwargs):
        raise AssertionError("the solver must not run on a cache hit")

    monkeypatch.setattr(lpv_solve, "_solve_sdp", no_solver)
    second = synthesize_lpv_cached(a_of_rho, **MATS, options=opts, cache_dir=tmp_path)
    assert second.cache_hit
    np.testing.assert_array_equal(second.X_basis, first.X_basis)
    assert second.gamma == first.gamma and second.gamma_min == first.gamma_min
    assert second.certificate == first.certificate and second.versions == first.versions
    np.testing.assert_array_equal(second.gain(np.zeros(3)), first.gain(np.zeros(3)))

    # a different A(ρ) is a different key: the solver is asked again
    with pytest.raises(AssertionError, match="must not run"):
        synthesize_lpv_cached(lambda r: 1.01 * a_of_rho(r), **MATS, options=opts, cache_dir=tmp_path)
    # so are different options
    with pytest.raises(AssertionError, match="must not run"):
        opts_other = LpvOptions(grid_points=2, backoff=1.3)
        synthesize_lpv_cached(a_of_rho, **MATS, options=opts_other, cache_dir=tmp_path)


def _cached_entry(tmp_path):
    """A fresh cache entry of the coarse problem: the result and its two files."""
    first = synthesize_lpv_cached(a_of_rho, **MATS, options=LpvOptions(grid_points=2), cache_dir=tmp_path)
    return first, next(tmp_path.glob("*.json")), next(tmp_path.glob("*.npz"))


def _solved_again_with_a_warning(tmp_path, first, match):
    with pytest.warns(RuntimeWarning, match=match):
        again = synthesize_lpv_cached(a_of_rho, **MATS, options=LpvOptions(grid_points=2), cache_dir=tmp_path)
    assert not again.cache_hit
    assert again.gamma == pytest.approx(first.gamma, rel=1e-12)  # the same problem solved again
    np.testing.assert_allclose(again.X_basis, first.X_basis)
    assert list(tmp_path.glob(".*.tmp*")) == []  # atomic writes leave no temporaries
    # the entry was rewritten: the next call is a clean hit with the true γ
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hit = synthesize_lpv_cached(a_of_rho, **MATS, options=LpvOptions(grid_points=2), cache_dir=tmp_path)
    assert hit.cache_hit and hit.gamma == again.gamma


def test_corrupt_cache_entry_is_refused_and_recomputed(tmp_path):
    first, _, npz = _cached_entry(tmp_path)
    npz.write_bytes(b"not an npz file")
    _solved_again_with_a_warning(tmp_path, first, "arrays were edited or damaged")


@pytest.mark.slow
def test_an_edited_gamma_in_the_record_is_detected(tmp_path):
    """A larger γ would still pass the LMIs (19); only the digest of the record can catch it."""
    first, json_path, _ = _cached_entry(tmp_path)
    meta = json.loads(json_path.read_text())
    meta["result"]["gamma"] = 2 * meta["result"]["gamma"]
    json_path.write_text(json.dumps(meta))
    _solved_again_with_a_warning(tmp_path, first, "record was edited or damaged")


@pytest.mark.slow
def test_edited_arrays_are_detected(tmp_path):
    first, _, npz = _cached_entry(tmp_path)
    with np.load(npz, allow_pickle=False) as z:
        X_basis, grid = np.array(z["X_basis"]), np.array(z["grid"])
    np.savez(npz, X_basis=1.01 * X_basis, grid=grid)  # a valid npz with other X_j
    _solved_again_with_a_warning(tmp_path, first, "arrays were edited or damaged")


@pytest.mark.slow
def test_a_consistently_forged_record_must_still_certify(tmp_path):
    """Digests recomputed after the edit: the re-certification on eq. (19) refuses γ below γ_min."""
    first, json_path, _ = _cached_entry(tmp_path)
    meta = json.loads(json_path.read_text())
    meta["result"]["gamma"] = 1.0  # below γ_min: the stored X cannot satisfy (19) there
    meta["digest"] = cache._digest(meta["key"], meta["result"], meta["npz_sha256"])
    json_path.write_text(json.dumps(meta))
    _solved_again_with_a_warning(tmp_path, first, "does not satisfy eq. \\(19\\)")
