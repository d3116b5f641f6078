"""``skelfuse export`` (``skelfuse.sinks.animation``, ``skelfuse.animation.bvh``,
``.markers``): BVH that two independent readers (bvhio, bvh) read back to the fused joints
within 5 mm, C3D that ezc3d and c3d both read, OpenSim's TRC, one file per person, and clear
errors."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.commands.main import main
from skelfuse.io.fused_csv import write_fused_csv

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

#: The issue's tolerance: joints read back within 5 mm.
TOLERANCE = 0.005


@pytest.fixture(scope="module")
def walk():
    """The shipped clip's truth as a fused CSV of two people: the walker (id 4) and a copy
    of them two metres to the side (id 7), who leaves after 100 frames."""
    from skelfuse.sim.retarget import load_motion

    return load_motion("sample")


@pytest.fixture
def fused(tmp_path, walk):
    positions = np.stack([walk.positions, walk.positions + [2.0, 0.0, 0.0]], axis=1)
    positions[100:, 1] = np.nan
    positions[20, 0, walk.skeleton.index("HandLeft")] = np.nan  # one joint not estimated
    path = tmp_path / "fused.csv"
    write_fused_csv(path, walk.timestamps, positions, np.array([4, 7]),
                    walk.skeleton.joint_names)
    return path


def _bvhio_positions(path, rig, frames):
    """Each bone's start per frame as bvhio computes it (where its BVH joint sits)."""
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.full((frames, rig.skeleton.n_joints, 3), np.nan)
    for f in range(frames):
        root.loadPose(f)
        for b, name in enumerate(rig.names):
            p = joints[name].PositionWorld
            out[f, rig.heads[b]] = (p.x, p.y, p.z)
    return out


def test_a_bvh_is_read_back_by_bvhio_to_the_fused_joints(tmp_path, fused, walk):
    """Every joint a bone starts at (all but the seven tips, head, hand tips, thumbs and
    feet, which are End Sites: the ``bvh`` package's test checks those)."""
    pytest.importorskip("bvhio", reason="bvhio (the test extra) reads the BVH back")
    from skelfuse.animation.rig import rig_for

    assert main(["export", str(fused), "-o", str(tmp_path / "walk.bvh"), "--person", "4"]) == 0
    rig = rig_for("kinect_v2")
    back = _bvhio_positions(tmp_path / "walk.bvh", rig, len(walk.timestamps))
    starts = np.unique(rig.heads)
    assert len(starts) == 18
    error = np.linalg.norm(back[:, starts] - walk.positions[:, starts], axis=-1)
    assert error.mean() < TOLERANCE and np.percentile(error, 95) < 2 * TOLERANCE


def _euler_matrix(channels: list[str], angles: list[float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axes = "".join(c[0].upper() for c in channels)
    return Rotation.from_euler(axes, angles, degrees=True).as_matrix()


def test_a_bvh_in_centimetres_is_read_back_by_the_bvh_package(tmp_path, fused, walk):
    """The ``bvh`` package parses; forward kinematics here, with scipy's Euler angles in
    the channel order the file states."""
    pytest.importorskip("bvh", reason="bvh (the test extra) reads the BVH back")
    from bvh import Bvh

    assert main(["export", str(fused), "-o", str(tmp_path / "walk.bvh"), "--person", "4",
                 "--units", "cm"]) == 0
    mocap = Bvh((tmp_path / "walk.bvh").read_text())
    assert mocap.nframes == len(walk.timestamps)
    assert mocap.frame_time == pytest.approx(1 / 30, rel=1e-6)
    names = mocap.get_joints_names()
    skeleton = walk.skeleton
    heads = {"Hips": skeleton.root}
    from skelfuse.animation.rig import rig_for

    rig = rig_for(skeleton)
    heads.update({n: rig.heads[b] for b, n in enumerate(rig.names)})
    errors = []
    for f in range(0, mocap.nframes, 7):
        world = {}
        for name in names:
            channels = mocap.joint_channels(name)
            values = mocap.frame_joint_channels(f, name, channels)
            rotation = _euler_matrix([c for c in channels if "rotation" in c],
                                     [v for c, v in zip(channels, values, strict=True)
                                      if "rotation" in c])
            offset = np.array(mocap.joint_offset(name), float)
            parent = mocap.joint_parent(name)
            if parent is None:
                position = np.array(values[:3], float)
                world[name] = (position, rotation)
            else:
                origin, turn = world[parent.name]
                world[name] = (origin + turn @ offset, turn @ rotation)
            errors.append(np.linalg.norm(world[name][0] / 100 - walk.positions[f, heads[name]]))
            if name != "Hips" and not rig.children[rig.bone(name)]:
                site = next(mocap.get_joint(name).filter("End"))
                end = np.array(site["OFFSET"], float)
                tail = rig.tails[rig.bone(name)]
                tip = world[name][0] + world[name][1] @ end
                errors.append(np.linalg.norm(tip / 100 - walk.positions[f, tail]))
    # every BVH joint (the hips and 24 bones) and the seven End Sites: all 25 joints
    assert len(errors) == (1 + 24 + 7) * len(range(0, mocap.nframes, 7))
    assert np.mean(errors) < TOLERANCE


@pytest.mark.filterwarnings("ignore:No analog data")  # c3d's note: a marker file has none
def test_a_c3d_is_read_by_ezc3d_and_by_c3d_with_labels_rate_and_missing_points(
        tmp_path, fused, walk):
    ezc3d = pytest.importorskip("ezc3d", reason="ezc3d (the export extra) writes C3D")
    c3d = pytest.importorskip("c3d", reason="c3d (the test extra) reads C3D")
    assert main(["export", str(fused), "-o", str(tmp_path / "walk.c3d")]) == 0
    first, second = tmp_path / "walk_person4.c3d", tmp_path / "walk_person7.c3d"
    assert first.exists() and second.exists()
    data = ezc3d.c3d(str(first))
    labels = data["parameters"]["POINT"]["LABELS"]["value"]
    assert labels == list(walk.skeleton.joint_names)
    assert data["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(30.0)
    assert data["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]
    points = np.transpose(data["data"]["points"][:3] / 1000, (2, 1, 0))  # (T, J, 3), from mm
    hand = walk.skeleton.index("HandLeft")
    assert np.isnan(points[20, hand]).all()
    assert data["data"]["meta_points"]["residuals"][0, hand, 20] < 0
    points[20, hand] = walk.positions[20, hand]
    np.testing.assert_allclose(points, walk.positions, atol=1e-6)
    # the second person: 100 frames, then gone (their file ends with them)
    assert ezc3d.c3d(str(second))["data"]["points"].shape[2] == 100
    with open(first, "rb") as handle:
        reader = c3d.Reader(handle)
        assert reader.point_rate == pytest.approx(30.0)
        assert [label.strip() for label in reader.point_labels] == labels
        frames = [points for _, points, _ in reader.read_frames()]
    assert len(frames) == len(walk.timestamps)
    # c3d returns x y z residual camera-mask in the file's unit
    np.testing.assert_allclose(frames[10][:, :3] / 1000, walk.positions[10], atol=1e-3)
    assert (frames[10][:, 3] >= 0).all()  # every point valid, but the one left out
    assert frames[20][hand, 3] == -1 and (np.delete(frames[20][:, 3], hand) >= 0).all()


def test_a_trc_has_opensims_header_and_millimetres(tmp_path, fused, walk):
    assert main(["export", str(fused), "-o", str(tmp_path / "walk.trc"), "--person", "7"]) == 0
    lines = (tmp_path / "walk.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))
    assert header["DataRate"] == "30" and header["Units"] == "mm"
    assert header["NumFrames"] == "100" and header["NumMarkers"] == "25"
    assert lines[3].split("\t")[2] == "SpineBase"
    assert lines[4].split("\t")[2:5] == ["X1", "Y1", "Z1"]
    row = lines[6].split("\t")
    assert row[:2] == ["1", "0.000000"]
    expected = (walk.positions[0, 0] + [2.0, 0.0, 0.0]) * 1000
    np.testing.assert_allclose([float(v) for v in row[2:5]], expected, atol=1e-3)


def test_missing_frames_of_a_person_keep_their_pose_in_a_bvh(tmp_path, walk):
    """A fused CSV leaves out frames where nobody has an estimate: the BVH still runs at
    the fused rate, holding the pose over the gap."""
    from bvh import Bvh

    positions = walk.positions[:, None].copy()
    positions[40:50] = np.nan
    write_fused_csv(tmp_path / "gap.csv", walk.timestamps, positions, np.array([0]),
                    walk.skeleton.joint_names)
    assert main(["export", str(tmp_path / "gap.csv"), "-o", str(tmp_path / "gap.bvh")]) == 0
    mocap = Bvh((tmp_path / "gap.bvh").read_text())
    assert mocap.nframes == len(walk.timestamps)
    assert mocap.frames[45] == mocap.frames[39]


@pytest.mark.parametrize(("argv", "message"), [
    (["-o", "OUT.fbx"], "no export writes .fbx"),
    (["-o", "OUT.bvh", "--person", "99"], "--person 99: no such person"),
    (["-o", "OUT.bvh", "--units", "mm"], "a .bvh file is written in m or cm"),
])
def test_bad_exports_are_one_line_and_status_2(tmp_path, fused, capsys, argv, message):
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in argv]
    assert main(["export", str(fused), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not list(tmp_path.glob("out*"))


def test_an_empty_or_truncated_fused_csv_is_refused(tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("frame,time,body,joint,x,y,z\n")
    assert main(["export", str(empty), "-o", str(tmp_path / "x.bvh")]) == 2
    truncated = tmp_path / "cut.csv"
    truncated.write_text("frame,time,body,joint,x,y,z\n0,0.0,0,SpineBase,0.1,0.9")
    assert main(["export", str(truncated), "-o", str(tmp_path / "x.bvh")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "Traceback" not in err
    assert not (tmp_path / "x.bvh").exists()


def test_the_export_sink_is_what_open_sink_gives_for_the_extensions(tmp_path, walk):
    from skelfuse.model.frames import FusedChunk
    from skelfuse.sinks import open_sink

    chunk = FusedChunk(walk.timestamps, walk.positions[:, None], np.zeros((len(walk.timestamps),
                                                                           1), np.int64))
    with open_sink(tmp_path / "a.trc", walk.skeleton, rate=30.0) as sink:
        sink.write_chunk(chunk)
    assert (tmp_path / "a.trc").read_text().startswith("PathFileType")
    with pytest.raises(RuntimeError), open_sink(tmp_path / "b.trc", walk.skeleton) as sink:
        sink.write_chunk(chunk)
        raise RuntimeError("the fusing failed")
    assert not (tmp_path / "b.trc").exists()  # an error leaves no file


def test_the_first_bvh_export_says_it_compiles_and_the_next_does_not(tmp_path, fused):
    """With numba's cache empty (a fresh NUMBA_CACHE_DIR), the first run says once that it
    compiles the animation kernel; the second loads it and says nothing of it."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run(name: str) -> str:
        done = subprocess.run([sys.executable, "-m", "skelfuse", "export", str(fused), "-o",
                               str(tmp_path / name), "--person", "4"], env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        return done.stderr

    first = run("a.bvh")
    assert first.count("compiling the animation kernel, first run only") == 1
    assert "compiling" not in run("b.bvh")
    assert (tmp_path / "a.bvh").read_text() == (tmp_path / "b.bvh").read_text()
