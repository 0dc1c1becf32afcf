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
a spatial run's first compile takes about 110 s on a quiet 2-core machine).

numba compiles one kernel at a time, in one thread. :func:`compile_beside` uses the second core: it compiles a
kernel that a loop calls (the planar controller, about half of the planar loop's compile) in a second process
while this one compiles the rest, and this process then loads it from the disk cache that process wrote.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path
from typing import Callable, Iterator, Sequence

__all__ = ["COMPILE_SECONDS", "compile_seconds", "compile_notice", "compile_beside", "is_cached", "signature",
           "first_compile"]

#: Seconds the first compilation of each kernel family takes on a 2-core machine (about twice that
#: under load), by the module prefix of the first kernel compiled; measured with
#: ``benchmarks/bench_startup.py --cold``.
COMPILE_SECONDS = (("coopmanip.kernels", 60), ("coopmanip.model.chain_kernels", 110),
                   ("coopmanip.model.rigid_body", 110), ("coopmanip.model.chain_step", 110),
                   ("coopmanip.controllers.spatial_kernels", 110), ("coopmanip.controllers.spatial_loop", 110),
                   ("coopmanip.model.redundant_step", 40))  # redundant arms' plant: 39 s cold (a Panda pair run)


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


_beside_lock = threading.Lock()
_beside: dict[tuple[int, tuple], subprocess.Popen] = {}
#: Seconds a process waits for the kernel another process compiles for it before compiling it itself.
BESIDE_TIMEOUT = 600.0


def signature(args) -> tuple:
    """The numba argument types of a call with ``args``, as a compiled caller passes them."""
    from numba import typeof

    return tuple(typeof(a) for a in args)


def is_cached(dispatcher, sig: tuple) -> bool:
    """Whether ``dispatcher`` has ``sig`` compiled in this process or in numba's disk cache (from the cache's
    index, without loading it). ``True`` when numba's cache internals are not as expected: then nothing is
    compiled beside, and the kernel compiles in this process as it always would."""
    if sig in dispatcher.overloads:
        return True
    try:
        cache = dispatcher._cache
        key = cache._index_key(sig, dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # noqa: BLE001  (another numba's internals: no parallel compile, no harm)
        return True


def first_compile(dispatcher, args) -> bool:
    """Whether calling ``dispatcher`` with ``args`` compiles it: nothing compiled for it in this process yet (a
    later call is taken to be warm without typing its arguments again) and the signature not in the disk cache."""
    return not dispatcher.overloads and not is_cached(dispatcher, signature(args))


def compile_beside(dispatcher, calls: Sequence[tuple]) -> None:
    """Compile ``dispatcher`` for the argument types of ``calls`` in a second process, on the second core,
    while this process compiles the kernels that call it; on a disk-cache miss this process then waits for
    that compile and loads it from the cache instead of compiling it again.

    Nothing happens when every signature is cached or the machine has one core. The second process imports
    the same source file (the cache is keyed by it) and writes numba's own cache; if it fails or is not done
    within :data:`BESIDE_TIMEOUT`, this process compiles the kernel itself, so the result never depends on
    it, only the wall time. A kernel that a run calls with several signatures lists each call's arguments.
    """
    if (os.cpu_count() or 1) < 2 or os.environ.get("COOPMANIP_COMPILE_BESIDE", "1") == "0":
        return
    sigs = [s for s in dict.fromkeys(signature(args) for args in calls) if not is_cached(dispatcher, s)]
    with _beside_lock:
        sigs = [s for s in sigs if (id(dispatcher), s) not in _beside]
        if not sigs:
            return
        func = dispatcher.py_func
        source = Path(sys.modules[func.__module__].__file__).resolve()
        root = source.parents[len(func.__module__.split(".")) - 1]
        payload = pickle.dumps((func.__module__, func.__qualname__, str(source), sigs))  # numba types pickle
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")]))}
        try:  # an interpreter that cannot start a second one (embedded, sandboxed) compiles everything here
            child = "from coopmanip.jit import _compile_child; _compile_child()"
            proc = subprocess.Popen([sys.executable, "-c", child], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL, env=env)
            proc.stdin.write(payload)
            proc.stdin.close()
        except OSError:
            return
        for s in sigs:
            _beside[(id(dispatcher), s)] = proc
        _wait_on_miss(dispatcher)


def _wait_on_miss(dispatcher) -> None:
    """Make ``dispatcher``'s cache load wait, on a miss, for the process compiling that signature beside."""
    cache = dispatcher._cache
    if "load_overload" in vars(cache):
        return
    load = type(cache).load_overload.__get__(cache)

    def load_or_wait(sig, target_context):
        cres = load(sig, target_context)
        proc = _beside.get((id(dispatcher), tuple(sig)))
        if cres is None and proc is not None:
            try:
                proc.wait(timeout=BESIDE_TIMEOUT)
            except subprocess.TimeoutExpired:
                return None
            cres = load(sig, target_context)
        return cres

    cache.load_overload = load_or_wait


def _compile_child() -> None:
    """The second process of :func:`compile_beside`: compile the kernel for each signature it is sent (as types:
    values would lose what the type keeps, e.g. that an array is read-only)."""
    import importlib

    module, qualname, source, sigs = pickle.loads(sys.stdin.buffer.read())
    mod = importlib.import_module(module)
    if str(Path(mod.__file__).resolve()) != source:  # another install of coopmanip: its cache is not ours
        raise SystemExit(1)
    dispatcher = mod
    for part in qualname.split("."):
        dispatcher = getattr(dispatcher, part)
    for sig in sigs:
        dispatcher.compile(sig)
