"""The command line run in the test's own process, for the tests of bad input (``test_hardening``,
``test_surfaces``, ``test_campaign_hardening``)."""

from __future__ import annotations

import contextlib
import io

from coopmanip.cli import main

#: What the command line's last line of defence says (an error no layer turned into a user error).
BUG = "this is a coopmanip bug"


def cli(argv) -> tuple[int, str, str]:
    """``coopmanip ARGV`` in this process: exit status, stdout, stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()
