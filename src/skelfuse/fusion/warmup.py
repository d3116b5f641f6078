"""Compiling the fusion kernels before the work that needs them, so compile time is said
once and stays out of every speed figure.

:func:`needs_compiling` tells from numba's on-disk cache, before anything runs, whether the
kernels a configuration runs will be compiled (about a minute) or only loaded (under a
second); :func:`warm_up` then compiles or loads them by fusing one made-up tick, inside a
caller's note (a CLI's "compiling ..." line) only when they compile.

The names of the kernel's entry points (the compiled functions Python calls; the others are
compiled into them) appear in this module only, in :func:`entry_points`.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import subprocess
import sys
import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass

import numba
import numpy as np

from ..model.calibration import Calibration, CameraCalibration
from ..model.frames import CameraFrame
from ..model.recording import CameraStream, Recording
from ..model.skeletons import get_skeleton
from .config import FusionConfig
from .fuser import Fuser
from .kernel import glitches
from .kernel import ticks as kernel

__all__ = ["WarmUp", "cached", "entry_points", "needs_compiling", "warm_up"]


@dataclass(frozen=True)
class WarmUp:
    """What :func:`warm_up` did.

    Attributes
    ----------
    seconds:
        Wall time of compiling or loading the kernels (0 when this process had them).
    compiled:
        Something was compiled (else everything came from numba's cache or was in memory).
    """

    seconds: float
    compiled: bool


def entry_points(config: FusionConfig) -> tuple:
    """The compiled functions that fusing with ``config`` calls from Python (numba
    dispatchers): those whose cache decides whether a run compiles."""
    from .lengths import _hold
    from .offline import rts_pass

    holds = (_hold,) if config.constraints.enabled and (
        config.constraints.lengths == "recording" or config.filter.fixed_lag > 1) else ()
    smooths = (rts_pass,) if config.filter.fixed_lag > 1 or config.filter.smooth else ()
    return (kernel.fuse_ticks, glitches.far_joints, *holds, *smooths)


#: The position of ``clouds`` among ``fuse_ticks``' arguments.
_CLOUDS = list(inspect.signature(kernel.fuse_ticks).parameters).index("clouds")


def _signature_wanted(dispatcher, config: FusionConfig, signature) -> bool:
    """Whether a compiled ``signature`` of ``dispatcher`` is the one ``config`` runs: the
    tick loop has one for the Kalman filter (no clouds) and one for the particle filter."""
    if dispatcher is not kernel.fuse_ticks:
        return True
    try:
        particle = str(signature[_CLOUDS]).startswith("Clouds")
    except (IndexError, TypeError):
        return True
    return particle == (config.filter.kind == "particle")


def _cached(dispatcher, config: FusionConfig) -> bool:
    """``dispatcher`` has code in this process, or an entry in numba's on-disk cache made
    by this numba for this machine from the function's current code.

    Reads numba's cache index the way numba does when it loads (``numba/core/caching.py``:
    ``IndexDataCacheFile._load_index`` drops an index of another numba version or source
    stamp; a key is ``(signature, codegen.magic_tuple(), (sha256 of the bytecode, ...))``).
    Anything unexpected counts as not cached: then a run says it compiles and may not."""
    try:
        if any(_signature_wanted(dispatcher, config, sig) for sig in dispatcher.overloads):
            return True
        cache_file = dispatcher._cache._cache_file
        overloads = cache_file._load_index()
        magic = dispatcher.targetctx.codegen().magic_tuple()
        code = hashlib.sha256(dispatcher.py_func.__code__.co_code).hexdigest()
        return any(key[1] == magic and key[2][0] == code
                   and _signature_wanted(dispatcher, config, key[0])
                   and os.path.exists(cache_file._data_path(name))
                   for key, name in overloads.items())
    except (AttributeError, IndexError, TypeError, ValueError, OSError):
        return False


def cached(dispatcher) -> bool:
    """Whether a compiled function other than the tick loop (the animation kernels) has
    code in this process or in numba's on-disk cache, as :func:`needs_compiling` tells."""
    if numba.config.DISABLE_JIT:
        return True
    return _cached(dispatcher, None)


def needs_compiling(*configs: FusionConfig) -> bool:
    """Whether fusing with any of ``configs`` will compile kernels (not only load them from
    numba's cache): decided from the cache's files, before anything runs."""
    if numba.config.DISABLE_JIT:  # NUMBA_DISABLE_JIT=1: plain Python, nothing compiles
        return False
    return not all(_cached(entry, config) for config in configs
                   for entry in entry_points(config))


def _misses(configs) -> int:
    entries = {id(e): e for config in configs for e in entry_points(config)}.values()
    return sum(sum(entry.stats.cache_misses.values()) for entry in entries
               if hasattr(entry, "stats"))  # not with NUMBA_DISABLE_JIT=1


def _fuse_one_tick(config: FusionConfig) -> None:
    """Fuse one tick of a made-up body seen by one camera with ``config``'s kernels (its
    particle count capped: compiling does not depend on it, the allocation does): online,
    and as a recording of one frame, so what offline adds after the tick loop (the whole
    recording's bone lengths, a smoother) compiles too."""
    small = config.with_changes(particles={"count": min(config.particles.count, 64)})
    skeleton = get_skeleton("kinect2")
    fuser = Fuser(["warm-up"], [skeleton], Calibration({"warm-up": CameraCalibration(np.eye(4))}),
                  small)
    body = np.zeros((1, skeleton.n_joints, 3))
    body[0, :, 1] = np.linspace(0.0, 1.7, skeleton.n_joints)
    body[0, :, 2] = 2.5
    frame = CameraFrame(body, np.full((1, skeleton.n_joints), 2, np.uint8), np.zeros(1, np.int64))
    fuser.step(0.0, {"warm-up": frame})
    stream = CameraStream("warm-up", skeleton, np.zeros(1), body[None], frame.states[None],
                          frame.body_ids[None])
    fuser.run(Recording({"warm-up": stream}, fuser.calibration))


#: A child that compiles one configuration's kernels into numba's cache (the TOML of the
#: configuration on its standard input).
_CHILD = ("import sys; from skelfuse.fusion.config_file import config_from_toml; "
          "from skelfuse.fusion.warmup import warm_up; "
          "warm_up(config_from_toml(sys.stdin.read()), parallel=False)")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def _compile_in_child(config: FusionConfig) -> subprocess.Popen | None:
    """Start a process that compiles ``config``'s kernels into numba's on-disk cache (None
    when it cannot start: this process compiles them instead)."""
    from .config_file import defaults_toml

    try:
        child = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 text=True)
    except OSError:
        return None
    try:
        child.stdin.write(defaults_toml(config))
        child.stdin.close()
    except OSError:  # it died at once: leave no process behind
        child.kill()
        child.wait()
        return None
    return child


def warm_up(*configs: FusionConfig, note: AbstractContextManager | None = None,
            parallel: bool = True) -> WarmUp:
    """Compile the kernels each of ``configs`` runs, or load them from numba's on-disk
    cache, by fusing one tick of a made-up body; later calls in the process cost nothing.

    ``note`` (a context manager, such as a CLI's "compiling ..." line) is entered around
    the work when :func:`needs_compiling` says it will compile, and not at all when the
    kernels are only loaded. With ``parallel`` and more than one core, when several
    configurations compile (the Kalman and the particle loops), each after the first is
    compiled by a child process at the same time (numba compiles in one thread), and then
    loaded here from the cache; if a child fails, this process compiles it after all."""
    configs = configs or (FusionConfig(),)
    misses = _misses(configs)
    begin = time.perf_counter()
    # read numba's cache index once per configuration: it decides the note and the children
    pending = [i for i, config in enumerate(configs) if needs_compiling(config)]
    with note if note is not None and pending else nullcontext():
        cores = _cores() if parallel else 1
        helpers = {i: _compile_in_child(configs[i]) for i in pending[1:cores]}
        try:
            for i, config in enumerate(configs):
                child = helpers.get(i)
                if child is not None:
                    child.wait()  # its code is in the cache now (or it failed: compiled here)
                _fuse_one_tick(config)
        finally:
            for child in helpers.values():
                if child is not None and child.poll() is None:
                    child.kill()
                    child.wait()
    return WarmUp(time.perf_counter() - begin, _misses(configs) > misses)
