"""The block (structure-of-arrays) batch kernel against the per-sample batch kernel.

``run_batch_simd`` integrates the same equations with the same RK4 steps, the same
seeded sensor noise and the same disturbance as ``run_batch``. It differs only in the
order of floating-point operations (unpivoted
elimination of the positive-definite systems, Cramer's rule for 3 × 3 solves, the
angle-addition form of the disturbance sine) and in sine/cosine/tanh kernels accurate
to a few ulps. Each of these changes a result by a few ulps per step; over a few
hundred closed-loop steps the indexes agree to about 1e-13 relative, so 1e-9 relative
leaves a wide margin while still catching any modelling difference (which shows at
1e-6 or more).
"""

from __future__ import annotations

import numpy as np
import pytest

from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw, GameTheoryLaw
from coopmanip.kernels.batch import NB, run_batch_simd
from coopmanip.kernels.chain import STATUS_OK
from coopmanip.kernels.loop import N_INDEX, run_batch
from coopmanip.kernels.pack import pack_controller, pack_system
from coopmanip.model.system import joint_state
from coopmanip.model.uarm2 import paper_disturbance, paper_task, uarm2_system
from coopmanip.synthesis.game import solve_game_theory

RTOL = 1e-9  # module docstring: operation order and ulp-accurate kernels only
NOISE = np.array([1e-4, 1e-3, 1e-2])  # σ_q, σ_dq, σ_h as in tests/test_kernels.py
STEPS = 300
B = NB + 5  # not a multiple of the block size: one full block and one partial block


def _game_law():
    """The paper's game-theory weights (§6.1)."""
    return GameTheoryLaw(solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3)))


@pytest.fixture(scope="module")
def lpv_law():
    """The quasi-LPV design of tests/test_kernels.py (paper §6.1, P narrowed to ±0.08 m)."""
    from coopmanip.controllers.design import error_input_matrix, quasi_lpv_a
    from coopmanip.controllers.laws import LpvLaw
    from coopmanip.synthesis.lpv import LpvOptions, synthesize_lpv

    Bm = error_input_matrix()
    syn = synthesize_lpv(quasi_lpv_a(uarm2_system(), paper_task()), B1=Bm, B2=Bm, C1=np.eye(6), C2=np.zeros((3, 6)),
                         options=LpvOptions(rho_lower=(-0.08, -0.08, -np.radians(9)), rho_upper=(0.08, 0.08, np.radians(9))))
    return LpvLaw(syn)


def _samples(under, n, seed):
    """Different true plants per sample: masses, friction, disturbance amplitude and phase."""
    rng = np.random.default_rng(seed)
    Pt, dist = [], []
    for _ in range(n):
        s = uarm2_system(underactuated=under, viscous=(rng.uniform(0.0, 0.05),) * 3, coulomb=(rng.uniform(0.0, 0.04),) * 3)
        P = pack_system(s)
        # object mass and inertia ±10 % (packed after the arms: v_s, m_o, I_o, g)
        P[-4] *= rng.uniform(0.9, 1.1)
        P[-3] *= rng.uniform(0.9, 1.1)
        Pt.append(P)
        d = paper_disturbance(rng.uniform(0.0, 2.0)).vector()
        d[12:18] = rng.uniform(-np.pi, np.pi, 6)  # phases
        dist.append(d)
    return np.stack(Pt), np.stack(dist)


def _run(kernel, ctl, Pt, dist, steps=STEPS, seeds=None):
    ci, cf, Xb = pack_controller(ctl)
    nominal = ctl.system
    x0 = np.asarray(paper_task().reference(0.0)[0])
    q0 = joint_state(nominal, x0)
    n = Pt.shape[0]
    seeds = np.arange(n) + 11 if seeds is None else seeds
    index, status, fail = np.zeros((n, N_INDEX)), np.zeros(n, np.int64), np.zeros(n, np.int64)
    kernel(Pt, pack_system(nominal), nominal.m, ci, cf, Xb, dist, x0, q0, 1e-3, steps, 1, steps, 50.0,
           np.full(3, 0.05), np.full(3, 0.5), NOISE, seeds, index, status, fail)
    return index, status, fail


def _controller(under, law, squeeze, lpv_law):
    laws = {"ct": lambda: ComputedTorqueLaw(np.full(3, 100.0), np.full(3, 20.0)), "game": _game_law,
            "lpv": lambda: lpv_law}
    return CooperativeController(uarm2_system(underactuated=under), paper_task(), laws[law](),
                                 SqueezeLaw(0.9, 0.0) if squeeze else None, 1e-3)


def _assert_close(a, b):
    scale = np.maximum(np.abs(b), 1e-12)
    worst = float(np.max(np.abs(a - b) / scale))
    assert worst <= RTOL, f"indexes differ by {worst:.3g} relative"


@pytest.mark.parametrize("squeeze", [True, False], ids=["squeeze", "no-squeeze"])
@pytest.mark.parametrize("law", ["game", "lpv", "ct"])
@pytest.mark.parametrize("under", [False, True], ids=["full", "under"])
def test_block_kernel_equals_batch(under, law, squeeze, lpv_law):
    ctl = _controller(under, law, squeeze, lpv_law)
    Pt, dist = _samples(under, B, seed=3)
    ref = _run(run_batch, ctl, Pt, dist)
    new = _run(run_batch_simd, ctl, Pt, dist)
    assert np.all(ref[1] == STATUS_OK)
    np.testing.assert_array_equal(new[1], ref[1])
    np.testing.assert_array_equal(new[2], ref[2])
    _assert_close(new[0], ref[0])


def test_divergent_sample_fails_alone(lpv_law):
    """A sample pushed out of reach fails with the scalar kernel's status and step; its block-mates
    give exactly the results they give without it (lanes are independent)."""
    ctl = _controller(True, "game", True, lpv_law)
    Pt, dist = _samples(True, B, seed=5)
    bad = 3
    huge = dist.copy()
    huge[bad, :6] *= 5e4
    ref = _run(run_batch, ctl, Pt, huge)
    new = _run(run_batch_simd, ctl, Pt, huge)
    assert ref[1][bad] != STATUS_OK and ref[2][bad] < STEPS
    np.testing.assert_array_equal(new[1], ref[1])
    np.testing.assert_array_equal(new[2], ref[2])
    _assert_close(new[0], ref[0])
    calm = _run(run_batch_simd, ctl, Pt, dist)
    others = np.arange(B) != bad
    np.testing.assert_array_equal(new[0][others], calm[0][others])
    np.testing.assert_array_equal(new[1][others], calm[1][others])


def test_per_sample_frequencies_and_small_batches(lpv_law):
    """Different ω_j per sample (no shared time functions) and batches smaller than a block."""
    ctl = _controller(False, "game", True, lpv_law)
    Pt, dist = _samples(False, 3, seed=9)
    dist[1, 6:12] *= 1.3
    for n in (1, 3):
        ref = _run(run_batch, ctl, Pt[:n], dist[:n], steps=200)
        new = _run(run_batch_simd, ctl, Pt[:n], dist[:n], steps=200)
        np.testing.assert_array_equal(new[1], ref[1])
        np.testing.assert_array_equal(new[2], ref[2])
        _assert_close(new[0], ref[0])
