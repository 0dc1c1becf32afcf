"""The plant's step: the stiffness rule against theory, and the bundled runs converged at the step it picks.

The plant integrates each control period in ``N`` RK4 substeps chosen by
:func:`coopmanip.plant.choose_plant_step`: the fewest with ``h λ_max ≤ 2.785 / 2``, ``λ_max`` the
friction's fastest rate against the reduced inertia along the task. Oracles: RK4's stability
polynomial (the limit), the plant's own accelerations differentiated numerically (the rate ``λ``,
a second formulation: the KKT solve of ``constrained_dynamics`` against the eigenvalue problem),
and self-convergence: halving the step from the chosen one leaves the paper's indexes unchanged
to 0.05 % (the plant's stated accuracy; measured: < 1e-5 % planar and spatial, < 1e-5 % with redundant arms).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.experiments.build import build_experiment
from coopmanip.experiments.indexes import performance_indexes
from coopmanip.experiments.scenario import ScenarioError, load_scenario
from coopmanip.model.system import chain_terms, joint_state
from coopmanip.model.uarm2 import uarm2_system
from coopmanip.plant import (
    MAX_SUBSTEPS,
    RK4_STABILITY_LIMIT,
    STEP_SAFETY,
    Plant,
    SimulationError,
    check_substeps,
    choose_plant_step,
    constrained_dynamics,
    friction_stiffness,
    substeps_for,
)
from coopmanip.presets import paper_task
from coopmanip.simulation import simulate

X0 = np.asarray(paper_task().reference(0.0)[0])


def rk4_amplification(z):
    """RK4's factor per step on ``ẏ = λ y``, ``z = h λ``: the Taylor polynomial of ``e^z`` to 4th order."""
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def test_rk4_stability_limit_is_the_root_of_the_amplification():
    """``|R(z)| ≤ 1`` on ``[−2.7853, 0]`` and not beyond: the real root of ``R(z) = 1``, ``z ≠ 0``."""
    roots = np.roots([1 / 24, 1 / 6, 1 / 2, 1])  # (R(z) − 1) / z
    real = roots[np.abs(roots.imag) < 1e-12].real
    assert real.size == 1 and real[0] == pytest.approx(-RK4_STABILITY_LIMIT, abs=1e-9)
    z = -np.linspace(0, RK4_STABILITY_LIMIT - 1e-9, 2001)
    assert np.all(np.abs(rk4_amplification(z)) <= 1)
    assert abs(rk4_amplification(-RK4_STABILITY_LIMIT - 1e-6)) > 1


def plant_rate_jacobian(system, x_o, eps=1e-7):
    """``∂ẍ_o/∂ẋ_o`` at rest by central differences of the plant's constrained dynamics (the KKT solve)."""
    n = system.n
    cols = []
    for k in range(n):
        dv = np.zeros(n)
        dv[k] = eps
        acc = []
        for v in (dv, -dv):
            q, dq = joint_state(system, x_o, v)
            acc.append(constrained_dynamics(system, x_o, v, q, dq, np.zeros(system.n_q)).ddx_o)
        cols.append((acc[0] - acc[1]) / (2 * eps))
    return np.array(cols).T


@settings(max_examples=25, deadline=None)
@given(viscous=st.floats(0.0, 0.5), coulomb=st.floats(0.0, 0.5), v_s=st.floats(1e-3, 1.0),
       offset=st.tuples(st.floats(-0.03, 0.03), st.floats(-0.03, 0.03), st.floats(-0.3, 0.3)),
       under=st.booleans())
def test_friction_stiffness_is_the_fastest_rate_of_the_plant(viscous, coulomb, v_s, offset, under):
    """At rest the friction is linear in the Coulomb band, the Coriolis and constraint-bias terms are
    quadratic in the velocity: the plant's ``∂ẍ_o/∂ẋ_o`` is ``−M̄⁻¹ B_qᵀ D B_q``, whose largest rate is
    :func:`friction_stiffness`. Central differences with ε = 1e-7 rad/s ≪ v_s: truncation
    O(ε²/v_s²) ≤ 1e-8 relative, round-off ≈ 1e-16 · |ẍ| / ε; tolerance 1e-6 relative (+1e-6 s⁻¹)."""
    system = uarm2_system(underactuated=under, viscous=(viscous,) * 3, coulomb=(coulomb,) * 3,
                          coulomb_velocity=v_s)
    x_o = X0 + np.asarray(offset)
    rates = -np.linalg.eigvals(plant_rate_jacobian(system, x_o))
    lam, q = friction_stiffness(system, x_o)
    assert np.max(np.abs(rates.imag)) <= 1e-6 * (1 + lam)  # a damping: real rates
    assert lam == pytest.approx(rates.real.max(), rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(q, joint_state(system, x_o, np.zeros(3))[0], atol=1e-12)


def test_friction_stiffness_of_one_joint_in_closed_form():
    """Only joint 1 of arm 1 with friction (b + c/v_s = 1 + 0.3/0.01 = 31 N m s/rad): ``K = d b bᵀ``
    (``b`` that joint's row of B_q) has rank one, so ``λ_max = d bᵀ M̄⁻¹ b``."""
    system = uarm2_system()
    arm1 = dataclasses.replace(system.arms[0], viscous=(1.0, 0.0, 0.0), coulomb=(0.3, 0.0, 0.0))
    one = dataclasses.replace(system, arms=(arm1, system.arms[1]))
    q, dq = joint_state(one, X0, np.zeros(3))
    terms = chain_terms(one, X0, np.zeros(3), q, dq)
    b = terms.B[3]
    M_bar = terms.B.T @ terms.M @ terms.B
    assert friction_stiffness(one, X0)[0] == pytest.approx(31.0 * b @ np.linalg.solve(M_bar, b), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(stiffness=st.floats(0.0, 1e6), dt=st.floats(1e-5, 0.1))
def test_substeps_are_the_fewest_within_the_bound(stiffness, dt):
    """The rule's promise: ``(dt/N) λ ≤ 2.785/2`` and ``N − 1`` substeps would exceed it."""
    bound = RK4_STABILITY_LIMIT / STEP_SAFETY
    n = substeps_for(stiffness, dt)
    assert n >= 1 and dt / n * stiffness <= bound * (1 + 1e-9)
    if n > 1:
        assert dt / (n - 1) * stiffness > bound


@pytest.mark.parametrize("bad", [0, -1, MAX_SUBSTEPS + 1, 2.5, 2.0, "fast", True, None])
def test_bad_substeps_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=r"^substeps: must be \"auto\" or a whole number .* got "):
        Plant(uarm2_system(), substeps=bad)
    with pytest.raises(ScenarioError, match=r"simulation\.plant_substeps: must be \"auto\" or a whole number"):
        load_scenario("uarm2-full-game", [f"simulation.plant_substeps={json.dumps(bad)}"])
    assert check_substeps(MAX_SUBSTEPS) == MAX_SUBSTEPS and check_substeps(np.int64(3)) == 3


def test_a_stiffness_beyond_the_most_substeps_is_refused_naming_dt():
    """v_s = 1e-7 rad/s makes the Coulomb band 1e5 × steeper than the bundled one: λ ≈ 6e7 s⁻¹."""
    stiff = uarm2_system(coulomb=(0.05,) * 3, coulomb_velocity=1e-7)
    with pytest.raises(SimulationError, match=r"^simulation\.dt: the plant's friction stiffness .* more than the 256"):
        choose_plant_step(stiff, 1e-3, X0[None])


def test_auto_stepped_directly_decides_at_the_state():
    """A plant stepped outside :func:`simulate` with ``"auto"`` takes the rule's count at the state's pose."""
    system = uarm2_system(viscous=(0.05,) * 3, coulomb=(0.3,) * 3)  # λ ≈ 4000 s⁻¹: 3 substeps at 1 ms
    n = choose_plant_step(system, 1e-3, X0[None]).substeps
    assert n > 1
    state = Plant(system).initial_state(X0)
    tau = np.array([0.1, -0.05, 0.02, 0.08, 0.03, -0.01])
    np.testing.assert_array_equal(Plant(system).step(state, tau, 1e-3).x_o,
                                  Plant(system, substeps=n).step(state, tau, 1e-3).x_o)


# --- the bundled runs at the chosen step and at half of it ---------------------------------------


def indexes_at(experiment, substeps: int, duration: float) -> np.ndarray:
    plant = dataclasses.replace(experiment.plant, substeps=substeps)
    traj = simulate(plant, experiment.controller, duration, switch=experiment.switch)
    ix = performance_indexes(traj.arrays(), t_r=duration)
    return np.array([ix.L2_x, ix.E_tau, ix.E_h_oS])


@pytest.mark.parametrize("name, duration", [
    ("uarm2-full-game", 5.0),
    ("uarm2-under-game", 5.0),
    # 1 s of the 5 s task, the first waypoint segment's acceleration from rest: the wrist-3 joints
    # start in their Coulomb band (λ_max ≈ 6150 s⁻¹); there one substep (the plant before this rule)
    # is 6.7 % off in L2[x̃] and 7.4 % in E[h_oS] from ten, two are 0.7 % off: the test separates them.
    # The whole 5 s run takes ≈ 5× longer and converges alike (measured: < 1e-5 % at 5 against 20).
    ("ur5e-full-game", 1.0),
    # redundant arms, the state with self-motion (measured: 2 substeps against 4 differ by < 3e-8 relative)
    ("panda-full-game", 1.0),
    ("panda-under-game", 1.0),
])
@pytest.mark.slow
def test_indexes_converged_at_the_chosen_step(name, duration):
    """L2[x̃], E[τ] and E[h_oS] change by less than 0.05 % when the plant's step is halved from the
    one the rule picks (the rule itself being at h λ_max ≤ 1.39 on every bundled case)."""
    if name.startswith("ur5e"):
        pytest.importorskip("pinocchio")
    sc = load_scenario(name, [f"simulation.duration={duration}"])
    experiment = build_experiment(sc)
    step = experiment.plant_step
    assert step.rule == "auto" and experiment.plant.substeps == step.substeps
    assert step.step * step.stiffness <= RK4_STABILITY_LIMIT / STEP_SAFETY
    chosen = indexes_at(experiment, step.substeps, duration)
    halved = indexes_at(experiment, 2 * step.substeps, duration)
    np.testing.assert_allclose(chosen, halved, rtol=5e-4, atol=0)


def test_scenario_override_and_the_summary_record(tmp_path):
    """``plant_substeps = 3`` is taken as given (rule "fixed"); summary.json records the step, the
    count and the rule; the default records "auto" with the stiffness it was decided on."""
    from coopmanip.experiments.run import run_scenario
    from coopmanip.io.results import summary_dict

    fixed = run_scenario(load_scenario("uarm2-full-game", ["simulation.duration=0.02", "simulation.plant_substeps=3"]))
    record = summary_dict(fixed)
    assert record["plant_substeps"] == 3 and record["plant_step"] == pytest.approx(1e-3 / 3, rel=1e-15)
    assert record["plant_step_rule"]["rule"] == "fixed"
    auto_run = run_scenario(load_scenario("uarm2-full-game", ["simulation.duration=0.02"]))
    auto = summary_dict(auto_run)
    rule = auto["plant_step_rule"]
    assert auto["plant_substeps"] == substeps_for(rule["stiffness_per_s"], 1e-3) == 1
    assert rule["rule"] == "auto" and math.isclose(rule["h_times_stiffness"], 1e-3 * rule["stiffness_per_s"])
    assert rule["stiffness_per_s"] > 0
    assert not np.array_equal(fixed.trajectory.x_o, auto_run.trajectory.x_o)  # the override reached the plant


def test_a_campaign_takes_the_builds_count_in_every_lane():
    """The batched lanes and the per-sample replays share one count, the build's (decided once on the
    base truth); a stiffer Coulomb level (0.3 N m: λ_max ≈ 4100 s⁻¹) makes it 3."""
    from coopmanip.campaign.runner import campaign_inputs

    sc = load_scenario("uarm2-full-game", ["simulation.duration=0.05", "plant.coulomb=0.3"])
    step = build_experiment(sc).plant_step
    assert step.substeps == 3 and step.rule == "auto"
    assert campaign_inputs(sc).substeps == 3
    fixed = load_scenario("uarm2-full-game", ["simulation.duration=0.05", "simulation.plant_substeps=2"])
    assert campaign_inputs(fixed).substeps == 2
