"""Helpers several test modules share: the command line run in the test's own process (the tests of bad
input), the bundled third-party robots of ``example-robot-data``, and bitwise table equality."""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from coopmanip.cli import main

#: What the command line's last line of defence says (an error no layer turned into a user error).
BUG = "this is a coopmanip bug"


def cli(argv) -> tuple[int, str, str]:
    """``coopmanip ARGV`` in this process: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def one_error_line(err: str) -> str:
    """The one line a refused command prints (asserted: one line, the command line's prefix, no traceback, no
    internal error)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("coopmanip: error: "), lines[0]
    assert "Traceback" not in err and BUG not in lines[0] and "unexpected" not in lines[0], lines[0]
    return lines[0]


def robots_dir() -> Path:
    """The robots folder of the ``example-robot-data`` package (test extra: stock third-party URDFs)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install -e '.[test]')")
    folder = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    if not folder.is_dir():
        pytest.skip(f"example-robot-data installs no robots folder at {folder}")
    return folder


def same_bits(a: pa.Table, b: pa.Table) -> bool:
    """The same columns holding the same bits (NaN payloads and signed zeros included)."""
    if a.column_names != b.column_names or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = a.column(name), b.column(name)
        if pa.types.is_floating(x.type) and x.null_count == y.null_count == 0:
            if x.to_numpy().view(np.uint64).tolist() != y.to_numpy().view(np.uint64).tolist():
                return False
        elif x.to_pylist() != y.to_pylist():
            return False
    return True
