"""The README's Python examples run as written (the URDF file name pointed at the bundled UR5e, runs shortened)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_the_urdf_pair_example_runs(tmp_path, monkeypatch):
    pytest.importorskip("pinocchio")
    from coopmanip.robots import bundled_urdf

    [block] = [b for b in _python_blocks() if "my_arm.urdf" in b]
    assert len(block.strip().splitlines()) <= 25  # ten lines of work after the imports
    (tmp_path / "my_arm.urdf").write_text(bundled_urdf("ur5e"), encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    code = block.replace("simulate(Plant(truth), ctl, 5.0)", "simulate(Plant(truth), ctl, 0.02)")
    assert code != block
    env: dict = {}
    exec(compile(code, "README.md", "exec"), env)  # noqa: S102  (the project's own README)
    traj = env["traj"]
    assert traj.x_o.shape == (21, 6) and traj.h_oS.shape == (21, 12)
    assert np.abs(traj.x_o - traj.x_o_des).max() < 1e-3  # 20 ms of a 5 s path: the box stays on it


SPEC = Path(__file__).parents[1] / "docs" / "SPEC.md"


def _cited_sections(text: str) -> set[int]:
    """Every section number a "SPEC §N" citation names, lists included ("SPEC §1, §6", "SPEC §5 and §7")."""
    found = set()
    for group in re.findall(r"SPEC §(\d+(?:\s*(?:,|and|–|-)\s*§?\d+)*)", text):
        found |= {int(n) for n in re.findall(r"\d+", group)}
    return found


def test_every_spec_section_the_readme_cites_exists():
    cited = _cited_sections(README.read_text(encoding="utf-8"))
    headings = {int(n) for n in re.findall(r"^## (\d+)\. ", SPEC.read_text(encoding="utf-8"), flags=re.M)}
    assert {1, 2, 5, 6, 7} <= cited  # the citations this check is about (spatial systems, the rig, faults)
    assert cited <= headings, f"README cites SPEC §{sorted(cited - headings)}, which docs/SPEC.md lacks"
    code = Path(__file__).parents[1] / "src" / "coopmanip"
    in_code = set().union(*(_cited_sections(f.read_text(encoding="utf-8")) for f in code.rglob("*.py")))
    assert in_code <= headings, f"the code cites SPEC §{sorted(in_code - headings)}, which docs/SPEC.md lacks"


def test_the_citation_reader_reads_lists():
    assert _cited_sections("see SPEC §1, §6 and SPEC §5 and §7; SPEC §10") == {1, 5, 6, 7, 10}
