"""Performance indexes of paper §6 (SPEC §2) against analytic integrals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.experiments.indexes import (
    IndexError_,
    l2_tracking_error,
    performance_indexes,
    squeeze_effort,
    torque_effort,
    tracking_error,
)

DT = 0.001


def _arrays(n: int = 1001, dt: float = DT, n_q: int = 6, m: int = 2) -> dict[str, np.ndarray]:
    t = np.arange(n) * dt
    z3 = np.zeros((n, 3))
    return dict(t=t, x_o=z3.copy(), x_o_des=z3.copy(), dx_o=z3.copy(), dx_o_des=z3.copy(),
                tau=np.zeros((n, n_q)), h_oS=np.zeros((n, 3 * m)))


def test_constant_torque_gives_abs_tau_times_t_r():
    # E[τ] = Σ_j |τ_j| t_r for constant torques (zero-order hold: exact).
    a = _arrays()
    a["tau"][:] = [0.1, -0.2, 0.0, 0.3, -0.05, 0.0]
    ix = performance_indexes(a, t_r=1.0)
    assert ix.E_tau == pytest.approx(0.65 * 1.0, rel=1e-12)


def test_zero_order_hold_counts_each_sample_over_its_own_interval():
    # τ_k held on [t_k, t_k+1): only samples before t_r count, each for dt; a step at the
    # last sample before t_r must not leak past t_r.
    a = _arrays(n=11, dt=0.1, n_q=1)
    a["tau"][:, 0] = np.arange(11)  # τ_k = k
    assert torque_effort(a["t"], a["tau"], 1.0) == pytest.approx(0.1 * sum(range(10)), rel=1e-12)
    # t_r between samples: the partial interval [0.9, 0.95) of τ_9 counts for 0.05 s.
    assert torque_effort(a["t"], a["tau"], 0.95) == pytest.approx(0.1 * sum(range(9)) + 9 * 0.05, rel=1e-12)


def test_linear_position_error_matches_the_trapezoid_of_its_square():
    # x error = a t (x only) and velocity error = a: ‖x̃‖² = a²(1 + t²). The exact integral over
    # [0, T] is a²(T + T³/3); the composite trapezoid of t² with step h is exactly T³/3 + T h²/6,
    # so the index must equal sqrt(a²(T + T³/3 + T h²/6) / T) to round-off.
    a_, T = 0.01, 1.0
    arr = _arrays()
    arr["x_o"][:, 0] = a_ * arr["t"]
    arr["dx_o"][:, 0] = a_
    expected = np.sqrt(a_**2 * (T + T**3 / 3 + T * DT**2 / 6) / T)
    assert performance_indexes(arr, t_r=T).L2_x == pytest.approx(expected, rel=1e-12)
    # and it converges to the exact value as h → 0 (the bias is O(h²))
    assert expected == pytest.approx(np.sqrt(a_**2 * (1 + 1 / 3)), rel=1e-6)


def test_error_is_actual_minus_desired_and_orientation_wraps():
    x = np.array([[0.0, 0.0, np.pi - 0.01]])
    xd = np.array([[0.0, 0.0, -np.pi + 0.01]])
    e = tracking_error(x, xd, np.zeros((1, 3)), np.zeros((1, 3)))
    assert e[0, 5] == pytest.approx(-0.02, abs=1e-12)  # wrapped, not 2π − 0.02


def test_squeeze_effort_linear_in_time_is_exact():
    # |h_oS,i| = c_i t: trapezoid exact for linear integrands; Σ c_i T²/2.
    arr = _arrays()
    c = np.array([1.0, -2.0, 0.5, -1.0, 2.0, -0.5])
    arr["h_oS"][:] = arr["t"][:, None] * c
    assert performance_indexes(arr, t_r=1.0).E_h_oS == pytest.approx(np.abs(c).sum() / 2, rel=1e-12)
    # t_r between samples: the integrand is interpolated linearly, still exact.
    assert squeeze_effort(arr["t"], arr["h_oS"], 0.5005) == pytest.approx(np.abs(c).sum() * 0.5005**2 / 2, rel=1e-9)


def test_l2_of_a_constant_error_is_its_norm():
    arr = _arrays()
    arr["x_o"][:] = [0.003, -0.004, 0.0]
    assert performance_indexes(arr, t_r=0.5).L2_x == pytest.approx(0.005, rel=1e-12)


def test_refuses_t_r_beyond_the_trajectory_and_missing_arrays():
    arr = _arrays(n=11)
    with pytest.raises(IndexError_, match="beyond the end"):
        performance_indexes(arr, t_r=0.02)
    del arr["h_oS"]
    with pytest.raises(IndexError_, match="h_oS"):
        performance_indexes(arr, t_r=0.005)


@settings(max_examples=30, deadline=None)
@given(k=st.floats(-50, 50, allow_nan=False), seed=st.integers(0, 2**16), t_r=st.floats(0.002, 0.05))
def test_indexes_scale_with_the_magnitude_of_their_signals(k, seed, t_r):
    # Each index is absolutely homogeneous of degree 1: scaling the signal by k scales it by |k|.
    rng = np.random.default_rng(seed)
    t = np.arange(51) * DT
    x, tau, h = rng.normal(size=(51, 6)) * 1e-2, rng.normal(size=(51, 6)), rng.normal(size=(51, 6))
    assert l2_tracking_error(t, k * x, t_r) == pytest.approx(abs(k) * l2_tracking_error(t, x, t_r), rel=1e-9, abs=1e-15)
    assert torque_effort(t, k * tau, t_r) == pytest.approx(abs(k) * torque_effort(t, tau, t_r), rel=1e-9, abs=1e-15)
    assert squeeze_effort(t, k * h, t_r) == pytest.approx(abs(k) * squeeze_effort(t, h, t_r), rel=1e-9, abs=1e-15)
