"""Deferred linking (``skelfuse.fusion.kernel.linking``): skelfuse's compiled functions leave
their callees' optimisation and machine code to the function Python calls, and still
compute the same, load from numba's cache in a new process, and work when a deferred callee
is called from Python later; other packages' functions compile as numba does."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from skelfuse.fusion.kernel import linking

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

TREE = textwrap.dedent("""
    import numpy as np
    from numba import njit


    @njit(cache={cache}, no_cpython_wrapper=True)
    def leaf(x):
        return np.sqrt(x) + 1.0


    @njit(cache={cache}, no_cpython_wrapper=True)
    def middle(x):
        total = 0.0
        for value in x:
            total += leaf(value)
        return total


    @njit(cache={cache})
    def callable_leaf(x):
        return 3.0 * x


    @njit(cache={cache})
    def top(x):
        return middle(x) + callable_leaf(x[0])
""")


def _tree(folder: Path, module: str, cache: bool):
    """The call tree ``top -> middle -> leaf`` (and ``top -> callable_leaf``) as module
    ``module``, from a file in ``folder`` (numba caches beside it)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / (module.replace(".", "_") + ".py")
    path.write_text(TREE.format(cache=cache))
    spec = importlib.util.spec_from_file_location(module, path)
    tree = sys.modules[module] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tree)
    return tree


def _expected(x: np.ndarray) -> float:
    return float(np.sum(np.sqrt(x) + 1.0) + 3.0 * x[0])


def _library(dispatcher):
    (result,) = dispatcher.overloads.values()
    return result.library


def test_deferral_is_on_in_a_process_that_imported_the_kernel():
    assert linking.installed()


def test_callees_of_a_skelfuse_function_get_no_code_of_their_own(tmp_path):
    tree = _tree(tmp_path, "skelfuse.probe_deferred", cache=False)
    before = linking.stats().deferred
    x = np.array([1.0, 4.0, 9.0])
    assert tree.top(x) == pytest.approx(_expected(x), rel=1e-15)
    # leaf and middle only linked: the machine code is top's
    assert linking._deferred(_library(tree.leaf)) and linking._deferred(_library(tree.middle))
    assert not linking._deferred(_library(tree.top))
    assert linking.stats().deferred >= before + 3
    # a callee with a CPython wrapper gets its code when numba asks for its address
    assert not linking._deferred(_library(tree.callable_leaf))
    assert tree.callable_leaf(2.0) == 6.0


def test_functions_of_other_packages_compile_as_numba_does(tmp_path):
    tree = _tree(tmp_path, "elsewhere_probe", cache=False)
    x = np.array([2.0, 3.0])
    assert tree.top(x) == pytest.approx(_expected(x), rel=1e-15)
    for function in (tree.leaf, tree.middle, tree.callable_leaf, tree.top):
        assert not linking._deferred(_library(function))


def test_a_function_without_a_module_compiles_as_numba_does():
    """A user's function made by exec() with no ``__name__`` in its globals has no module
    (``__module__`` is None); deferral, installed process-wide, must leave it to numba."""
    from numba import njit

    namespace: dict = {}
    exec("def twice(x):\n    return 2.0 * x\n", namespace)
    assert namespace["twice"].__module__ is None
    twice = njit(namespace["twice"])
    assert twice(1.5) == 3.0
    assert not linking._deferred(_library(twice))


def test_eager_compiles_as_numba_does_and_computes_the_same(tmp_path):
    x = np.linspace(0.5, 7.0, 101)
    deferred = _tree(tmp_path / "a", "skelfuse.probe_a", cache=False)
    expected = deferred.top(x)
    with linking.eager():
        eager = _tree(tmp_path / "b", "skelfuse.probe_b", cache=False)
        assert eager.top(x) == expected
    assert not linking._deferred(_library(eager.middle))
    assert linking._deferred(_library(deferred.middle))


_LOAD = textwrap.dedent("""
    import importlib.util, sys
    import numpy as np
    from skelfuse.fusion.kernel import linking
    spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])
    tree = sys.modules[sys.argv[2]] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tree)
    print(repr(tree.top(np.array([1.0, 4.0, 9.0]))), linking.installed(),
          sum(tree.top.stats.cache_hits.values()), sum(tree.top.stats.cache_misses.values()))
""")


def _in_child(path: Path, module: str, env: dict) -> list[str]:
    done = subprocess.run([sys.executable, "-c", _LOAD, str(path), module], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def test_the_caller_is_cached_with_its_callees_inside_and_loads_in_a_new_process(tmp_path):
    module = "skelfuse.probe_cached"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "SKELFUSE_"))}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba-cache")
    _tree(tmp_path / "src", module, cache=True)
    path = tmp_path / "src" / "skelfuse_probe_cached.py"
    x = np.array([1.0, 4.0, 9.0])
    first = _in_child(path, module, env)
    assert first == [repr(_expected(x)), "True", "0", "1"]  # compiled
    cached = sorted(p.name.split(".")[1].split("-")[0]
                    for p in (tmp_path / "numba-cache").rglob("*.nbi"))
    assert cached == ["callable_leaf", "top"]  # leaf and middle live inside top's code
    assert _in_child(path, module, env) == [repr(_expected(x)), "True", "1", "0"]  # loaded
    env["SKELFUSE_EAGER_LINKING"] = "1"  # numba's own way reads the same cache
    assert _in_child(path, module, env) == [repr(_expected(x)), "False", "1", "0"]
