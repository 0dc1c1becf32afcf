"""The command line end to end through ``main([...])``: output, exit status, no partial output."""

from __future__ import annotations

import json
import re

import pytest

import coopmanip.experiments.reproduce as reproduce_module
from coopmanip.cli import main
from coopmanip.experiments.scenario import bundled_names
from coopmanip.synthesis.errors import SynthesisError

SHORT = ["--set", "simulation.duration=0.05"]


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("COOPMANIP_CACHE", str(tmp_path_factory.getbasetemp() / "synthesis-cache"))


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("coopmanip: error: ")
    assert "Traceback" not in err
    return lines[0]


def _write(tmp_path, text: str):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_help_explains_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for command in ("list", "synthesize", "run", "report", "compare", "reproduce", "calibrate"):
        assert command in out
    assert "--set KEY=VALUE" in out and "trajectory.npz" in out
    for command in ("run", "reproduce", "synthesize", "report", "compare", "calibrate"):
        assert main([command, "--help"]) == 0
        assert "usage: coopmanip " + command in capsys.readouterr().out


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2
    assert main(["run", "uarm2-full-game"]) == 2  # --out is required
    assert "--out" in capsys.readouterr().err


def test_list_prints_every_bundled_scenario_with_its_description(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == bundled_names()
    assert all(len(line.split()) > 3 for line in out)


def test_synthesize_game_prints_the_paper_solution(capsys):
    assert main(["synthesize", "uarm2-full-game"]) == 0
    out = capsys.readouterr().out
    assert "gamma = 4" in out
    assert "T11 = 1.0328 I" in out and "T12 = 10.328 I" in out and "K   = 10 I" in out  # SPEC §2 reference values
    assert "residual" in out


def test_synthesize_lpv_prints_gamma_and_certificate(capsys):
    assert main(["synthesize", "uarm2-full-lpv", "--set", "controller.grid_points=2", "-q"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"gamma_min = 1\.\d+, gamma = 1\.\d+", out)
    assert "certificate" in out and "passed" in out and "F(rho = 0)" in out


def test_run_then_report_round_trip(tmp_path, capsys):
    out_dir = tmp_path / "run"
    assert main(["run", "uarm2-under-game", *SHORT, "--out", str(out_dir), "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert "wrote" in captured.out and "E[tau] =" in captured.out
    assert "simulating" in captured.err  # the progress bar goes to stderr
    summary = json.loads((out_dir / "summary.json").read_text())
    assert main(["report", str(out_dir)]) == 0
    report = capsys.readouterr().out
    for key, label in (("L2_x", "L2[x~]"), ("E_tau", "E[tau]"), ("E_h_oS", "E[h_oS]")):
        line = next(ln for ln in report.splitlines() if ln.startswith(label))
        assert float(line.split()[1]) == pytest.approx(summary["indexes"][key], rel=1e-5)
        assert line.rstrip().endswith("same")
    assert "underactuated" in report
    assert main(["report", str(out_dir), "--t-r", "0.02"]) == 0  # re-reported over another horizon
    assert "[0, 0.02] s" in capsys.readouterr().out


def test_lpv_run_prints_the_rho_check(tmp_path, capsys):
    out_dir = tmp_path / "lpv"
    assert main(["run", "uarm2-full-lpv", *SHORT, "--set", "controller.grid_points=2", "--out", str(out_dir),
                 "--no-figures", "-q"]) == 0
    assert "rho in P: yes" in capsys.readouterr().out
    assert main(["report", str(out_dir)]) == 0
    assert "rho in P" in capsys.readouterr().out


def test_override_changes_the_run(tmp_path, capsys):
    out_dir = tmp_path / "g3"
    assert main(["run", "uarm2-full-game", *SHORT, "--set", "controller.gamma=3", "--out", str(out_dir),
                 "--no-figures", "-q"]) == 0
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["synthesis"]["gamma"] == 3.0 and summary["t_r"] == 0.05


@pytest.mark.parametrize(
    "args, expected",
    [
        (["run", "{bad}", "--out", "{out}"], "controller.gamm"),  # unknown key in a file
        (["run", "uarm2-full-game", "--set", "controller.gamma=x1", "--out", "{out}"], "controller.gamma"),
        (["run", "uarm2-full-game", "--set", "simulation.dt=-1", "--out", "{out}"], "simulation.dt"),
        (["run", "uarm2-full-game", "--set", "task.x_end=[0.6, 0.4, 0]", "--out", "{out}"], "task path at t ="),
        (["run", "uarm2-full-game", "--set", "controller.gamma=0.5", "--out", "{out}"], "R < γ²I"),
        (["run", "uarm2-full-game", "--set", "controler.gamma=3", "--out", "{out}"], "allowed keys"),
        (["run", "no-such-case", "--out", "{out}"], "bundled scenarios: panda-full-game, "),
        (["synthesize", "uarm2-full-game", "--set", "controller.gamma=1"], "R < γ²I"),
        (["report", "{out}"], "no such run directory"),
        (["compare", "uarm2-full-game", "{bad}"], "controller.gamm"),
    ],
)
def test_errors_are_one_line_exit_2_and_leave_no_output(tmp_path, capsys, args, expected):
    bad = _write(tmp_path, '[controller]\nkind = "game"\ngamm = 3\n')
    out = tmp_path / "out"
    argv = [a.replace("{bad}", bad).replace("{out}", str(out)) for a in args] + ["-q"] * (args[0] != "report")
    assert main(argv) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert expected in line
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # no temporary folder either


def test_run_refuses_a_non_empty_out_dir_before_running(tmp_path, capsys):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "x").write_text("keep")
    assert main(["run", "uarm2-full-game", *SHORT, "--out", str(out), "-q"]) == 2
    assert "not empty" in _one_error_line(capsys.readouterr().err)
    assert (out / "x").read_text() == "keep"


def test_compare_prints_one_table(capsys):
    assert main(["compare", "uarm2-full-game", "uarm2-full-computed-torque", *SHORT, "-q"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["scenario", "controller"]
    assert [ln.split()[0] for ln in out[2:4]] == ["uarm2-full-game", "uarm2-full-computed-torque"]
    assert out[4].startswith("game theory: with scalar R, gamma drops out of the loop")  # SPEC §6


@pytest.mark.slow
def test_reproduce_quick_writes_the_report_and_every_case(tmp_path, capsys):
    out = tmp_path / "repro"
    assert main(["reproduce", "--quick", "--out", str(out), *SHORT, "-q"]) == 0
    printed = capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["repro"]  # the figures' staging folder is gone
    assert len(list(out.glob("*/figures/*.png"))) >= 4 * 7 and list((out / "figures").glob("*.png"))
    cases = ["uarm2-full-game", "uarm2-full-lpv", "uarm2-under-game", "uarm2-under-game-nosqueeze",
             "uarm2-under-hybrid", "uarm2-under-lpv", "uarm2-under-lpv-nosqueeze"]
    assert set(cases) <= set(names) and "report.md" in names and "reproduce.json" in names
    for case in cases:
        assert (out / case / "summary.json").exists() and (out / case / "trajectory.npz").exists()
    report = (out / "report.md").read_text()
    assert "0.01815" in report and "1.7781" in report and "1.6319" in report  # SPEC §3 numbers beside ours
    assert "Quick mode" in report and "simulation.duration=0.05" in report
    assert "prediction" in report  # the fit is stated as the one fitted number
    data = json.loads((out / "reproduce.json").read_text())
    assert {f: data["findings"][f]["paper"]["holds"] for f in data["findings"]} == {
        "game_tracks_best": True, "lpv_least_torque": True, "squeeze_cuts_3x": True, "hybrid_costs_more": True,
        "under_like_full": True,
    }  # each criterion, applied to the paper's own numbers, holds
    assert all(data["findings"][f]["ours"]["holds"] in (True, False) for f in data["findings"])
    assert "game theory tracks best" in printed and "wrote" in printed


def test_reproduce_reports_a_failing_case_and_runs_the_others(tmp_path, capsys, monkeypatch):
    real = reproduce_module.build_experiment

    def failing(scenario, **kwargs):
        if scenario.name == "uarm2-under-hybrid":
            raise SynthesisError("injected failure for the test")
        return real(scenario, **kwargs)

    monkeypatch.setattr(reproduce_module, "build_experiment", failing)
    out = tmp_path / "repro"
    assert main(["reproduce", "--quick", "--out", str(out), *SHORT, "--no-figures", "-q"]) == 1
    err = capsys.readouterr().err
    assert "uarm2-under-hybrid" in err and "injected failure" in err
    assert not (out / "uarm2-under-hybrid").exists() and (out / "uarm2-under-game" / "summary.json").exists()
    report = (out / "report.md").read_text()
    assert "## Failed cases" in report and "injected failure" in report
    data = json.loads((out / "reproduce.json").read_text())
    assert data["findings"]["hybrid_costs_more"]["ours"]["holds"] is None  # not evaluated without the case


def test_a_design_that_fails_on_the_background_thread_fails_its_case_once_and_in_case_order(monkeypatch):
    """The cases' designs build on a background thread, the cases run as their designs become ready: a design
    that fails there is raised in its own case (built once for the case loop), the outcomes keep the case order."""
    real, built = reproduce_module.build_design, []

    def failing(scenario, **kwargs):
        built.append(scenario.name)
        if scenario.name == "uarm2-full-lpv":
            raise SynthesisError("injected design failure")
        return real(scenario, **kwargs)

    monkeypatch.setattr(reproduce_module, "build_design", failing)
    cases = ["uarm2-full-lpv", "uarm2-full-game"]
    rep = reproduce_module.reproduce(cases=cases, quick=True, overrides=list(SHORT[1::2]))
    assert [c.name for c in rep.cases] == cases
    assert rep.cases[0].result is None and "injected design failure" in rep.cases[0].error
    assert rep.cases[1].result is not None and rep.cases[1].error is None
    assert built[:2].count("uarm2-full-lpv") == 1 and "uarm2-full-lpv" in built[:2]


@pytest.mark.slow
def test_reproduce_diagnostics_measure_the_explanations():
    """The "why" section's numbers come from runs: without disturbances squeeze control must lower E[h_oS]
    (the integral law drives λ_Sc to 0, eq. 15), unfiltered measured and plant squeeze agree, the residual
    raises the tracking error and the compensated level the torque, and the game-theory position gains are
    positive (K > 0)."""
    from coopmanip.experiments.reproduce import DISTURBANCE_SCALES, QUICK_GRIDS, diagnose, reproduce

    over = ["simulation.duration=2.0"]
    rep = reproduce(cases=["uarm2-full-game", "uarm2-under-game", "uarm2-under-hybrid"], quick=True, overrides=over)
    d = rep.diagnostics
    assert d is not None and d.separability["L2_x/residual"] > 0 and d.separability["E_tau/compensated"] > 0
    assert len(d.squeeze_filter) == 2 * len(QUICK_GRIDS["cutoffs"]) * len(DISTURBANCE_SCALES)
    for p in d.squeeze_filter:
        if p.disturbance == 0.0:
            assert p.plant_cut > 1.0, p
        if p.cutoff is None:
            assert p.measured_cut == pytest.approx(p.plant_cut, rel=0.02)  # one sample and the estimate apart
    assert d.sensors and d.sensors[0].encoder_counts is None
    assert [v.coulomb for v in d.passive_friction][1:] == [pytest.approx(v) for v in
                                                           [d.passive_friction[1].coulomb, 0.0]]
    assert d.passive_friction[2].values["uarm2-under-game"].L2_x < d.passive_friction[0].values["uarm2-under-game"].L2_x
    assert d.game_position_gain is not None and 0 < d.game_position_gain[0] <= d.game_position_gain[-1]
    assert d.hybrid_kp == 100.0
    assert diagnose(rep.cases[:1], quick=True, overrides=over).hybrid_sweep == ()  # needs the underactuated H∞ runs
