"""Keeping numba's on-disk cache of the compiled fusion code true to its sources.

numba stamps each cached function with the content of its *own* source file only. The
machine code of a caller holds its helpers' code too (``fuse_ticks`` in ``ticks.py`` links
``kalman.py``'s ``update``, ``particles.py``'s ``advance_person`` ...), so after an edit to a
helper in another file the cached caller goes on running the old helper, and crashes when
the helper's signature changed. numba itself never notices.

:func:`refresh` closes that gap for a set of compiled modules: it digests their sources
(content, not modification times) and compares the digest with a stamp file kept in each
folder where numba caches them; where the stamp differs it removes those modules' cache
files (``*.nbi`` index and ``*.nbc`` data) and writes the new stamp, so the next call
compiles afresh from the current sources. ``skelfuse.fusion.kernel`` runs it on import, for
every module under ``skelfuse/fusion`` whose functions numba caches, before any of them is
compiled or loaded.

Where numba keeps a cache is decided by its locators (``numba/core/caching.py``), in order:
``NUMBA_CACHE_DIR/<folder>_<sha1 of the source folder>`` when that variable is set and
usable; else ``__pycache__`` beside the source when that is writable; else numba's user-wide
folder (``~/.cache/numba/<folder>_<sha1>`` on Linux, also when the package is installed
read-only). :func:`cache_folder` asks numba's own locator classes, so the answer follows
numba, ``NUMBA_CACHE_LOCATOR_CLASSES`` included; each such folder carries its own stamp, so
switching ``NUMBA_CACHE_DIR`` on and off never loads code stamped for other sources.

Safety:

- Two processes that start at once after an edit: the clean-up runs under an exclusive
  lock (a file beside the stamp) and re-reads the stamp first, so one of them clears the
  folder and the other finds it done (it never deletes what the first compiled since).
  Temporary files numba is writing (``*.nbi.tmp.*``) are never touched.
- The stamp is written after the files are removed, so a crash between the two leaves a
  folder that is cleared again, never stale code under a new stamp. A stamp that cannot be
  written is logged as a warning (and that folder is cleared at each start); numba never
  caches in a folder it cannot write, so that folder is never read-only.
- Cost: a warm check reads and hashes the ``fusion`` sources (about 20 files, 0.2 MB) and
  one small stamp per cache folder, and asks numba's locator once per source folder: about
  1.5 ms on this project's machine (:attr:`CacheCheck.seconds`; numba's import is not in it).

Two processes compiling at once (the Kalman and the particle kernel side by side, or two
runs started together) both add to the index of a function with several signatures
(``fuse_ticks``): numba reads the index, adds its entry and writes it back, so one of two
concurrent saves would be lost, and both could pick the same data file name. :func:`
lock_saves` makes that read-modify-write exclusive across processes for skelfuse's
functions (the lock file ``skelfuse-save.lock`` beside the index).

Not covered: constants a compiled function reads from a module numba does not cache (they
are frozen into its machine code): the kernels keep their codes in compiled modules. And a
process that imported the old sources and compiles after the clean-up still saves code of
the old sources (stamped by numba with its own file's content only).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import re
import time
import types
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from numba.core.caching import CompileResultCacheImpl

__all__ = ["SAVE_LOCK", "STAMP_NAME", "CacheCheck", "cache_files", "cache_folder",
           "compiled_sources", "last_check", "lock_saves", "refresh", "source_digest"]

log = logging.getLogger(__name__)

#: The stamp file written into every cache folder: the hex digest of the sources.
STAMP_NAME = "skelfuse-sources.stamp"
#: The lock file taken around every save of a skelfuse function into numba's cache.
SAVE_LOCK = "skelfuse-save.lock"
#: ``skelfuse/fusion``: the layer that holds every compiled module.
FUSION = Path(__file__).resolve().parents[1]
#: numba's ``njit`` or ``jit`` decorator with the ``cache`` option switched on.
_CACHED = re.compile(rb"@(?:numba\.)?n?jit\([^)]*\bcache\s*=\s*True")

_last: CacheCheck | None = None


@dataclass(frozen=True)
class CacheCheck:
    """What :func:`refresh` found.

    Attributes
    ----------
    digest:
        SHA-256 (hex) of the compiled modules' sources.
    folders:
        The cache folders numba uses for those modules (absolute paths).
    cleared:
        Those of ``folders`` whose stamp did not match: their cache files were removed, so
        the next call compiles.
    removed:
        How many cache files were removed.
    seconds:
        Wall time of the check.
    """

    digest: str
    folders: tuple[str, ...]
    cleared: tuple[str, ...]
    removed: int
    seconds: float

    @property
    def fresh(self) -> bool:
        """Every folder already matched the sources (nothing was removed)."""
        return not self.cleared


def _cached_modules(root: Path) -> dict[Path, bytes]:
    """Path -> content of the ``.py`` files under ``root`` with a function numba caches
    (``__pycache__`` skipped: it holds no sources, only many cache files)."""
    found = {}
    for folder, subfolders, names in os.walk(root):
        subfolders[:] = sorted(d for d in subfolders if d != "__pycache__")
        for name in sorted(names):
            if not name.endswith(".py"):
                continue
            path = Path(folder, name)
            try:
                data = path.read_bytes()
            except OSError as error:  # unreadable: numba could not cache it either
                log.debug("compiled cache: cannot read %s: %s", path, error)
                continue
            if _CACHED.search(data):
                found[path] = data
    return found


def compiled_sources(root: str | os.PathLike[str] = FUSION) -> tuple[Path, ...]:
    """The ``.py`` files under ``root`` (recursively) with a function numba caches."""
    return tuple(_cached_modules(Path(root)))


def source_digest(sources: Sequence[str | os.PathLike[str]]) -> str:
    """SHA-256 (hex) over each source's file name and content, in the given order."""
    return _digest({Path(s): Path(s).read_bytes() for s in sources})


def _digest(contents: dict[Path, bytes]) -> str:
    digest = hashlib.sha256()
    for path, data in contents.items():
        digest.update(f"{path.name}\0{len(data)}\0".encode())
        digest.update(data)
    return digest.hexdigest()


def _probe() -> None:  # a stand-in function: numba locates a cache by a function's file
    pass


def cache_folder(source: str | os.PathLike[str]) -> Path | None:
    """The folder numba caches the functions of module ``source`` in (creating it, as numba
    does), or None when numba has no usable folder for it."""
    code = _probe.__code__.replace(co_filename=os.fspath(source))
    function = types.FunctionType(code, {}, "_probe")
    try:
        return Path(CompileResultCacheImpl(function).locator.get_cache_path()).resolve()
    except (OSError, RuntimeError) as error:  # RuntimeError: numba found no locator
        log.debug("compiled cache: no cache folder for %s: %s", source, error)
        return None


def cache_files(folder: str | os.PathLike[str], modules: Sequence[str]) -> list[Path]:
    """numba's cache files in ``folder`` of the functions of ``modules`` (file stems, as
    ``ticks``): ``<module>.<function>-<line>.pyXY.nbi`` and ``....<n>.nbc``, also with a
    ``<prefix>-`` of numba's library caches; never temporary files being written."""
    if not modules:
        return []
    stems = "|".join(re.escape(m) for m in modules)
    pattern = re.compile(rf"^(?:[\w.]+-)?(?:{stems})\..+\.(?:nbi|nbc)$")
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return [Path(folder, name) for name in sorted(names) if pattern.match(name)]


def _read_stamp(path: Path) -> str:
    try:
        return path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return ""


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive lock on ``path`` (created if need be) across processes, where the
    platform has one; without one the clean-up is still safe, only maybe done twice."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _clear(folder: Path, modules: Sequence[str], digest: str) -> int | None:
    """Remove ``modules``' cache files from ``folder`` and stamp it with ``digest``; returns
    how many files went (0 when another process had just done it), None on failure."""
    stamp = folder / STAMP_NAME
    try:
        with _locked(folder / (STAMP_NAME + ".lock")):
            if _read_stamp(stamp) == digest:  # another process got here first
                return 0
            removed = 0
            for path in cache_files(folder, modules):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed += 1
            # written through a temporary file: a reader sees the old stamp or the new one
            temporary = folder / f"{STAMP_NAME}.{os.getpid()}.tmp"
            temporary.write_text(digest + "\n", encoding="ascii")
            os.replace(temporary, stamp)
            return removed
    except OSError as error:
        log.warning("compiled cache: cannot refresh %s (%s); numba's cache there may hold "
                    "code of older sources", folder, error)
        return None


def refresh(sources: Sequence[str | os.PathLike[str]] | None = None) -> CacheCheck:
    """Make numba's cache of ``sources`` (default: every compiled module of
    ``skelfuse.fusion``) match their current content, as the module docstring tells.

    Call it before any function of those modules is compiled or loaded from the cache
    (defining them is fine: numba reads the cache at the first call)."""
    global _last
    begin = time.perf_counter()
    if sources is None:
        contents = _cached_modules(FUSION)
    else:
        contents = {Path(s).resolve(): Path(s).read_bytes() for s in sources}
    digest = _digest(contents)
    # numba picks a cache folder per source folder, so one question per source folder
    folders = {parent: cache_folder(next(p for p in contents if p.parent == parent))
               for parent in {p.parent for p in contents}}
    by_folder: dict[Path, list[str]] = {}
    for path in contents:
        if folders[path.parent] is not None:
            by_folder.setdefault(folders[path.parent], []).append(path.stem)
    cleared, removed = [], 0
    for folder, modules in by_folder.items():
        if _read_stamp(folder / STAMP_NAME) == digest:
            continue
        count = _clear(folder, modules, digest)
        if count is not None:
            cleared.append(str(folder))
            removed += count
    check = CacheCheck(digest, tuple(str(f) for f in by_folder), tuple(cleared), removed,
                       time.perf_counter() - begin)
    if check.cleared:
        log.info("compiled cache: sources changed; removed %d cached file(s) in %s",
                 removed, ", ".join(cleared))
    log.debug("compiled cache: checked %d module(s) in %.1f ms", len(contents),
              1000 * check.seconds)
    if sources is None:
        _last = check
    return check


def last_check() -> CacheCheck:
    """The check of ``skelfuse.fusion``'s compiled modules made on import (made now if it
    was not)."""
    return _last if _last is not None else refresh()


_saves_locked = False


def lock_saves() -> bool:
    """Make numba's saves of skelfuse's compiled functions exclusive across processes (see
    the module docstring); idempotent. False when numba's cache is not as expected (then
    saves stay as numba makes them)."""
    global _saves_locked
    if _saves_locked:
        return True
    try:
        from numba.core.caching import Cache
        save = Cache.save_overload
    except (ImportError, AttributeError) as error:
        log.debug("compiled cache: saves not locked: %s", error)
        return False

    def save_overload_locked(self, sig, data):
        module = getattr(getattr(self, "_py_func", None), "__module__", "") or ""
        folder = getattr(self, "_cache_path", None)
        if not module.startswith("skelfuse.") or folder is None:
            return save(self, sig, data)
        with contextlib.ExitStack() as held:
            with contextlib.suppress(OSError):  # then numba cannot save there either
                os.makedirs(folder, exist_ok=True)
                held.enter_context(_locked(Path(folder, SAVE_LOCK)))
            return save(self, sig, data)

    Cache.save_overload = save_overload_locked
    _saves_locked = True
    return True
