"""Shared fixtures: where the real recordings are, small synthetic streams, and the fusion
kernels compiled once for the whole session."""

from __future__ import annotations

import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from skelfuse.model.recording import CameraStream

#: ../shared/data beside the project root (CI lays it there, read-only).
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared(*parts: str) -> Path:
    """Path inside ../shared/data, skipping the test with a reason when it is absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data not present: {path} (the shared data folder lies beside the "
                    "project root in CI)")
    return path


@pytest.fixture
def shared_data() -> Path:
    return shared()


# ----- the fusion kernels, compiled once per session --------------------------------------

#: Child processes compiling the kernels into numba's on-disk cache (see pytest_configure).
_COMPILING: list[subprocess.Popen] = []
_STARTED: list[float] = []
#: The filter kinds whose kernels the session warms up.
_KINDS = ("kalman", "particle")
_CHILD = ("import sys; from skelfuse.fusion.config import FusionConfig; "
          "from skelfuse.fusion.warmup import warm_up; "
          "warm_up(*(FusionConfig().with_changes(filter={'kind': k}) for k in sys.argv[1:]))")


def _configs():
    from skelfuse.fusion.config import FusionConfig

    return [FusionConfig().with_changes(filter={"kind": kind}) for kind in _KINDS]


def pytest_configure(config) -> None:
    """Start compiling the kernels numba's cache lacks before collection, in one child
    process per distinct set of entry points, so compiling overlaps collection; the Kalman
    and particle tick loops share their entry points and most of their stages, so one
    process compiles both (two side by side took longer: each compiled the shared stages).
    The wait is in :func:`pytest_sessionstart` or :func:`pytest_collection_finish`."""
    if config.option.collectonly or hasattr(config, "workerinput"):  # an xdist worker
        return
    from skelfuse.fusion.warmup import entry_points, needs_compiling

    groups: dict[frozenset, list[str]] = {}
    for kind, fusion_config in zip(_KINDS, _configs(), strict=True):
        if needs_compiling(fusion_config):
            key = frozenset(id(entry) for entry in entry_points(fusion_config))
            groups.setdefault(key, []).append(kind)
    _STARTED.append(time.monotonic())
    for kinds in groups.values():
        _COMPILING.append(subprocess.Popen([sys.executable, "-c", _CHILD, *kinds],
                                           stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL))


def _distributed(config) -> bool:
    """pytest-xdist runs this session's tests in worker processes (``-n``)."""
    return bool(getattr(config.option, "numprocesses", None)) and config.pluginmanager.has_plugin(
        "dsession")


def _wait_for_compilers(session) -> None:
    """Wait for the compiling children, saying so; a child that failed or hung leaves the
    compiling to :func:`compiled_kernels`."""
    if not _COMPILING:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line("compiling the fusion kernels for the session (numba's cache "
                            "lacks them) ...")
    for child in _COMPILING:
        try:
            child.wait(timeout=1800)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    if reporter is not None:
        reporter.write_line(f"compiled the fusion kernels in "
                            f"{time.monotonic() - _STARTED[0]:.0f} s")
    _COMPILING.clear()


def pytest_sessionstart(session) -> None:
    """With pytest-xdist, wait here, before the workers start (each would otherwise compile
    what the children are compiling)."""
    if _distributed(session.config):
        _wait_for_compilers(session)


def pytest_collection_finish(session) -> None:
    """Without pytest-xdist, wait once the tests are collected, before the first runs, so
    that compiling overlaps collection, no test's duration holds the compile time and no
    subprocess a test starts races an unfinished cache."""
    _wait_for_compilers(session)


def pytest_unconfigure(config) -> None:
    for child in _COMPILING:  # a session that ends early leaves no compiler behind
        if child.poll() is None:
            child.kill()
            child.wait()


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """The Kalman and particle kernels in this process before the first test (loaded from
    numba's cache the children filled; compiled here if a child failed), so the suite
    compiles once. A kernel that does not compile is a warning here, and the failure of
    every test that fuses, not of the tests that do not."""
    from skelfuse.fusion.warmup import warm_up

    try:
        warm_up(*_configs())
    except Exception as error:  # tests that do not fuse still run
        warnings.warn(f"warming up the fusion kernels failed: {error!r}", stacklevel=1)


def assert_input_error(read, path: Path, *patterns: str, frame: int | None = None,
                       line: int | None = None) -> None:
    """``read(path)`` raises one line of InputError naming ``path`` (and line/frame) and
    matching every regular expression in ``patterns``."""
    import re

    from skelfuse.errors import InputError

    with pytest.raises(InputError) as caught:
        read(str(path))
    message = str(caught.value)
    assert message.startswith(str(path)), message
    assert "\n" not in message
    if frame is not None:
        assert f"frame {frame}:" in message, message
    if line is not None:
        assert f"line {line}:" in message, message
    for pattern in patterns:
        assert re.search(pattern, message), message


def make_stream(
    name: str = "cam",
    n_frames: int = 5,
    n_bodies: int = 1,
    skeleton: str = "kinect_v2",
    seed: int = 0,
    rate: float = 30.0,
) -> CameraStream:
    """A small random stream with every body present and a mix of states."""
    from skelfuse.model.skeletons import get_skeleton

    sk = get_skeleton(skeleton)
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(n_frames, n_bodies, sk.n_joints, 3)) + (0, 0, 2.5)
    states = rng.integers(1, 3, size=(n_frames, n_bodies, sk.n_joints)).astype(np.uint8)
    body_ids = np.tile(np.arange(n_bodies, dtype=np.int64) + 7, (n_frames, 1))
    return CameraStream(
        name=name, skeleton=sk, timestamps=np.arange(n_frames) / rate, positions=positions,
        states=states, body_ids=body_ids,
    )


def best_camera_mpjpe(recording) -> float:
    """MPJPE (mm) of the recording's best single camera against its ground truth."""
    from skelfuse.evaluation.baselines import baselines
    from skelfuse.evaluation.metrics import evaluate

    rows = {k: evaluate(v, recording.truth) for k, v in baselines(recording).items()}
    return next(r.mpjpe_mm for k, r in rows.items() if k.startswith("best camera"))


def simulate_folder(tmp_path_factory, rig: str, *flags: str) -> Path:
    """``skelfuse simulate`` of the shipped clip on ``rig`` into a fresh folder (each camera
    exported as a CSV unless ``flags`` say otherwise); returns the folder."""
    from skelfuse.commands.main import main

    out = tmp_path_factory.mktemp("sim") / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", rig, "-o", str(out),
                 *(flags or ("--export", "csv"))]) == 0
    return out

