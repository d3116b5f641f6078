"""skelfuse batch, before any fusing: which files make which take of which rig (the NTU
RGB+D and Northwestern-UCLA namings, a user's pattern), the dry run, and the usage errors."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest

from conftest import shared
from skelfuse.batch.naming import discover, pattern_scheme
from skelfuse.batch.state import BatchLock, remove_temporary
from skelfuse.commands.main import main
from skelfuse.errors import InputError

#: Never fuses.
USES_KERNELS = False


def _touch(root: Path, *names: str) -> None:
    for name in names:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("x")


def test_ntu_names_group_cameras_into_takes_and_setups_into_rigs(tmp_path):
    _touch(tmp_path, "S001C001P001R001A001.skeleton", "S001C002P001R001A001.skeleton",
           "S001C003P001R001A001.skeleton", "S001C001P002R001A001.skeleton",
           "deep/S002C002P001R002A060.skeleton", "README.txt", "S001C001P001R001A001.avi")
    plan = discover(tmp_path)
    assert plan.scheme == "ntu"
    assert list(plan.rigs) == ["S001", "S002"]
    first = plan.rigs["S001"].takes[0]
    assert (first.name, list(first.cameras)) == ("S001P001R001A001", ["C001", "C002", "C003"])
    assert first.cameras["C002"] == str(tmp_path / "S001C002P001R001A001.skeleton")
    assert [t.key for t in plan.takes] == ["S001/S001P001R001A001", "S001/S001P002R001A001",
                                           "S002/S002P001R002A060"]
    assert plan.rigs["S001"].cameras == ["C001", "C002", "C003"]
    assert plan.ignored == ["README.txt", "S001C001P001R001A001.avi"]
    assert plan.files == 5


def test_nwucla_names_share_a_rig_per_subject(tmp_path):
    _touch(tmp_path, *(f"a01_s0{s}_e0{e}_v0{v}.json" for s in (1, 2) for e in (0, 1)
                       for v in (1, 2, 3)))
    plan = discover(tmp_path, "nwucla")
    assert list(plan.rigs) == ["s01", "s02"]
    assert [t.name for t in plan.rigs["s01"].takes] == ["a01_s01_e00", "a01_s01_e01"]
    assert list(plan.rigs["s02"].takes[1].cameras) == ["v01", "v02", "v03"]


def test_the_scheme_is_told_by_the_names_when_not_given(tmp_path):
    _touch(tmp_path, "a01_s01_e00_v01.csv", "a01_s01_e00_v02.csv", "S001C001P001R001A001.csv")
    assert discover(tmp_path).scheme == "nwucla"  # two files against one


def test_a_pattern_names_rig_take_and_camera(tmp_path):
    _touch(tmp_path, "lab_a/walk_01_kinect1.csv", "lab_a/walk_01_kinect2.csv",
           "lab_b/run_kinect1.csv", "lab_b/notes.csv")
    plan = discover(tmp_path, pattern="{rig}/{take}_{camera}.csv")
    assert list(plan.rigs) == ["lab_a", "lab_b"]
    # a field takes as much as it can: the take splits at its last _
    assert [(t.key, list(t.cameras)) for t in plan.takes] == [
        ("lab_a/walk_01", ["kinect1", "kinect2"]), ("lab_b/run", ["kinect1"])]
    assert plan.ignored == ["lab_b/notes.csv"]
    one_rig = discover(tmp_path, pattern="*/{take}_{camera}.csv")
    assert list(one_rig.rigs) == ["rig"]


@pytest.mark.parametrize(("pattern", "message"), [
    ("{rig}/{take}.csv", r"has no \{camera\}"),
    ("{camera}.csv", r"has no \{take\}"),
    ("{take}_{camera}_{take}.csv", r"names \{take\} twice"),
    ("{take}_{cam}.csv", r"unknown field \{cam\}"),
])
def test_a_bad_pattern_says_what_is_wrong(pattern, message):
    with pytest.raises(InputError, match=message):
        pattern_scheme(pattern)


def test_two_files_for_one_camera_are_a_problem_not_a_silent_pick(tmp_path):
    _touch(tmp_path, "S001C001P001R001A001.skeleton", "S001C001P001R001A001.csv",
           "S001C002P001R001A001.skeleton", "S001C001P002R001A001.skeleton")
    plan = discover(tmp_path, "ntu")
    assert [t.key for t in plan.takes] == ["S001/S001P002R001A001"]
    (key, problem), = plan.problems
    assert key == "S001/S001P001R001A001"
    assert "camera C001 has two files" in problem


def test_a_folder_without_takes_is_one_clear_error(tmp_path, capsys):
    _touch(tmp_path, "notes.txt", "video.mp4")
    assert main(["batch", str(tmp_path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert str(tmp_path) in err and "--pattern" in err
    assert main(["batch", str(tmp_path / "nowhere"), "-o", str(tmp_path / "out")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_usage_errors_are_one_line(tmp_path, capsys):
    _touch(tmp_path, "S001C001P001R001A001.skeleton")
    out = str(tmp_path / "out")
    assert main(["batch", str(tmp_path), "-o", out, "--engine", "serial", "--workers", "2"]) == 2
    assert "--workers sets the Dask engine" in capsys.readouterr().err
    assert main(["batch", str(tmp_path), "-o", out, "--scheme", "ntu", "--pattern", "x"]) == 2
    assert "not allowed with" in capsys.readouterr().err
    assert main(["batch", str(tmp_path), "-o", out, "--calibration", "missing.json"]) == 2
    assert "no such calibration file" in capsys.readouterr().err
    (tmp_path / "file").write_text("")
    assert main(["batch", str(tmp_path), "-o", str(tmp_path / "file")]) == 2
    assert "names the output folder" in capsys.readouterr().err


def test_the_dry_run_lists_takes_and_writes_nothing(tmp_path, capsys):
    _touch(tmp_path, "in/S001C001P001R001A001.skeleton", "in/S001C002P001R001A001.skeleton",
           "in/S001C001P001R001A002.skeleton")
    out = tmp_path / "out"
    assert main(["batch", str(tmp_path / "in"), "-o", str(out), "--dry-run"]) == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines() == ["S001/S001P001R001A001\tC001 C002\tto fuse",
                                         "S001/S001P001R001A002\tC001\tto fuse"]
    assert "3 files in 2 takes of 1 rig, named as ntu" in captured.err
    assert "1 with 2 cameras, 1 with 1 camera" in captured.err
    assert not out.exists()


def test_the_output_folder_inside_the_input_is_not_read(tmp_path):
    _touch(tmp_path, "S001C001P001R001A001.skeleton", "out/S001/S009C001P001R001A001.skeleton")
    plan = discover(tmp_path, exclude=tmp_path / "out")
    assert [t.key for t in plan.takes] == ["S001/S001P001R001A001"]


def test_one_batch_at_a_time_in_a_folder(tmp_path):
    with BatchLock(str(tmp_path)), pytest.raises(InputError, match="another skelfuse batch"), \
            BatchLock(str(tmp_path)):
        pass
    with BatchLock(str(tmp_path)):  # released with the first
        pass


def test_temporary_files_of_unfinished_writes_are_removed(tmp_path):
    import tempfile

    rig = tmp_path / "S001"
    rig.mkdir()
    # what skelfuse's atomic writers leave when killed: .NAME.XXXXXXXX.tmp beside NAME
    tempfile.mkstemp(prefix=".S001P001R001A001.csv.", suffix=".tmp", dir=rig)
    (rig / ".notes.tmp").write_text("someone else's")
    (rig / "S001P001R001A001.csv").write_text("whole")
    (tmp_path / ".skelfuse-batch.lock").write_text("")
    assert remove_temporary(str(tmp_path), ["S001"]) == 1
    assert sorted(p.name for p in rig.iterdir()) == [".notes.tmp", "S001P001R001A001.csv"]
    assert (tmp_path / ".skelfuse-batch.lock").exists()


def test_the_shared_datasets_are_found_as_named(tmp_path):
    ntu, nwucla = shared("ntu"), shared("nw_ucla")
    plan = discover(ntu)
    assert plan.scheme == "ntu" and len(plan.takes) == 7 and not plan.ignored
    assert sorted(plan.rigs) == ["S001", "S002", "S003", "S004"]
    plan = discover(nwucla)
    assert plan.scheme == "nwucla" and list(plan.rigs) == ["s01"]
    assert len(plan.takes) == 51 and all(len(t.cameras) == 3 for t in plan.takes)
    shutil.copy(next(ntu.iterdir()), tmp_path)
    assert discover(tmp_path).scheme == "ntu"


def test_progress_tells_done_failed_left_rate_and_time_to_go():
    import io

    from skelfuse.batch import Progress

    stream = io.StringIO()
    progress = Progress(10, done_before=5, stream=stream, every=0.0)
    progress.update(True)
    time.sleep(0.02)
    progress.update(False)
    time.sleep(0.02)
    progress.update(True)
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3 and all(line.startswith("skelfuse batch: ") for line in lines)
    assert "1 of 10 takes done (and 5 done before), 0 failed, 9 left" in lines[0]
    assert "takes/s" not in lines[0]  # no rate from one take
    last = lines[-1]
    assert "2 of 10 takes done (and 5 done before), 1 failed, 7 left; " in last
    rate = float(last.split("; ")[1].split(" takes/s")[0])
    assert 20 < rate < 100  # two more takes in about 0.04 s
    assert last.endswith(" s to go")


def test_calibration_takes_are_spread_over_the_rig():
    from skelfuse.batch.tasks import spread_order

    for n in (1, 2, 5, 16, 37):
        order = spread_order(n)
        assert sorted(order) == list(range(n))
        assert order[:2] == [0, n - 1][:n]
    assert spread_order(9)[:3] == [0, 8, 4]  # the ends, then the middle


def test_a_cameras_residual_is_its_distance_from_the_fused_people():
    """10 mm off the fused person, whether the camera reports left and right straight or
    swapped (it sees the back), on the fused skeleton or another kind; nothing when its
    frames are not at the fused ticks."""
    import numpy as np

    from skelfuse.batch.tasks import camera_residuals, verdict
    from skelfuse.model.calibration import Calibration, CameraCalibration
    from skelfuse.model.recording import CameraStream, PoseSequence, Recording
    from skelfuse.model.skeletons import KINECT_V1, KINECT_V2, joint_mapping, map_joints

    rng = np.random.default_rng(1)
    times = np.arange(30) / 30
    person = rng.normal(0, 0.3, (30, 1, KINECT_V2.n_joints, 3)) + [0, 1, 2]
    fused = PoseSequence(times, person, np.array([7]), KINECT_V2)
    shift = np.array([0.010, 0.0, 0.0])

    def camera(name, skeleton, positions, at=times):
        return CameraStream(name, skeleton, at, positions[:, :1] + shift,
                            np.full(positions.shape[:2][:1] + (1, skeleton.n_joints), 2,
                                    np.uint8), np.zeros((len(at), 1), np.int64))

    v1, _ = map_joints(person, np.full(person.shape[:-1], 2, np.uint8),
                       joint_mapping(KINECT_V2, KINECT_V1))
    streams = [camera("straight", KINECT_V2, person),
               camera("mirrored", KINECT_V2, person[:, :, KINECT_V2.mirror]),
               camera("kinect1", KINECT_V1, v1),
               camera("late", KINECT_V2, person, times + 10.0)]
    recording = Recording({s.name: s for s in streams})
    calibration = Calibration({s.name: CameraCalibration(np.eye(4), 0.0) for s in streams})
    residuals = camera_residuals(recording, calibration, fused)
    assert residuals == {"straight": 10.0, "mirrored": 10.0, "kinect1": 10.0, "late": None}
    assert verdict(residuals) == "good"
    assert verdict({"a": 20.0, "b": 75.0}) == "fair"
    assert verdict({"a": 20.0, "b": 95.0}) == "poor"
    assert verdict({"a": 5.0}) == "single camera"
    assert verdict({"a": None, "b": None}) == "no overlap"


def test_without_dask_the_batch_says_how_to_get_it(monkeypatch):
    import sys

    from skelfuse.batch.engine import _client

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if not installed

    with pytest.raises(InputError, match=r"pip install 'skelfuse\[batch\]' \(or use --engine "
                       r"serial\)"):
        _client(1, None, None)
