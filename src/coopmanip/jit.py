"""The numba kernels' one-time compilation, announced while it happens.

The simulation kernels are compiled by numba on first use and cached on disk
(``cache=True``, in the package's ``__pycache__``), so a later process loads them in
about a second. :func:`compile_notice` tells a caller (the command line prints one line)
that a compilation is starting, and only then: it listens to numba's ``numba:compile``
event, which numba fires on a cache miss, never on a load from the cache. Each command
compiles only the kernels it calls: a planar run the closed loop of
:mod:`coopmanip.kernels`, a spatial run the chain of
:mod:`coopmanip.model.chain_kernels`, the rigid-body kernels and the compiled spatial loop of
:mod:`coopmanip.controllers.spatial_loop` (their modules are imported only for spatial systems;
a spatial run's first compile took 136 s of CPU, 227 s of wall time at a load average of 3).
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator

__all__ = ["COMPILE_SECONDS", "compile_seconds", "compile_notice"]

#: Seconds the first compilation of each kernel family takes on a 2-core machine (about twice that
#: under load), by the module prefix of the first kernel compiled; measured with
#: ``benchmarks/bench_startup.py --cold``.
COMPILE_SECONDS = (("coopmanip.kernels", 90), ("coopmanip.model.chain_kernels", 150),
                   ("coopmanip.model.rigid_body", 150), ("coopmanip.model.chain_step", 150),
                   ("coopmanip.controllers.spatial_kernels", 150), ("coopmanip.controllers.spatial_loop", 150))


def compile_seconds(module: str) -> int | None:
    """The expected compile time of the kernels of ``module`` (``None``: not a coopmanip kernel)."""
    for prefix, seconds in COMPILE_SECONDS:
        if module == prefix or module.startswith(prefix + "."):
            return seconds
    return 30 if module == "coopmanip" or module.startswith("coopmanip.") else None


@contextlib.contextmanager
def compile_notice(notify: Callable[[int], None]) -> Iterator[None]:
    """While active, ``notify(seconds)`` is called once, as the first coopmanip kernel starts compiling (a
    numba disk-cache miss), with the expected duration; a run whose kernels load from the cache calls nothing."""
    from numba.core import event

    class _FirstCompile(event.Listener):
        fired = False

        def on_start(self, ev) -> None:
            if self.fired:
                return
            func = getattr(ev.data.get("dispatcher"), "py_func", None)
            seconds = compile_seconds(getattr(func, "__module__", "") or "")
            if seconds is not None:
                self.fired = True
                notify(seconds)

        def on_end(self, ev) -> None:
            pass

    with event.install_listener("numba:compile", _FirstCompile()):
        yield
