"""The lane building blocks and the independence of lanes in a campaign block.

* Philox4x32-10 against the Random123 known-answer vectors (``tests/kat_vectors`` of the
  Random123 distribution, D. E. Shaw Research): they pin down the multipliers, the key
  schedule, the round function and the number of rounds.
* The vectorisable ``sincos``, ``tanh`` and ``log_unit`` against numpy's libm within a few
  ulps (their docstrings' claim).
* Sensor noise: standard normal moments, and a pure function of (seed, step, channel).
* Lanes: a diverging sample fails alone and leaves its block-mates' results unchanged bit
  for bit; per-lane disturbance frequencies and partial blocks give the lanes' single-run
  results.
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from coopmanip.campaign.runner import _own
from coopmanip.controllers.cooperative import CooperativeController, SqueezeLaw
from coopmanip.controllers.laws import GameTheoryLaw
from coopmanip.kernels.lanes import log_unit, normal_pair, philox4x32, sincos, tanh
from coopmanip.kernels.layout import STATUS_OK, IndexArrays
from coopmanip.kernels.loop import BLOCK, noise_table, run_blocks
from coopmanip.kernels.pack import (
    from_blocks,
    make_horizon,
    no_faults,
    no_recovery,
    pack_disturbances,
    pack_sensors,
    pack_systems,
    to_blocks,
)
from coopmanip.model.system import joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import WindowedSineDisturbance
from coopmanip.presets import paper_disturbance, paper_task
from coopmanip.synthesis.game import solve_game_theory

#: Random123 kat_vectors, the three "philox4x32 10" lines: counter (4 words), key (2), output (4).
PHILOX_KAT = [
    ((0x00000000, 0x00000000, 0x00000000, 0x00000000), (0x00000000, 0x00000000),
     (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF),
     (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@njit(cache=True)
def _philox(c, k):
    u = np.uint64
    return philox4x32(u(c[0]), u(c[1]), u(c[2]), u(c[3]), u(k[0]), u(k[1]))


@njit(cache=True)
def _elementwise(x, u):
    s, c, t, g = np.empty_like(x), np.empty_like(x), np.empty_like(x), np.empty_like(u)
    for i in range(x.size):
        s[i], c[i] = sincos(x[i])
        t[i] = tanh(x[i])
        g[i] = log_unit(u[i])
    return s, c, t, g


@njit(cache=True)
def _normals(seed, steps, pairs):
    out = np.empty((steps, pairs, 2))
    for k in range(steps):
        for p in range(pairs):
            out[k, p, 0], out[k, p, 1] = normal_pair(seed, k, p)
    return out


@pytest.mark.parametrize("counter, key, expected", PHILOX_KAT)
def test_philox_matches_the_random123_known_answers(counter, key, expected):
    assert tuple(int(w) for w in _philox(np.array(counter, np.int64), np.array(key, np.int64))) == expected


def test_elementwise_kernels_are_accurate_to_a_few_ulps():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-10, 10, 20000), rng.uniform(-1e3, 1e3, 2000), [0.0, np.pi / 2, -np.pi]])
    u = np.concatenate([rng.uniform(0, 1, 20000), 2.0 ** -rng.uniform(0, 53, 2000), [1.0, 2.0**-53, 0.5]])
    s, c, t, g = _elementwise(x, u)
    # 4 ulps of the result (plus 2e-16 absolute near zeros of sin/cos/tanh/log): "a few ulps"
    for got, want in ((s, np.sin(x)), (c, np.cos(x)), (t, np.tanh(x)), (g, np.log(u))):
        assert np.all(np.abs(got - want) <= 4 * np.spacing(np.abs(want)) + 2e-16)


def test_sensor_noise_is_standard_normal_and_a_pure_function_of_its_counter():
    z = _normals(7, 2000, 10)
    flat = z.ravel()
    n = flat.size  # 40 000 variates: the standard errors below are 0.005 (mean), 0.007 (var)
    assert abs(flat.mean()) < 5 * 1 / np.sqrt(n)
    assert abs(flat.var() - 1.0) < 5 * np.sqrt(2 / n)
    assert abs(np.mean(flat**4) - 3.0) < 5 * np.sqrt(96 / n)  # kurtosis of a normal
    assert abs(np.corrcoef(z[:, :, 0].ravel(), z[:, :, 1].ravel())[0, 1]) < 5 / np.sqrt(n / 2)
    # the same (seed, step, pair) gives the same pair wherever it is asked for
    assert np.array_equal(_normals(7, 5, 3), z[:5, :3])
    assert not np.array_equal(_normals(8, 5, 3), z[:5, :3])
    table = noise_table(7, 4, 6)  # rows: step; columns: q (6), q̇ (6), h (6) channels = pairs 0..8
    assert np.array_equal(table.reshape(5, 9, 2), z[:5, :9])


# --- lanes ------------------------------------------------------------------------------------

STEPS = 300


def _controller():
    sol = solve_game_theory(gamma=4.0, Q1=np.eye(3), Q2=10 * np.eye(3), Q12=np.zeros((3, 3)), R=np.eye(3))
    return CooperativeController(uarm2_system(underactuated=True), paper_task(), GameTheoryLaw(sol),
                                 SqueezeLaw(0.9, 0.0), 1e-3)


def _samples(n, seed):
    """Different true plants per sample: friction, object mass, disturbance amplitude and phase."""
    rng = np.random.default_rng(seed)
    systems, dists = [], []
    for _ in range(n):
        s = uarm2_system(underactuated=True, viscous=(rng.uniform(0.0, 0.05),) * 3,
                         coulomb=(rng.uniform(0.0, 0.04),) * 3)
        d = paper_disturbance(rng.uniform(0.0, 2.0))
        systems.append(s)
        dists.append(WindowedSineDisturbance(d.amplitude, d.frequency, tuple(rng.uniform(-np.pi, np.pi, 6)),
                                             d.center, d.width))
    return systems, dists


def _run(ctl, systems, dists, seeds):
    """The campaign path: lanes cut into blocks of BLOCK, run on two threads."""
    n = len(systems)
    x0 = np.asarray(paper_task().reference(0.0)[0])
    hz = make_horizon(dt=1e-3, steps=STEPS, r_steps=STEPS, substeps=1, max_speed=50.0, rho_bound=np.full(3, 0.05),
                      rate_bound=np.full(3, 0.5), x0=x0, q0=joint_state(ctl.system, x0))
    St, counts = to_blocks(pack_systems(systems), BLOCK)
    D, _ = to_blocks(pack_disturbances(dists, 6), BLOCK)
    N, _ = to_blocks(pack_sensors([[1e-4, 1e-3, 1e-2]] * n, seeds), BLOCK)
    nblk = counts.size
    out = IndexArrays(*(np.zeros((nblk, BLOCK)) for _ in range(3)), np.zeros((nblk, 3, BLOCK)),
                      np.zeros((nblk, 3, BLOCK)), np.zeros((nblk, BLOCK)), np.zeros((nblk, BLOCK), np.int64),
                      np.zeros((nblk, BLOCK), np.int64))
    F, _ = to_blocks(no_faults(n), BLOCK)
    ctrl = _own(ctl.pack())
    run_blocks(St, pack_systems([ctl.system] * BLOCK), ctrl, D, N, hz, counts, out, F, no_recovery(ctrl), threads=2)
    return from_blocks(out, n)


def _assert_lanes_equal(a, b, lanes):
    for name, x, y in zip(IndexArrays._fields, a, b):
        np.testing.assert_array_equal(x[..., lanes], y[..., lanes], err_msg=name)


def test_a_diverging_sample_fails_alone():
    """Sample 3's disturbance ×5·10⁴ makes it fail; every other lane of its block gives exactly the
    results it gives without that sample, and the failing lane gives its own single-lane result."""
    ctl = _controller()
    n = BLOCK + 5  # one full block and a partial one
    systems, dists = _samples(n, seed=5)
    seeds = np.arange(n) + 11
    bad = 3
    loud = list(dists)
    d = dists[bad]
    loud[bad] = WindowedSineDisturbance(tuple(5e4 * a for a in d.amplitude), d.frequency, d.phase, d.center, d.width)
    calm, noisy = _run(ctl, systems, dists, seeds), _run(ctl, systems, loud, seeds)
    assert np.all(calm.status == STATUS_OK)
    assert noisy.status[bad] != STATUS_OK and noisy.fail_step[bad] < STEPS
    others = np.arange(n) != bad
    _assert_lanes_equal(noisy, calm, others)
    alone = _run(ctl, [systems[bad]], [loud[bad]], seeds[bad:bad + 1])
    for name, x, y in zip(IndexArrays._fields, noisy, alone):
        np.testing.assert_array_equal(x[..., bad], y[..., 0], err_msg=name)


def test_lane_results_do_not_depend_on_block_position_or_shared_time_functions():
    """Per-sample frequencies (the unshared disturbance path) and any position in a block give a
    sample the results it has alone."""
    ctl = _controller()
    systems, dists = _samples(3, seed=9)
    d = dists[1]
    dists[1] = WindowedSineDisturbance(d.amplitude, tuple(1.3 * w for w in d.frequency), d.phase, d.center, d.width)
    seeds = np.array([4, 5, 6])
    together = _run(ctl, systems, dists, seeds)
    assert np.all(together.status == STATUS_OK)
    for b in range(3):
        alone = _run(ctl, [systems[b]], [dists[b]], seeds[b:b + 1])
        for name, x, y in zip(IndexArrays._fields, together, alone):
            np.testing.assert_array_equal(x[..., b], y[..., 0], err_msg=name)
