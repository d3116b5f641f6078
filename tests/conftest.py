"""Shared fixtures: where the real recordings are, small synthetic streams, and the fusion
kernels compiled once for the whole session."""

from __future__ import annotations

import contextlib
import functools
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from skelfuse.model.recording import CameraStream

#: Every LSL use in the tests (this process, pytest-xdist workers, the nodes and hubs they
#: start) discovers streams on loopback only, with the shipped configuration; each test
#: process gets a session of its own (liblsl's SessionID), so tests in two xdist workers
#: never see each other's streams. liblsl reads it before its first stream.
LSL_CONFIG = Path(__file__).resolve().parents[1] / "src" / "skelfuse" / "data" / "lsl-loopback.cfg"


def _own_lsl_session() -> str:
    import atexit
    import shutil
    import tempfile

    folder = tempfile.mkdtemp(prefix="skelfuse-lsl-")
    atexit.register(shutil.rmtree, folder, True)
    text = LSL_CONFIG.read_text(encoding="utf-8")
    if "SessionID" not in text:
        raise RuntimeError(f"{LSL_CONFIG} has no SessionID to make per process")
    lines = [f"SessionID = skelfuse-test-{os.getpid()}" if line.startswith("SessionID")
             else line for line in text.splitlines()]
    path = os.path.join(folder, "lsl-loopback.cfg")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


os.environ["LSLAPICFG"] = _own_lsl_session()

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


def azure_pair(session: str):
    """The two real Azure Kinects of ``../shared/data/azure_kinect_dual`` in set
    ``session`` ("01", "02"), as one recording (skipped where the data is absent)."""
    from skelfuse.io import read_recording

    data = shared("azure_kinect_dual")
    return read_recording([f"master={data / f'{session}_master' / 'positions_3d.csv'}",
                           f"sub={data / f'{session}_sub' / 'positions_3d.csv'}"])


def cameras_in_world(recording, calibration) -> list[np.ndarray]:
    """Each camera's first body ``(T, J, 3)`` in the world frame, NaN where not tracked."""
    cameras = []
    for name, stream in recording.cameras.items():
        world = calibration.camera(name).to_world(stream.positions[:, 0])
        world[stream.states[:, 0] == 0] = np.nan
        cameras.append(world)
    return cameras


def limb_lengths(positions: np.ndarray, skeleton) -> np.ndarray:
    """``(T, B)`` metres: each limb bone's length per frame (NaN where an end is absent)."""
    limbs = [k for k, (_, child) in enumerate(skeleton.bones)
             if skeleton.groups[child] in ("arm", "leg", "hand", "foot")]
    bones = skeleton.bones[limbs]
    return np.linalg.norm(positions[:, bones[:, 1]] - positions[:, bones[:, 0]], axis=-1)


def limb_spread(positions: np.ndarray, skeleton) -> float:
    """The median over limb bones of each bone's length standard deviation, metres."""
    return float(np.nanmedian(np.nanstd(limb_lengths(positions, skeleton), axis=0)))


def framesets(recording):
    """Each tick of ``recording`` as ``Fuser.step`` takes it: ``(time, {camera: frame})``,
    in tick order (the offline tick grid, calibrated clock offsets applied)."""
    from skelfuse.fusion.observe import CameraFrame, frames_from_recording

    raw = frames_from_recording(recording, recording.calibration)
    for k, time in enumerate(raw.tick_times):
        yield float(time), {name: CameraFrame(raw.positions[c][k], raw.states[c][k],
                                              raw.body_ids[c][k])
                            for c, name in enumerate(raw.cameras)}


# ----- the fusion kernels, compiled once per session --------------------------------------
#
# One child process compiles the Kalman and particle kernels into numba's on-disk cache
# while the tests that never fuse run (a test module says so with ``USES_KERNELS = False``;
# those modules run first). The child holds an exclusive lock on a file for as long as it
# compiles; the first test that fuses, in this process or in any pytest-xdist worker, waits
# on that lock and then loads the kernels from the cache. So the suite compiles once.

#: The child compiling the kernels (see pytest_configure).
_COMPILING: list[subprocess.Popen] = []
#: The filter kinds whose kernels the session warms up.
_KINDS = ("kalman", "particle")
_CHILD = ("import sys, time; begin = time.monotonic(); "
          "from skelfuse.fusion.config import FusionConfig; "
          "from skelfuse.fusion.warmup import warm_up; "
          "warm_up(*(FusionConfig().with_changes(filter={'kind': k}) for k in sys.argv[1:]), "
          "parallel=False); "
          "print(f'{time.monotonic() - begin:.0f}')")
#: The environment variable naming the lock file the compiling child holds (workers
#: inherit it from the controller).
_LOCK_VARIABLE = "SKELFUSE_TEST_COMPILE_LOCK"


def _configs():
    from skelfuse.fusion.config import FusionConfig

    return [FusionConfig().with_changes(filter={"kind": kind}) for kind in _KINDS]


def pytest_configure(config) -> None:
    """Start the compiling child when numba's cache lacks a kernel (in the controller of an
    xdist run, never in its workers). The Kalman and particle loops share most of their
    stages, so one process compiles both (two side by side took longer)."""
    if config.option.collectonly or hasattr(config, "workerinput"):  # an xdist worker
        return
    from skelfuse.fusion.warmup import needs_compiling

    kinds = [kind for kind, c in zip(_KINDS, _configs(), strict=True) if needs_compiling(c)]
    if not kinds:
        return
    import fcntl
    import tempfile

    handle, lock = tempfile.mkstemp(prefix="skelfuse-test-compile-", suffix=".lock")
    fcntl.flock(handle, fcntl.LOCK_EX)  # taken before the child starts; the child keeps it
    _COMPILING.append(subprocess.Popen([sys.executable, "-c", _CHILD, *kinds],
                                       stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                       text=True, pass_fds=(handle,)))
    os.close(handle)  # the lock lives on in the child's copy until it exits
    os.environ[_LOCK_VARIABLE] = lock


def pytest_report_header(config) -> list[str]:
    if not _COMPILING:
        return []
    return ["compiling the fusion kernels in the background (numba's cache lacks them); the "
            "tests that never fuse run meanwhile"]


def pytest_collection_modifyitems(session, config, items) -> None:
    """The tests of modules that never fuse first (a stable sort: same order in every
    worker), so they run while the kernels compile."""
    items.sort(key=lambda item: getattr(item.module, "USES_KERNELS", True))


def pytest_terminal_summary(terminalreporter) -> None:
    for child in _COMPILING:
        seconds, _ = child.communicate()
        said = (f"in {seconds.strip()} s" if child.returncode == 0 else
                f"with exit status {child.returncode}: compiled where needed instead")
        terminalreporter.write_line(f"the fusion kernels compiled in the background {said}")


def pytest_unconfigure(config) -> None:
    for child in _COMPILING:  # a session that ends early leaves no compiler behind
        if child.poll() is None:
            child.kill()
            child.wait()
    lock = os.environ.pop(_LOCK_VARIABLE, None)
    if lock and not hasattr(config, "workerinput"):
        with contextlib.suppress(OSError):
            os.remove(lock)


@functools.cache
def _kernels_ready() -> None:
    """Wait for the compiling child (its lock), then load the Kalman and particle kernels
    into this process from numba's cache (compiled here if the child failed). A kernel that
    does not compile is a warning here, and the failure of every test that fuses."""
    lock = os.environ.get(_LOCK_VARIABLE)
    if lock and os.path.exists(lock):
        import fcntl

        with open(lock) as file:
            fcntl.flock(file, fcntl.LOCK_EX)  # granted once the child has exited
    from skelfuse.fusion.warmup import warm_up

    try:
        warm_up(*_configs())
    except Exception as error:  # tests that do not fuse still run
        warnings.warn(f"warming up the fusion kernels failed: {error!r}", stacklevel=1)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels(request) -> None:
    """The kernels in this process before the first test of a module that may fuse (every
    module but those that say ``USES_KERNELS = False``), so no test's duration holds the
    compile time and no subprocess a test starts races an unfinished cache."""
    if getattr(request.module, "USES_KERNELS", True):
        _kernels_ready()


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

