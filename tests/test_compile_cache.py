"""numba's on-disk cache follows every edit: a cached caller runs the new code of a helper
edited in another file, wherever numba keeps its cache, also in two processes that start at
once; and the fusion package's stamp matches its sources where numba keeps the kernels."""

from __future__ import annotations

import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from skelfuse.fusion.kernel import cache

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

SRC = Path(__file__).resolve().parents[1] / "src" / "skelfuse"

HELPER = "from numba import njit\n\n\n@njit(cache=True)\ndef helper(x):\n    return x + {}\n"
CALLER = ("from numba import njit\n\nfrom .helper import helper\n\n\n@njit(cache=True)\n"
          "def caller(x):\n    return helper(x) * 10\n")
GUARD = ("from pathlib import Path\n\nfrom skelfuse.fusion.kernel.cache import compiled_sources, "
         "refresh\n\nrefresh(compiled_sources(Path(__file__).parent))\n")


def _package(root: Path, name: str, guarded: bool) -> Path:
    """A throw-away package ``name`` under ``root``: ``caller.caller(1)`` is 10 times
    ``helper.helper(1)``, both cached by numba; ``guarded`` runs :func:`cache.refresh` on
    import."""
    folder = root / name
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text(GUARD if guarded else "")
    (folder / "helper.py").write_text(HELPER.format(1))
    (folder / "caller.py").write_text(CALLER)
    return folder


def _edit_helper(folder: Path, step: int) -> None:
    (folder / "helper.py").write_text(HELPER.format(step))


def _env(tmp_path: Path, where: str) -> dict:
    env = {key: value for key, value in os.environ.items() if not key.startswith("NUMBA_")}
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path / "pkgs"), env.get("PYTHONPATH", "")])
    env["XDG_CACHE_HOME"] = str(tmp_path / "user-cache")  # numba's user-wide folder
    if where == "NUMBA_CACHE_DIR":
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    return env


def _callers(env: dict, *packages: str, processes: int = 1) -> list[int]:
    """``caller(1)`` of each package, in a fresh process (numba reads its cache at the first
    call of a process); with ``processes`` > 1, that many started at once, which must agree."""
    code = ("import importlib, sys\nfor name in sys.argv[1:]:\n"
            "    print(importlib.import_module(name + '.caller').caller(1))\n")
    children = [subprocess.Popen([sys.executable, "-c", code, *packages], env=env, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
                for _ in range(processes)]
    results = []
    for child in children:
        out, err = child.communicate(timeout=300)
        assert child.returncode == 0, err
        results.append([int(line) for line in out.split()])
    assert all(result == results[0] for result in results), results
    return results[0]


def _cache_files(root: Path) -> list[str]:
    return sorted(p.name for p in root.rglob("*.nbi"))


@pytest.mark.parametrize("numba_cache_dir", [False, True], ids=["default", "NUMBA_CACHE_DIR"])
def test_an_edit_to_a_helper_reaches_its_cached_caller_in_another_file(tmp_path,
                                                                       numba_cache_dir):
    """Without NUMBA_CACHE_DIR numba caches beside the sources, or in its user-wide folder
    when the package's folder cannot be written (``*ro`` packages); with it, there."""
    names = ["plain", "guarded"] + ([] if numba_cache_dir else ["plainro", "guardedro"])
    folders = {n: _package(tmp_path / "pkgs", n + "pkg", guarded="guarded" in n) for n in names}
    for name, folder in folders.items():
        if name.endswith("ro"):  # not a folder: numba cannot cache beside it, even as root
            (folder / "__pycache__").write_text("not a folder")
    env = _env(tmp_path, "NUMBA_CACHE_DIR" if numba_cache_dir else "default")
    packages = [n + "pkg" for n in names]
    assert _callers(env, *packages) == [20] * len(names)
    places = {"guarded": folders["guarded"] / "__pycache__", "guardedro": tmp_path / "user-cache"}
    if numba_cache_dir:
        places = {"guarded": tmp_path / "numba-cache"}
    for name, place in places.items():
        assert any(f.startswith("caller.caller-") for f in _cache_files(place)), name
    for folder in folders.values():
        _edit_helper(folder, 2)
    # numba alone runs the old helper inside the cached caller; with the stamp, the new one,
    # also in two processes that start at once (one clears the cache, the other finds it done)
    assert _callers(env, *packages, processes=2) == [20, 30] * (len(names) // 2)
    for folder in folders.values():
        _edit_helper(folder, 3)
    assert _callers(env, *packages) == [20, 40] * (len(names) // 2)
    for name, place in places.items():
        stamps = [p for p in place.rglob(cache.STAMP_NAME) if f"{name}pkg" in str(p)]
        assert [p.read_text().strip() for p in stamps] == [
            cache.source_digest(cache.compiled_sources(folders[name]))], name


def test_a_cache_folder_whose_stamp_cannot_be_written_is_a_warning_not_a_failure(
        tmp_path, caplog, monkeypatch):
    # beside the sources, also when the suite runs with NUMBA_CACHE_DIR set
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    folder = _package(tmp_path, "stuckpkg", guarded=False)
    pycache = folder / "__pycache__"
    pycache.mkdir()
    (pycache / cache.STAMP_NAME).mkdir()  # a folder where the stamp file goes
    with caplog.at_level(logging.WARNING, logger=cache.__name__):
        check = cache.refresh(cache.compiled_sources(folder))
    assert check.folders == (str(pycache.resolve()),) and check.cleared == ()
    assert "cannot refresh" in caplog.text and str(pycache.resolve()) in caplog.text


def test_only_cache_files_of_the_given_modules_are_removed(tmp_path):
    names = ["ticks.fuse_ticks-91.py311.nbi", "ticks.fuse_ticks-91.py311.1.nbc",
             "prefix-ticks.f-3.py311.nbi", "ticks.fuse_ticks-91.py311.nbi.tmp.0123abcd",
             "kalman.update-66.py311.nbi", "ticks.cpython-311.pyc", "tickson.f-1.py311.nbi"]
    for name in names:
        (tmp_path / name).write_text("")
    assert [p.name for p in cache.cache_files(tmp_path, ["ticks"])] == [
        "prefix-ticks.f-3.py311.nbi", "ticks.fuse_ticks-91.py311.1.nbc",
        "ticks.fuse_ticks-91.py311.nbi"]


def test_the_fusion_stamp_matches_its_sources_where_numba_keeps_the_kernels():
    from skelfuse.fusion import particles
    from skelfuse.fusion.kernel import ticks

    check = cache.last_check()
    digest = cache.source_digest(cache.compiled_sources())
    assert check.digest == digest
    numba_folders = {str(Path(f._cache.cache_path).resolve())
                     for f in (ticks.fuse_ticks, particles.advance_person)}
    assert numba_folders == set(check.folders)
    for folder in check.folders:
        assert (Path(folder) / cache.STAMP_NAME).read_text().strip() == digest


def _imported_files(path: Path) -> set[Path]:
    """The package's files that ``path`` imports (relative imports resolved)."""
    import ast

    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            names = [node.module] if node.module else [a.name for a in node.names]
            for name in names:
                target = base.joinpath(*name.split("."))
                found |= {p.resolve() for p in (target.with_suffix(".py"),
                                                target / "__init__.py") if p.exists()}
    return found


def test_every_module_numba_caches_is_in_the_digest_or_stands_alone():
    """Found with a plain search of the whole package, so a compiled module elsewhere, or a
    decorator the digest's pattern misses, fails here. A compiled module outside the
    fusion package is allowed only if it imports no other compiled module: numba's own
    stamp (its file's content) then covers every function its machine code holds."""
    cached = {p.resolve() for p in SRC.rglob("*.py")
              if re.search(r"^\s*@.*jit\(.*cache\s*=\s*True", p.read_text(), re.MULTILINE)}
    digested = {p.resolve() for p in cache.compiled_sources()}
    assert digested <= cached
    assert {p.name for p in digested} >= {"ticks.py", "kalman.py", "particles.py", "draws.py",
                                          "glitches.py"}
    alone = cached - digested
    assert {p.relative_to(SRC.resolve()).as_posix() for p in alone} == {"animation/kernel.py"}
    for path in alone:
        assert not (_imported_files(path) & cached), f"{path} calls another compiled module"


def test_saves_of_skelfuse_functions_into_numba_s_cache_hold_a_lock_across_processes(
        tmp_path, monkeypatch):
    """Two processes compiling side by side both rewrite ``fuse_ticks``' index: each save
    of a skelfuse function happens under an exclusive lock (another process, or another
    open of the lock file, cannot take it meanwhile); other packages' saves take none."""
    import fcntl
    import importlib.util

    from numba.core.caching import IndexDataCacheFile

    held = []
    save = IndexDataCacheFile.save

    def spying_save(self, key, data):
        lock = Path(self._cache_path, cache.SAVE_LOCK)
        with open(lock, "a") as other:
            try:
                fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held.append(False)
                fcntl.flock(other, fcntl.LOCK_UN)
            except BlockingIOError:
                held.append(True)
        return save(self, key, data)

    monkeypatch.setattr(IndexDataCacheFile, "save", spying_save)
    for module in ("skelfuse.probe_locked", "elsewhere_locked"):
        path = tmp_path / (module.replace(".", "_") + ".py")
        path.write_text("from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n"
                        "    return 2 * x\n")
        spec = importlib.util.spec_from_file_location(module, path)
        probe = sys.modules[module] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(probe)
        monkeypatch.delitem(sys.modules, module)
        assert probe.twice(3) == 6 and probe.twice(1.5) == 3.0
    assert held == [True, True, False, False]
    assert cache.lock_saves()  # installed on import of the kernel, and idempotent
