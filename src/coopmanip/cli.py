"""The ``coopmanip`` command line: parse, load a scenario, call one library function, print.

Every user error (invalid scenario, unreachable task, infeasible synthesis, a run
that diverges, an unreadable run directory) is one line per problem on stderr and
exit code 2, with no traceback and no partial output directory.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import signal
import sys
import typing
import warnings
from pathlib import Path
from typing import Iterator, Sequence, TextIO

import coopmanip
from coopmanip.files import Terminated, sigterm_unwinds, terminated

__all__ = ["main", "console_main", "build_parser"]

EXIT_OK, EXIT_FAILED_CASES, EXIT_ERROR = 0, 1, 2

_DESCRIPTION = """\
Cooperative manipulators under nonlinear H-infinity control (Siqueira & Terra).
Scenarios are TOML files; the bundled ones reproduce the paper's cases
(`coopmanip list`). SCENARIO is a bundled name or a path to a .toml file."""

_EPILOG = """\
overrides:
  --set KEY=VALUE changes one scenario field by its dotted key; VALUE is a TOML
  literal (a bare word is a string), e.g.
    --set controller.gamma=3 --set simulation.duration=1.0
    --set task.x_end='[0.26, 0.40, 5.0]'   (angles in degrees)
    --set controller.kind=computed-torque  (restarts [controller] at that kind's defaults)
    --set 'system.arms[1].base=[1.2, 0, 0, 0, 0, 180]'  --set faults[0].time=1.0
                                           (0-based indexes into a list of the scenario)
  An unknown key, or an index past a list's end, is refused naming the key.

run directory (coopmanip run ... --out DIR):
  summary.json    scenario, configuration, controller, synthesis, indexes, t_r,
                  rho/nu validity check, seed, versions, resolved scenario, engine,
                  plant_step (s), plant_substeps and plant_step_rule (the plant's RK4 step)
  model.json      {"plant": M, "nominal": M}: arms, object, gravity (SI, radians)
  trajectory.npz  plain arrays t, x_o, x_o_des, dx_o, dx_o_des, q, dq, tau, tau_applied,
                  tau_d, h, h_oS (time on axis 0; no pickle)
  figures/*.png   the run's figures
  .coopmanip-output.json  the digest of every file: --force replaces only a folder
                  whose files it lists, unchanged (else it refuses, naming the file)

exit status: 0 success; 1 `reproduce`/`compare` finished but some case failed;
2 an error (one line per problem on stderr, nothing written); 130 interrupted
(Ctrl-C), 143 terminated (SIGTERM): no temporary is left and a campaign resumes;
141 the reader of the output went away (`coopmanip list | head -1`): nothing more
is printed. A usage error is one line, like every other error; an unexpected one
too (set COOPMANIP_TRACEBACK=1 for its traceback)."""


# --- errors -----------------------------------------------------------------------------------


def _user_errors() -> tuple[type[BaseException], ...]:
    from coopmanip.experiments.build import TaskPathError
    from coopmanip.experiments.calibration import CalibrationError
    from coopmanip.experiments.indexes import IndexError_
    from coopmanip.experiments.scenario import ScenarioError
    from coopmanip.io.results import ResultsError
    from coopmanip.model.arm import KinematicsError
    from coopmanip.model.system import SystemError_
    from coopmanip.plant import SimulationError
    from coopmanip.synthesis.errors import SynthesisError

    return (ScenarioError, TaskPathError, SynthesisError, SimulationError, SystemError_, KinematicsError,
            ResultsError, IndexError_, CalibrationError)


def _error(message: str, stream: TextIO | None = None) -> None:
    stream = stream or sys.stderr
    for line in str(message).splitlines() or [""]:
        print(f"coopmanip: error: {line}", file=stream)


def _warn(message: str) -> None:
    print(f"coopmanip: warning: {message}", file=sys.stderr)


def _status(message: str, quiet: bool = False) -> None:
    if not quiet:
        print(message, file=sys.stderr, flush=True)


# --- progress ---------------------------------------------------------------------------------


class _Progress:
    """A tqdm bar on stderr over simulated seconds."""

    def __init__(self, total: float, label: str, quiet: bool):
        from tqdm import tqdm

        self.bar = tqdm(total=round(total, 6), desc=label, unit="s", file=sys.stderr, disable=quiet, leave=True,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} s [{elapsed}]")

    def __call__(self, t: float) -> None:
        self.bar.update(max(0.0, min(t, self.bar.total) - self.bar.n))

    def close(self) -> None:
        self.bar.close()


#: The commands that simulate, and so may compile the numba kernels on their first use.
_SIMULATING = frozenset({"run", "compare", "reproduce", "calibrate", "campaign"})


def _compile_notice(args) -> contextlib.AbstractContextManager:
    """One status line when a simulating command compiles the kernels (a numba cache miss), none otherwise."""
    if args.command not in _SIMULATING:
        return contextlib.nullcontext()
    from coopmanip.jit import compile_notice

    def notify(seconds: int) -> None:
        if not getattr(args, "quiet", False):
            from tqdm import tqdm

            tqdm.write(f"coopmanip: compiling the simulation kernels, once: about {seconds} s (cached for later runs)",
                       file=sys.stderr)  # above a progress bar, not inside it

    return compile_notice(notify)


def _synthesis_status(scenario, quiet: bool) -> None:
    if scenario.controller.kind == "lpv":
        from coopmanip.files import default_cache_dir

        _status(f"{scenario.name}: synthesising the quasi-LPV law (up to a minute; cached in "
                f"{default_cache_dir()})", quiet)


def _run(scenario, quiet: bool):
    """Build and simulate ``scenario`` with status lines and a progress bar on stderr."""
    from coopmanip.experiments.build import build_experiment
    from coopmanip.experiments.run import run_experiment

    _synthesis_status(scenario, quiet)
    experiment = build_experiment(scenario)
    bar = _Progress(scenario.duration, f"{scenario.name}: simulating", quiet)
    try:
        return run_experiment(experiment, progress=bar)
    finally:
        bar.close()


def _case_status(quiet: bool):
    """``on_case`` of :func:`coopmanip.experiments.reproduce.reproduce`: one status line per stage."""

    def on_case(name: str, stage: str) -> None:
        if stage == "build":
            _status(f"[{name}] building" + (" (quasi-LPV synthesis: up to a minute, cached afterwards)"
                                             if "lpv" in name else ""), quiet)
        elif stage == "simulate":
            _status(f"[{name}] simulating", quiet)
        elif stage.startswith("failed"):
            _error(f"{name}: {stage}")

    return on_case


# --- commands: parse, load the scenario, call one library function, print ---------------------


def _cmd_list(args) -> int:
    from coopmanip.experiments.registry import list_scenarios
    from coopmanip.io.text import scenario_list_text

    print(scenario_list_text(list_scenarios()))
    return EXIT_OK


def _cmd_synthesize(args) -> int:
    from coopmanip.experiments.build import build_design
    from coopmanip.experiments.scenario import load_scenario
    from coopmanip.io.text import design_text

    scenario = load_scenario(args.scenario, args.set)
    _synthesis_status(scenario, args.quiet)
    print(design_text(build_design(scenario)))
    return EXIT_OK


def _cmd_init(args) -> int:
    from coopmanip.experiments.init import write_init

    choice = write_init(args.urdf, args.tip, args.out, arms=args.arms, obj=args.object, force=args.force,
                        locked=dict(args.lock))
    print(f"wrote {args.out}: {args.arms} arms on a circle of radius {choice.radius:.3f} m, the {args.object} "
          f"{choice.height:.3f} m up; smallest arm-Jacobian singular value along the task {choice.min_sigma:.3f}; "
          f"run it with `coopmanip run {args.out} --out DIR`")
    return EXIT_OK


def _cmd_run(args) -> int:
    from coopmanip.experiments.scenario import load_scenario
    from coopmanip.io.results import claim_out_dir, write_run
    from coopmanip.io.text import run_text

    scenario = load_scenario(args.scenario, args.set)
    with claim_out_dir(Path(args.out), overwrite=args.force) as out:  # a bad or busy --out refused before the run
        result = _run(scenario, args.quiet)
        written = write_run(result, out, figures=not args.no_figures, overwrite=args.force, animation=args.animate)
    for w in written.warnings:
        _warn(w)
    print(run_text(result, written))
    return EXIT_OK


def _cmd_report(args) -> int:
    from coopmanip.io.results import load_run
    from coopmanip.io.text import saved_run_text

    print(saved_run_text(load_run(Path(args.dir)), t_r=args.t_r))
    return EXIT_OK


def _cmd_view(args) -> int:
    from coopmanip.io.results import load_run
    from coopmanip.io.view import write_view

    written = write_view(load_run(Path(args.dir)), None if args.out is None else Path(args.out))
    for note in written.notes:
        _warn(note)
    print(f"wrote {written.path} ({written.frames} frames at {written.fps:.3g} per simulated second, "
          f"{written.size_bytes / 1e6:.2f} MB; open it in a browser)")
    return EXIT_OK


def _cmd_compare(args) -> int:
    from coopmanip.experiments.compare import compare_scenarios
    from coopmanip.experiments.scenario import load_scenario
    from coopmanip.io.text import comparison_text

    scenarios = [load_scenario(name, args.set) for name in args.scenarios]  # all valid before any runs
    outcomes = compare_scenarios(scenarios, run=lambda sc: _run(sc, args.quiet),
                                 on_error=lambda sc, err: _error(f"{sc.name}: {err}"))
    print(comparison_text(outcomes))
    return EXIT_FAILED_CASES if any(o.error is not None for o in outcomes) else EXIT_OK


def _cmd_reproduce(args) -> int:
    from coopmanip.experiments.reproduce import check_cases, reproduce
    from coopmanip.files import scratch_folder
    from coopmanip.io.report import REPORT_FILE, start_drawing, write_reproduction
    from coopmanip.io.results import claim_out_dir
    from coopmanip.io.text import reproduction_text

    check_cases(quick=args.quick, overrides=args.set)  # every case's overrides are valid before anything runs
    with claim_out_dir(Path(args.out), overwrite=args.force) as out, scratch_folder(out) as staging:
        drawings = []  # the figures draw on the other cores while the diagnostics run

        def draw(cases) -> None:
            if not args.no_figures:
                drawings.append(start_drawing(cases, staging))

        try:
            rep = reproduce(quick=args.quick, overrides=args.set, on_case=_case_status(args.quiet), on_cases=draw)
            command = "coopmanip " + " ".join(shlex.quote(a) for a in (args.argv or []))
            path, warnings = write_reproduction(rep, out, overwrite=args.force, figures=not args.no_figures,
                                                command=command, drawing=drawings[0] if drawings else None)
        except BaseException:
            for drawing in drawings:
                drawing.cancel()
            raise
    for w in warnings:
        _warn(w)
    print(reproduction_text(rep))
    print(f"\nwrote {path / REPORT_FILE}")
    return EXIT_FAILED_CASES if rep.failed else EXIT_OK


def _cmd_calibrate(args) -> int:
    from coopmanip.experiments.calibration import (
        REFERENCE_SCENARIO,
        REFERENCE_TARGETS,
        calibrate_friction,
        calibration_toml,
    )
    from coopmanip.experiments.scenario import CALIBRATION_FILE
    from coopmanip.files import write_bytes_atomic
    from coopmanip.io.text import calibration_text

    targets = {"L2_x": REFERENCE_TARGETS["L2_x"] if args.l2 is None else args.l2,
               "E_tau": REFERENCE_TARGETS["E_tau"] if args.e_tau is None else args.e_tau}

    def show(c: float, r: float, l2: float, e: float) -> None:
        _status(f"  compensated {c:.6g} N m, residual {r:.6g} N m -> L2[x~] = {l2:.6g}, E[tau] = {e:.6g}", args.quiet)

    _status(f"calibrating friction on {REFERENCE_SCENARIO} against L2[x~] = {targets['L2_x']:g} and "
            f"E[tau] = {targets['E_tau']:g} N m s", args.quiet)
    result = calibrate_friction(targets=targets, overrides=args.set, on_evaluation=show)
    print(calibration_text(result))
    if args.write:
        path = Path(args.write) if args.write != "bundled" else CALIBRATION_FILE
        write_bytes_atomic(path, calibration_toml(result).encode("utf-8"))
        print(f"wrote {path}")
    return EXIT_OK


# --- parser -----------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse with a usage error as one ``coopmanip: error:`` line (exit status 2), not the usage text;
    ``commands``: the sub-commands by name (on the top-level parser)."""

    commands: typing.ClassVar[dict[str, argparse.ArgumentParser]] = {}

    def error(self, message: str):
        command = self.prog.removeprefix("coopmanip").strip()
        self.exit(EXIT_ERROR, f"coopmanip: error: {command + ': ' if command else ''}{' '.join(message.split())} "
                              f"(see `{self.prog} --help`)\n")


def _positive_number(text: str) -> float:
    """An option's value: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _lock(text: str) -> tuple[str, float]:
    """``--lock NAME=VALUE``: a joint name and a finite number (deg; m for a prismatic joint)."""
    name, sep, value = text.partition("=")
    try:
        number = float(value) if sep and name.strip() else math.nan
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected JOINT=VALUE (deg; m for a prismatic joint), got {text!r}")
    return name.strip(), number


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="coopmanip", description=_DESCRIPTION, epilog=_EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"coopmanip {coopmanip.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    parser.commands = sub.choices

    def add(name: str, help_: str, func, description: str | None = None):
        p = sub.add_parser(name, help=help_, description=description or help_, epilog=_EPILOG,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(func=func)
        return p

    def overrides(p):
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario field by its dotted key (repeatable); see below")

    def quiet(p):
        p.add_argument("-q", "--quiet", action="store_true", help="no progress output on stderr")

    add("list", "list the bundled scenarios with one-line descriptions", _cmd_list)

    p = add("synthesize", "design a scenario's controller and print gamma, gains and the certificate",
            _cmd_synthesize,
            "Design the position law of SCENARIO on the nominal model: game theory (eq. 27: T11, T12, K and the "
            "residual), quasi-LPV (eq. 19: gamma_min, gamma, the LMI certificate re-checked on a denser grid, the "
            "gain) or computed torque (the gains). The task path is checked first.")
    p.add_argument("scenario", metavar="SCENARIO")
    overrides(p)
    quiet(p)

    p = add("run", "run one scenario and write its run directory", _cmd_run,
            "Simulate SCENARIO (plant with friction and parameter error, sampled controller, disturbance) and "
            "write DIR atomically: summary.json, model.json, trajectory.npz, figures/. Prints the indexes "
            "L2[x~], E[tau], E[h_oS] of paper section 6.")
    p.add_argument("scenario", metavar="SCENARIO")
    overrides(p)
    p.add_argument("--out", required=True, metavar="DIR", help="run directory to create (must not exist or be empty)")
    p.add_argument("--force", action="store_true", help="replace an existing DIR (only once the new one is complete)")
    p.add_argument("--no-figures", action="store_true", help="skip figures/")
    p.add_argument("--animate", action="store_true", help="also write DIR/animation.gif")
    quiet(p)

    p = add("report", "re-compute and print the indexes of a saved run", _cmd_report,
            "Read DIR (written by `coopmanip run`), re-compute the indexes from trajectory.npz over [0, t_r] and "
            "compare them with summary.json; for a quasi-LPV run, re-check rho in P and |rho_dot| <= nu.")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--t-r", type=_positive_number, default=None, metavar="SECONDS",
                   help="another index horizon t_r")

    p = add("view", "write a saved run as one HTML page with a 3-D scene (open it in a browser)", _cmd_view,
            "Read DIR (written by `coopmanip run`) and write one self-contained HTML page (three.js inlined: it "
            "fetches nothing): the arms (their URDF visual meshes where Pinocchio finds them, cylinders through the "
            "joints otherwise), the object, the desired and the actual path, and each end-effector force split into "
            "its motion and squeeze parts as arrows, with a time slider and play/pause. Frames: 30 per simulated "
            "second, at most 600.")
    p.add_argument("dir", metavar="DIR")
    p.add_argument("--out", default=None, metavar="FILE.html", help="the page to write (default: DIR/view.html)")

    p = add("compare", "run several scenarios and print one table of their indexes", _cmd_compare)
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO")
    overrides(p)
    quiet(p)

    p = add("reproduce", "run every paper case and write a report beside the paper's numbers", _cmd_reproduce,
            "Run the paper's seven cases (fully actuated and underactuated, quasi-LPV and game theory, squeeze "
            "control on and off, hybrid), write DIR/report.md with our indexes beside the paper's (Tables II, III "
            "and section 6.2), the ratios ours/paper and whether each of the paper's findings holds in our runs, "
            "plus one run directory per case and comparison figures. A failing case is reported and the others "
            "still run (exit status 1).")
    p.add_argument("--out", default="reproduction", metavar="DIR", help="output directory (default: ./reproduction)")
    p.add_argument("--quick", action="store_true",
                   help="design the quasi-LPV laws on a 2-point grid (seconds instead of a minute); runs keep "
                        "their full length")
    overrides(p)
    p.add_argument("--force", action="store_true", help="replace an existing DIR (only once the new one is complete)")
    p.add_argument("--no-figures", action="store_true", help="skip all figures")
    quiet(p)

    p = add("calibrate", "fit the rig's friction (compensated level, residual) to two numbers of the reference case",
            _cmd_calibrate,
            "Fit two parameters, the compensated friction level (the controller's estimate, fed forward at every "
            "active joint) and the residual (the plant's friction beyond the estimate), so that uarm2-full-game "
            "gives its Table II numbers L2[x~] = 0.01158 and E[tau] = 1.1200 N m s over full runs (nested root "
            "finds by Brent's method). A fit that stalls the robot (the object covers under half its path) is "
            "refused. Only these two numbers are fitted; every other number of a reproduction is a prediction. "
            "--write records the fit as the bundled scenarios' defaults (calibration.toml, with a header naming "
            "the fit).")
    p.add_argument("--l2", type=_positive_number, default=None, metavar="VALUE",
                   help="target L2[x~], > 0 (default: the paper's)")
    p.add_argument("--e-tau", type=_positive_number, default=None, metavar="VALUE",
                   help="target E[tau] in N m s, > 0 (default: the paper's)")
    p.add_argument("--write", nargs="?", const="bundled", default=None, metavar="PATH",
                   help="write the fit as calibration.toml (default: the bundled one the scenarios read)")
    overrides(p)
    quiet(p)

    from coopmanip.campaign.cli import add_campaign_parser

    add_campaign_parser(sub)

    p = add("init", "write a working, commented scenario for your own robot (a URDF arm of six or more joints)",
            _cmd_init,
            "Write a scenario for arms from URDF: bases on a circle facing the object, grasps at its faces, the base "
            "distance and height tried from the arm's reach with the task-path check, q_home by inverse "
            "kinematics, game-theory control sized by error_poles and the effort-scaled disturbance.")
    p.add_argument("--urdf", required=True, metavar="FILE", help="the robot's URDF file")
    p.add_argument("--tip", required=True, metavar="FRAME",
                   help="the grasp frame (six or more joints from the root, less those --lock holds; more than "
                        "six: a redundant arm, held by the null-space posture law)")
    p.add_argument("--lock", type=_lock, action="append", default=[], metavar="JOINT=DEG",
                   help="hold a joint of the chain fixed at this angle (deg; m for a prismatic joint), e.g. "
                        "panda_joint3=0; repeat for several; every arm gets the lock")
    p.add_argument("--arms", type=int, default=2, metavar="N", help="arms around the object (2 to 4; default 2)")
    p.add_argument("--object", choices=("box", "bar"), default="box", help="the object held (default box)")
    p.add_argument("--out", required=True, metavar="FILE", help="the scenario file to write")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    return parser


@contextlib.contextmanager
def _failing_well() -> Iterator[list[str]]:
    """While a command runs: SIGTERM unwinds like Ctrl-C (temporaries removed), and each Python warning is held
    as one line of text (no source lines), yielded for :func:`main` to print once the command has succeeded. A
    command that fails prints its one error line alone: the numerical warnings on the way to a NaN say less."""
    held: list[str] = []

    def hold(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        held.append(f"{text} ({category.__name__}, {Path(filename).name}:{lineno})")

    with sigterm_unwinds(), warnings.catch_warnings():
        warnings.showwarning = hold
        yield held


def _unexpected(err: BaseException, args) -> str:
    """The one line of an error no layer turned into a user error (the last line of defence)."""
    text = " ".join(str(err).split()) or "no message"
    return (f"{args.command}: unexpected {type(err).__name__}: {text[:300]}; this is a coopmanip bug if the inputs "
            f"are valid: please report it with the command (set {TRACEBACK_ENV}=1 for the traceback)")


#: Set (to anything but "" or "0") to get Python's traceback of an unexpected error instead of its one line.
TRACEBACK_ENV = "COOPMANIP_TRACEBACK"


def _silence_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's last flush of a closed pipe is silent."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``coopmanip`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    if args.command is None:
        _error(f"no command; give one of {', '.join(parser.commands)} (see `coopmanip --help`)")
        return EXIT_ERROR
    args.argv = argv
    try:
        with _failing_well() as held, _compile_notice(args):
            status = args.func(args)
            sys.stdout.flush()  # a closed pipe is found here, not at exit
        for text in held if status in (EXIT_OK, EXIT_FAILED_CASES) else ():
            _warn(text)
        return status
    except BrokenPipeError:  # the reader went away (`coopmanip list | head -1`): nothing more to say
        _silence_stdout()
        return 128 + signal.SIGPIPE
    except Terminated:
        return _terminated(args.command)
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except _user_errors() as err:
        if terminated():  # what SIGTERM interrupted failed on the way (an import, a solver): the cause is SIGTERM
            return _terminated(args.command)
        _error(str(err))
        return EXIT_ERROR
    except MemoryError:
        _error(f"{args.command}: out of memory; ask for less (a shorter run, fewer samples or a smaller chunk)")
        return EXIT_ERROR
    except Exception as err:  # the last line of defence: one line, never a traceback
        if terminated():
            return _terminated(args.command)
        if os.environ.get(TRACEBACK_ENV, "") not in ("", "0"):
            raise
        _error(_unexpected(err, args))
        return EXIT_ERROR


def _terminated(command: str | None = None) -> int:
    if command == "campaign":
        from coopmanip.campaign.cli import RESUME_HINT

        _error(f"terminated (SIGTERM); {RESUME_HINT}")
    else:
        _error("terminated (SIGTERM); nothing was left half-written")
    return 128 + signal.SIGTERM


def console_main() -> typing.NoReturn:
    """The ``coopmanip`` console script and ``python -m coopmanip.cli``: :func:`main` on ``sys.argv``, then the
    process ends with its status without the interpreter's teardown (the garbage collector tuned for a process
    that imports much and frees little on the way).

    The teardown frees every object one at a time (numba's typing tables and the loaded kernels among them):
    ≈ 0.2–0.3 s of CPU on a 2-core machine, a sixth of a warm planar run, for nothing a finished command needs.
    What an exit must do is done first: the ``atexit`` handlers (logging, multiprocessing's children, temporary
    folders) and the flush of stdout and stderr; every file a command writes is closed before it returns. While
    a thread that is not a daemon is still alive, the ordinary exit joins it instead, and under a profiler, a
    debugger, a coverage tracer or ``python -i`` the ordinary exit lets it finish its work. (An unexpected error
    raised with ``COOPMANIP_TRACEBACK`` set leaves the ordinary way, with its traceback.)
    """
    import atexit
    import gc
    import threading

    # The collector's youngest generation every 10 000 new objects instead of 700: a command's imports (numba's
    # above all) create some 10⁵ objects that all live to the end, and sweeping them 300 times is ≈ 0.06 s of
    # CPU; cyclic garbage is still collected, after at most 10⁴ allocations.
    gc.set_threshold(10_000, *gc.get_threshold()[1:])
    status = main()
    if sys.getprofile() is not None or sys.gettrace() is not None or sys.flags.inspect:  # a profiler, a debugger,
        sys.exit(status)  # coverage or ``python -i`` has work once this returns (``-m cProfile -o F`` writes F then)
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(status)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
    os._exit(status)


if __name__ == "__main__":
    console_main()
