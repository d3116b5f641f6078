"""Compiling the kernel's call tree once, not once per level of it.

numba compiles each jitted function into its own code library. Finalising a library links
in the finalised libraries of its callees, optimises the whole linked module again and turns
all of it into machine code (``numba/core/codegen.py``: ``CPUCodeLibrary.finalize``). A
function compiled only to be called from other compiled code never needs machine code of
its own, yet gets it, and every level above it optimises and translates it again. The tick
loop is five calls deep: profiled on this project's machine (2026-12-17), 22 s of the Kalman
kernel's 50 s compile went to LLVM, most of it optimising and translating the same helpers
level after level. With deferral the compile took 34–47 s of CPU against 40–61 s without,
in alternated runs (``benchmarks/bench_compile.py``); the rest is numba typing and lowering
the kernel's Python, which this does not touch.

:func:`install` changes that for skelfuse's own compiled functions. While numba compiles one
of them (and everything it calls), a library that is finalised only *links* its callees;
optimisation and machine code wait until something needs them:

- an address: a function called from Python (an entry point, or a stage a test calls), and
- object code: numba's on-disk cache. A library that is still deferred is not cached on its
  own (its code is inside its callers' cached code, which is all a later run loads).

A caller then optimises its whole tree once, as numba's final step already did, so the
machine code is the same: the fused output is bit-identical with and without it (checked on
64 rig × setting cases when it was introduced). Functions of other packages compile exactly
as numba does. Anything numba moved or renamed switches this off (``installed`` is then
False) and numba compiles as usual; so does ``SKELFUSE_EAGER_LINKING=1`` in the environment.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass

log = logging.getLogger(__name__)

__all__ = ["Stats", "eager", "install", "installed", "stats"]

#: Marks a library whose optimisation and machine code are deferred (an instance attribute).
_DEFERRED = "_skelfuse_deferred"
#: The top-level package whose compiled functions defer their callees' code.
_PACKAGE = "skelfuse."


@dataclass
class Stats:
    """What deferral did in this process: libraries only linked, and those of them that
    were translated after all (an address or the cache asked)."""

    deferred: int = 0
    completed: int = 0


_stats = Stats()
_installed = False
_depth = 0  # skelfuse compiles under way (changed under numba's global compiler lock)
_eager = 0  # eager() blocks open
_pending_envs: dict[str, object] = {}


def stats() -> Stats:
    """The counts so far (the same object, updated as numba compiles)."""
    return _stats


def installed() -> bool:
    """Whether deferral is on in this process."""
    return _installed


def _deferred(library) -> bool:
    return getattr(library, _DEFERRED, False)


def _complete(library) -> None:
    """Optimise and translate a deferred library now (numba's own final steps)."""
    if not _deferred(library):
        return
    setattr(library, _DEFERRED, False)
    library._optimize_final_module()
    library._final_module.verify()
    library._finalize_final_module()
    _stats.completed += 1


def install() -> bool:
    """Switch deferral on for this process (idempotent); False when it stays off."""
    global _installed
    if _installed:
        return True
    if os.environ.get("SKELFUSE_EAGER_LINKING", "").strip() not in ("", "0"):
        log.debug("deferred linking: off (SKELFUSE_EAGER_LINKING)")
        return False
    try:
        from numba.core import caching, codegen, dispatcher
        from numba.core.compiler_lock import global_compiler_lock
        library_class, jit_class = codegen.CPUCodeLibrary, codegen.JITCodeLibrary
        jit_codegen = codegen.JITCPUCodegen
        originals = (library_class.finalize, library_class.serialize_using_object_code,
                     library_class._optimize_final_module, library_class._finalize_final_module,
                     jit_class.get_pointer_to_function, jit_class._finalize_specific,
                     jit_codegen.set_env, caching.Cache.save_overload,
                     dispatcher.Dispatcher.compile)
    except (ImportError, AttributeError) as error:
        log.debug("deferred linking: off, numba's code generator is not as expected: %s", error)
        return False
    (finalize, serialize, _, _, get_pointer, finalize_specific, set_env, save_overload,
     compile_) = originals

    def compile_deferring(self, sig):
        # a function made by exec() may have no module (None): it is not skelfuse's
        if not (getattr(self.py_func, "__module__", None) or "").startswith(_PACKAGE):
            return compile_(self, sig)
        global _depth
        with global_compiler_lock:
            _depth += 1
            try:
                return compile_(self, sig)
            finally:
                _depth -= 1

    def finalize_deferring(self):
        if not _depth or _eager:
            return finalize(self)
        # numba's finalize, with the optimisation and translation of its last two steps
        # left to _complete (instance attributes shadow the methods for this one call)
        self._optimize_final_module = lambda: None
        self._finalize_final_module = lambda: setattr(self, "_finalized", True)
        try:
            finalize(self)
        finally:
            del self._optimize_final_module, self._finalize_final_module
        setattr(self, _DEFERRED, True)
        _stats.deferred += 1

    def get_pointer_deferring(self, name):
        self._ensure_finalized()
        if _deferred(self):
            try:
                self._final_module.get_function(name)
            except NameError:  # not defined here: numba's answer is 0, with or without code
                return 0
            _complete(self)
        return get_pointer(self, name)

    def serialize_deferring(self):
        self._ensure_finalized()
        _complete(self)
        return serialize(self)

    def finalize_specific_setting_envs(self):
        finalize_specific(self)
        engine = self._codegen._engine
        for name in [n for n in _pending_envs if engine.is_symbol_defined(n)]:
            set_env(self._codegen, name, _pending_envs.pop(name))

    def set_env_when_defined(self, env_name, env):
        # a deferred library's environment exists once a caller's code is in the engine
        if not self._engine.is_symbol_defined(env_name):
            _pending_envs[env_name] = env
            return
        set_env(self, env_name, env)

    def save_overload_unless_deferred(self, sig, data):
        if _deferred(getattr(data, "library", None)):
            return  # its code lives in its callers' cached code
        save_overload(self, sig, data)

    library_class.finalize = finalize_deferring
    library_class.serialize_using_object_code = serialize_deferring
    jit_class.get_pointer_to_function = get_pointer_deferring
    jit_class._finalize_specific = finalize_specific_setting_envs
    jit_codegen.set_env = set_env_when_defined
    caching.Cache.save_overload = save_overload_unless_deferred
    dispatcher.Dispatcher.compile = compile_deferring
    _installed = True
    return True


@contextlib.contextmanager
def eager():
    """Compile inside this block as numba does (for tests that compare)."""
    global _eager
    _eager += 1
    try:
        yield
    finally:
        _eager -= 1
