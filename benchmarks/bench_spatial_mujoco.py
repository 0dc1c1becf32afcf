"""Two UR5e arms carrying the 1.5 kg box, 1 ms steps: coopmanip's plant and closed loop beside MuJoCo.

The MuJoCo baseline (a benchmark-only dependency: ``pip install mujoco``, or the ``bench`` extra)
models the same system:

* each arm is the URDF text the plant uses (``UrdfArm.urdf``), loaded by MuJoCo's own URDF
  importer (with the MuJoCo compiler directive ``fusestatic="false"``, so that ``tool0`` stays a
  body) and attached to the world at the arm's base pose (``MjSpec.attach``);
* the box is a free body with the same mass and inertia (about its COM, object axes);
* each grasp is a weld equality constraint between the arm's ``tool0`` and the box, the relative
  pose being the grasp's (SPEC §5);
* gravity (0, 0, −9.81), no contacts (the URDF has no collision geometry; contacts disabled), no
  joint limits (our plant has none), no damping or armature, 1 ms steps.

MuJoCo's welds are soft constraints solved by its iterative solver (Newton), the loop closure
holding to the constraint's softness; our plant solves the constraint exactly and closes the loop
by inverse kinematics at every RK4 stage. MuJoCo is timed with its default welds (solref 0.02 1,
solimp 0.9 0.95: the box sags, the arms fall away from the holding torque within the run) and with
stiff ones (solref 2 ms 1, solimp 0.9999 0.9999: accelerations within 4 % of the exact ones, the
box held to mm), each with two integrators: ``Euler`` (its default, semi-implicit) and ``RK4``
(the same integrator as our plant, four force evaluations a step).

Before timing, the MuJoCo model is checked against Pinocchio: total mass, gravity torques
``g(q)`` and the joint-space inertia ``M(q)`` of each arm at the start pose, the weld residual at
the start state, and the accelerations under the holding torque and under zero torque (where
MuJoCo's soft welds and our exact constraint agree to the constraint's softness).

Timed, in the same run, each call separately (median and mean µs: the machines are shared, the
median is the cost without the other jobs' interruptions):

* MuJoCo: 5000 ``mj_step`` calls under a constant joint torque (the one that holds the box at
  rest, from the nominal model's eq. (6), applied as ``qfrc_applied``);
* coopmanip: the plant's RK4 step under the same torque (the box then stays at rest, so its
  inverse kinematics converge at once); the closed loop of the bundled example (computed torque,
  squeeze law, friction and a parameter error in the plant, the 5 s ``box_task``):
  ``simulate(..., engine="reference")``'s wall and CPU time, ``simulate(..., engine="compiled")``'s (the
  whole loop in one compiled call, :mod:`coopmanip.controllers.spatial_loop`) with its ratios to
  ``mj_step`` alone and to ``mj_step`` plus the same controller step in Python (what a user of MuJoCo
  would run), then the reference loop written out with
  plant step, plant outputs and controller step timed call by call, then physics only: a fresh
  plant stepped along the same motion with the loop's torques (what ``mj_step`` is compared with);
* with ``--baseline SRC``, the coopmanip at ``SRC`` (e.g. the starting commit's ``src/``) the same
  way, in a child process of this run, before this checkout's.

    python benchmarks/bench_spatial_mujoco.py [--duration 5] [--baseline <checkout>/src]

Only public coopmanip functions are used, so the same script times an older checkout.
"""

from __future__ import annotations

import argparse
import inspect
import time

import numpy as np

from coopmanip.controllers.cooperative import CooperativeController, Measurement, SqueezeLaw
from coopmanip.controllers.laws import ComputedTorqueLaw
from coopmanip.forces import position_torques
from coopmanip.model.objects import rotation_rpy
from coopmanip.model.system import chain_terms
from coopmanip.model.ur5e import ur5e_box_system
from coopmanip.plant import Plant, constrained_dynamics, task_poses
from coopmanip.presets import box_task
from coopmanip.simulation import simulate

DT = 1e-3


def machine() -> str:
    import os
    import platform

    import mujoco
    import pinocchio

    return (f"{platform.machine()} · {os.cpu_count()} logical CPUs · Python {platform.python_version()} · "
            f"numpy {np.__version__} · Pinocchio {pinocchio.__version__} · MuJoCo {mujoco.__version__}")


def _quat(R) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def mujoco_model(system, *, integrator: str = "Euler"):
    """The MuJoCo model of ``system`` (module docstring): its arms' URDF texts, a free box, weld constraints."""
    import mujoco

    world = mujoco.MjSpec()
    world.modelname = "two_ur5e_box"
    world.option.timestep = DT
    world.option.gravity = np.asarray(system.gravity, float)
    world.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    world.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    for i, arm in enumerate(system.arms):
        text = arm.urdf
        start = text.index(">", text.index("<robot")) + 1
        text = text[:start] + '\n  <mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>' + text[start:]
        child = mujoco.MjSpec.from_string(text)
        for joint in child.joints:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        base = np.asarray(arm.base, float)
        frame = world.worldbody.add_frame(pos=base[:3], quat=_quat(rotation_rpy(base[3:])))
        world.attach(child, prefix=f"arm{i + 1}_", frame=frame)
    obj = system.obj
    box = world.worldbody.add_body(name="box", mass=obj.mass, ipos=[0.0, 0.0, 0.0],
                                   fullinertia=np.asarray(obj.inertia, float)[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]])
    box.add_freejoint(name="box_free")
    for i, grasp in enumerate(obj.grasps):
        # grasp i: tool0's pose in the box frame; the weld's relpose is the box's pose in tool0's frame
        R_g, p_g = rotation_rpy(grasp[3:]), np.asarray(grasp[:3])
        rel = np.concatenate([-R_g.T @ p_g, _quat(R_g.T)])
        world.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                           name1=f"arm{i + 1}_tool0", name2="box", data=np.concatenate([np.zeros(3), rel, [1.0, 0.0]]))
    model = world.compile()
    return model


def _state_to_mujoco(model, data, system, x_o, q, dq, dx_o) -> None:
    import mujoco

    data.qpos[: system.n_q] = q
    data.qvel[: system.n_q] = dq
    data.qpos[system.n_q: system.n_q + 3] = x_o[:3]
    data.qpos[system.n_q + 3: system.n_q + 7] = _quat(rotation_rpy(x_o[3:6]))
    from coopmanip.model.objects import body_rate_matrix

    data.qvel[system.n_q: system.n_q + 3] = dx_o[:3]  # free joint: world linear velocity,
    data.qvel[system.n_q + 3:] = body_rate_matrix(x_o[3:6]) @ dx_o[3:6]  # body-axes angular velocity
    mujoco.mj_forward(model, data)


def check(model, system, x_o, q, tau) -> list[str]:
    """MuJoCo against Pinocchio and the exact plant at the start state (module docstring)."""
    import mujoco

    data = mujoco.MjData(model)
    n_q = system.n_q
    lines = []
    import xml.etree.ElementTree as ET

    masses = sum(float(e.get("value")) for a in system.arms for e in ET.fromstring(a.urdf).iter("mass"))
    lines.append(f"total mass: MuJoCo {model.body_mass.sum():.6f} kg, "
                 f"URDF links + box {masses + system.obj.mass:.6f} kg")
    _state_to_mujoco(model, data, system, x_o, q, np.zeros(n_q), np.zeros(6))
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    g_err = M_err = 0.0
    g_scale = M_scale = 0.0
    for arm, sl in zip(system.arms, system.slices):
        t = arm.terms(q[sl], np.zeros(6), system.gravity)
        g_err = max(g_err, np.abs(data.qfrc_bias[sl] - t.g).max())
        M_err = max(M_err, np.abs(full[sl, sl] - t.M).max())
        g_scale, M_scale = max(g_scale, np.abs(t.g).max()), max(M_scale, np.abs(t.M).max())
    lines.append(f"gravity torques g(q): max |MuJoCo − Pinocchio| = {g_err:.2e} N m (max |g| = {g_scale:.3g})")
    lines.append(f"joint-space inertia M(q): max |MuJoCo − Pinocchio| = {M_err:.2e} kg m² (max |M| = {M_scale:.3g})")
    weld = np.abs(data.efc_pos[: data.ne]).max() if data.ne else float("nan")
    lines.append(f"weld residual at the start state: {weld:.2e} (m and rad), {data.ne} equality rows")
    data.qfrc_applied[:n_q] = tau
    mujoco.mj_forward(model, data)
    acc = constrained_dynamics(system, x_o, np.zeros(6), q, np.zeros(n_q), tau)
    free = constrained_dynamics(system, x_o, np.zeros(6), q, np.zeros(n_q), np.zeros(n_q))
    lines.append(f"holding torque: max |q̈| MuJoCo {np.abs(data.qacc[:n_q]).max():.2e}, exact plant "
                 f"{np.abs(acc.ddq).max():.2e} rad/s²")
    data.qfrc_applied[:] = 0.0
    mujoco.mj_forward(model, data)
    rel = np.abs(data.qacc[:n_q] - free.ddq).max() / np.abs(free.ddq).max()
    lines.append(f"zero torque (falling): q̈ MuJoCo vs exact plant, max difference {rel:.2%} of max |q̈| = "
                 f"{np.abs(free.ddq).max():.3g} rad/s² (MuJoCo's welds are soft)")
    return lines


#: Stiff welds for the MuJoCo baseline beside its defaults (solref 0.02 1, solimp 0.9 0.95): the time
#: constant 2 dt (MuJoCo's lower limit for stability) and impedance 0.9999, so that MuJoCo's
#: accelerations approach the exact constrained ones (:func:`check` prints how far).
STIFF_WELD = dict(solref=(2 * DT, 1.0), solimp=(0.9999, 0.9999, 0.001))


def stiffen(model):
    model.eq_solref[:] = STIFF_WELD["solref"]
    model.eq_solimp[:, :3] = STIFF_WELD["solimp"]
    return model


def _per_call(f, calls: int) -> np.ndarray:
    """Wall time of each of ``calls`` calls of ``f()``, µs."""
    out = np.empty(calls)
    clock = time.perf_counter
    for k in range(calls):
        t0 = clock()
        f()
        out[k] = clock() - t0
    return out * 1e6


def _stats(us) -> tuple[float, float]:
    """``(median, mean)``: the machines are shared, so the median is the cost without other jobs'
    interruptions and the mean the cost as it was."""
    return float(np.median(us)), float(np.mean(us))


def holding_torque(system, x0, state) -> np.ndarray:
    """The joint torque that holds the box at rest at ``x0`` (the nominal model's eq. (6) at ẍ_c = 0), the
    arms at ``state``'s joints."""
    return position_torques(system, chain_terms(system, x0, np.zeros(6), state.q, state.dq), np.zeros(6))


def time_mujoco(model, system, x_o, q, tau, steps: int):
    """``(median, mean)`` µs per ``mj_step`` over ``steps`` steps from the start state, and the box's drift (m)."""
    import mujoco

    data = mujoco.MjData(model)
    _state_to_mujoco(model, data, system, x_o, q, np.zeros(system.n_q), np.zeros(6))
    data.qfrc_applied[: system.n_q] = tau
    p0 = data.qpos[system.n_q: system.n_q + 3].copy()
    us = _per_call(lambda: mujoco.mj_step(model, data), steps)
    return _stats(us), float(np.abs(data.qpos[system.n_q: system.n_q + 3] - p0).max())


def time_plant(plant, x_o, tau, steps: int):
    state = [plant.initial_state(x_o)]

    def step():
        state[0] = plant.step(state[0], tau, DT)

    return _stats(_per_call(step, steps))


def closed_loop(duration: float) -> dict:
    """The bundled example's closed loop: ``simulate``'s wall and CPU time, then the same loop written
    out (as ``simulate`` runs it, ideal sensors) with each part timed call by call."""
    nominal = ur5e_box_system(2)
    truth = ur5e_box_system(2, viscous=0.5, coulomb=0.3, mass_scale=1.1, inertia_scale=1.1, object_mass_scale=1.2)
    task = box_task()
    law = ComputedTorqueLaw(np.full(6, 100.0), np.full(6, 20.0))
    ctl = CooperativeController(nominal, task, law, SqueezeLaw(0.9, 0.0), DT)
    # the plant's RK4 substeps decided once along the task, as simulate() decides them (a plant stepped
    # directly with "auto" would decide at every state it steps from)
    plant, plant_step = Plant(truth).resolved(DT, task_poses(task, duration))
    simulate(plant, ctl, 0.01, engine="reference")  # warm-up (compilation, caches)
    t0, c0 = time.perf_counter(), time.process_time()
    traj = simulate(plant, ctl, duration, engine="reference")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    compiled = None
    try:  # the whole loop in one compiled call (coopmanip.controllers.spatial_loop), where this checkout has it
        simulate(plant, ctl, 0.01, engine="compiled")
        t0, c0 = time.perf_counter(), time.process_time()
        fast = simulate(plant, ctl, duration, engine="compiled")
        compiled = dict(wall=time.perf_counter() - t0, cpu=time.process_time() - c0,
                        same=float(np.abs(fast.x_o - traj.x_o).max()))
    except ValueError:
        pass
    steps = int(round(duration / DT))
    clock = time.perf_counter
    parts = {name: np.empty(steps) for name in ("plant RK4 step", "plant outputs (sensor wrench, h)",
                                                "controller step", "whole control step")}
    torques = np.empty((steps, truth.n_q))
    state, integral, tau = plant.initial_state(task.reference(0.0)[0]), ctl.initial_integral(), np.zeros(truth.n_q)
    # as simulate() calls the controller: with the task evaluated on the whole grid where the step accepts it
    given = "reference" in inspect.signature(ctl.step).parameters
    ref = task.reference(np.arange(steps) * DT)
    for k in range(steps):
        t0 = clock()
        h = plant.outputs(state, tau).h  # the sensors' wrench under the held torque
        t1 = clock()
        meas = Measurement(k * DT, state.q, state.dq, h)
        if given:
            out = ctl.step(meas, integral, reference=(ref[0][k], ref[1][k], ref[2][k]))
        else:
            out = ctl.step(meas, integral)
        t2 = clock()
        tau, integral = out.tau, out.integral
        plant.outputs(state, tau)  # the recorded wrench under the new torque
        t3 = clock()
        state = plant.step(state, tau, DT)
        t4 = clock()
        parts["plant outputs (sensor wrench, h)"][k] = (t1 - t0) + (t3 - t2)
        parts["controller step"][k] = t2 - t1
        parts["plant RK4 step"][k] = t4 - t3
        parts["whole control step"][k] = t4 - t0
        torques[k] = tau
    # physics only along the same motion: a fresh plant stepped with the loop's torques, nothing else
    replay = [plant.initial_state(task.reference(0.0)[0]), 0]

    def step():
        replay[0] = plant.step(replay[0], torques[replay[1]], DT)
        replay[1] += 1

    physics = _per_call(step, steps)
    return dict(wall=wall, cpu=cpu, steps=steps, substeps=plant_step.substeps, compiled=compiled,
                error=float(np.abs(traj.x_o - traj.x_o_des).max()),
                parts={name: _stats(us * 1e6) for name, us in parts.items()},
                plant=_stats((parts["plant RK4 step"] + parts["plant outputs (sensor wrench, h)"]) * 1e6),
                physics=_stats(physics))


def ours(args) -> dict:
    """coopmanip's numbers: the plant at rest under the holding torque, and the closed loop."""
    system = ur5e_box_system(2)
    x0 = np.asarray(box_task().reference(0.0)[0], float)
    plant, _ = Plant(system).resolved(DT, task_poses(box_task(), args.duration))
    state = plant.initial_state(x0)
    tau = holding_torque(system, x0, state)
    rest = time_plant(plant, x0, tau, args.plant_steps)
    return dict(rest=rest, loop=closed_loop(args.duration))


def report_ours(label: str, res: dict, mj: dict) -> None:
    loop = res["loop"]
    print(f"\n{label}")
    print(f"  plant RK4 step (the rule's substeps) at rest, holding torque: {res['rest'][0]:.1f} / {res['rest'][1]:.1f} µs")
    print(f"  closed loop, simulate(), {loop['steps']} steps of {loop['substeps']} RK4 substeps: {loop['wall']:.2f} s "
          f"wall ({loop['cpu']:.2f} s CPU), "
          f"{loop['wall'] / loop['steps'] * 1e6:.0f} µs per control step; max |x_o − x_o^d| = {loop['error']:.3g}")
    fast = loop.get("compiled")
    if fast is not None:
        us = fast["cpu"] / loop["steps"] * 1e6
        ctl_us = loop["parts"]["controller step"][0]
        print(f"  closed loop, simulate(engine='compiled'): {fast['wall']:.2f} s wall ({fast['cpu']:.2f} s CPU), "
              f"{us:.0f} µs CPU per control step (max |Δx_o| from the reference engine {fast['same']:.1e} m) = "
              + ", ".join(f"{us / mj_us:.1f}× MuJoCo {name}" for name, mj_us in mj.items()))
        print("  against MuJoCo stepped with a Python controller (mj_step + this loop's controller step, "
              f"{ctl_us:.0f} µs, Python): " + ", ".join(f"{us / (mj_us + ctl_us):.2f}× with {name}"
                                                        for name, mj_us in mj.items()))
    print("  the same loop, each part timed (median / mean µs per control step):")
    for name, (med, mean) in loop["parts"].items():
        print(f"    {name:36s} {med:9.1f} / {mean:9.1f}")
    for label, (us, mean) in (("plant per control step in the loop (RK4 step + outputs)", loop["plant"]),
                              ("physics only: the plant stepped with the loop's torques", loop["physics"])):
        print(f"  {label}: {us:.1f} / {mean:.1f} µs = "
              + ", ".join(f"{us / mj_us:.1f}× MuJoCo {name}" for name, mj_us in mj.items()))


def main() -> None:
    import json
    import subprocess
    import sys

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="closed-loop run length, s (default 5)")
    parser.add_argument("--plant-steps", type=int, default=1000,
                        help="constant-torque plant steps timed (default 1000)")
    parser.add_argument("--mujoco-steps", type=int, default=5000, help="MuJoCo steps timed (default 5000)")
    parser.add_argument("--baseline", metavar="SRC", help="also time the coopmanip at SRC (a checkout's src/) in "
                        "this run, before ours")
    parser.add_argument("--ours-json", action="store_true", help=argparse.SUPPRESS)  # the baseline's child run
    args = parser.parse_args()
    if args.ours_json:
        print(json.dumps(ours(args)))
        return
    print(machine())
    system = ur5e_box_system(2)
    x0 = np.asarray(box_task().reference(0.0)[0], float)
    state = Plant(system).initial_state(x0)
    tau = holding_torque(system, x0, state)
    print("\nMuJoCo model (its URDF import, two arms attached, free box, two welds) against Pinocchio and the plant")
    for line in check(mujoco_model(system), system, x0, state.q, tau):
        print("  " + line)
    print("  with stiff welds (solref 2 ms 1, solimp 0.9999 0.9999):")
    for line in check(stiffen(mujoco_model(system)), system, x0, state.q, tau)[-2:]:
        print("    " + line)
    print(f"\nMuJoCo physics only, two UR5e + 1.5 kg box, holding torque, {args.mujoco_steps} steps of 1 ms "
          f"(median / mean µs per step)")
    mj = {}
    for integrator in ("Euler", "RK4"):
        for welds in ("default", "stiff"):
            model = mujoco_model(system, integrator=integrator)
            if welds == "stiff":
                stiffen(model)
            (med, mean), drift = time_mujoco(model, system, x0, state.q, tau, args.mujoco_steps)
            mj[f"{integrator} ({welds} welds)"] = med
            print(f"  mj_step {integrator:5s} {welds:7s} welds {med:8.1f} / {mean:8.1f} µs   box drift {drift:.2e} m")
    if args.baseline:
        env = dict(__import__("os").environ, PYTHONPATH=args.baseline)
        out = subprocess.run([sys.executable, __file__, "--ours-json", "--duration", str(args.duration),
                              "--plant-steps", str(min(args.plant_steps, 300))],
                             env=env, capture_output=True, text=True, check=True)
        report_ours(f"coopmanip at {args.baseline} (baseline)", json.loads(out.stdout.strip().splitlines()[-1]), mj)
    report_ours("coopmanip (this checkout)", ours(args), mj)


if __name__ == "__main__":
    main()
