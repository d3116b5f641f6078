"""``skelfuse export`` of camera recordings: fused first, as ``fuse`` would, then written;
the rotations of a fused person return its joints but for the stretch of its bones."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import simulate_folder
from skelfuse.commands.main import main


def test_a_simulated_recording_is_fused_then_exported_as_the_fused_csv_is(
        tmp_path_factory, tmp_path, capsys):
    from skelfuse.animation.rest import learn_rest
    from skelfuse.animation.rig import rig_for
    from skelfuse.animation.rotations import forward_kinematics, solve
    from skelfuse.evaluation.report import read_estimate

    sim = simulate_folder(tmp_path_factory, "thesis-90", "--export", "csv")
    recording = str(sim / "recording.skf")
    assert main(["fuse", recording, "-o", str(tmp_path / "fused.csv")]) == 0
    assert main(["export", recording, "-o", str(tmp_path / "fused.trc")]) == 0
    assert "fusing" in capsys.readouterr().err
    fused = read_estimate(tmp_path / "fused.csv")
    lines = (tmp_path / "fused.trc").read_text().splitlines()
    joints = fused.positions[:, 0]
    frames = np.flatnonzero(np.isfinite(joints).all(axis=-1).any(axis=-1))
    assert int(lines[2].split("\t")[2]) == frames[-1] - frames[0] + 1
    first = [float(v) / 1000 for v in lines[6].split("\t")[2:5]]
    np.testing.assert_allclose(first, joints[frames[0], 0], atol=1e-5)
    # the rotations of the fused person, through forward kinematics, give its joints back:
    # exactly with each frame's bone lengths; on the rest skeleton, off by no more than
    # the stretch of the bones on the way from the pelvis (the fused lengths still vary)
    rig = rig_for(fused.skeleton)
    rest = learn_rest(joints, rig)
    pose = solve(joints, rig, rest.directions)
    root = joints[:, rig.skeleton.root]
    lengths = np.linalg.norm(joints[:, rig.tails] - joints[:, rig.heads], axis=-1)
    exact = forward_kinematics(root, pose.bones, rig, lengths, rest.directions)
    seen = np.isfinite(joints).all(axis=-1)
    assert np.max(np.abs(exact - joints)[seen]) < 1e-6
    back = forward_kinematics(root, pose.bones, rig, rest.lengths, rest.directions)
    stretch = np.zeros_like(lengths)
    for b in range(rig.n_bones):
        above = stretch[:, rig.parents[b]] if rig.parents[b] >= 0 else 0.0
        stretch[:, b] = above + np.abs(lengths[:, b] - rest.lengths[b])
    error = np.linalg.norm(back - joints, axis=-1)[:, rig.tails]
    known = np.isfinite(error) & np.isfinite(stretch)
    assert known.mean() > 0.9
    assert (error[known] <= stretch[known] + 1e-6).all()


def test_a_fused_recording_exported_as_c3d_has_the_fusions_uncertainty_as_residuals(
        tmp_path_factory, tmp_path):
    """Fused in the export, each point's C3D residual is its estimate's spread (the RMS
    per-axis σ of the filter's covariance), in mm: positive wherever there is a point, -1
    where there is none, and larger for the hands and feet (seen worse) than the torso."""
    import ezc3d

    from skelfuse.fusion.fuser import Fuser
    from skelfuse.io import read_file

    sim = simulate_folder(tmp_path_factory, "thesis-90", "--export", "csv")
    recording = read_file(sim / "recording.skf")
    assert main(["export", str(sim / "recording.skf"), "-o", str(tmp_path / "f.c3d")]) == 0
    data = ezc3d.c3d(str(tmp_path / "f.c3d"))
    residuals = data["data"]["meta_points"]["residuals"][0]  # (J, T) mm
    valid = np.isfinite(data["data"]["points"][:3]).all(axis=0)
    assert (residuals[valid] > 0).all() and (residuals[~valid] == -1).all()
    skeleton = recording.streams()[0].skeleton
    torso = [skeleton.index(n) for n in ("SpineBase", "SpineMid", "SpineShoulder")]
    ends = [skeleton.index(n) for n in ("HandLeft", "HandRight", "FootLeft", "FootRight")]
    typical = np.median(residuals[valid])
    assert 1.0 < typical < 60.0
    assert np.median(residuals[ends][valid[ends]]) > np.median(residuals[torso][valid[torso]])
    # the chunks the fuser hands its sinks carry the spreads, NaN exactly where no estimate
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration)
    for chunk in fuser.chunks(recording):
        occupied = chunk.ids >= 0
        estimated = np.isfinite(chunk.positions).all(axis=-1) & occupied[..., None]
        assert chunk.spreads is not None
        assert (np.isfinite(chunk.spreads) == estimated).all()


def test_fuse_writes_a_skf_of_the_fused_people_with_their_calibration(tmp_path_factory,
                                                                      tmp_path):
    """``fuse -o OUT.skf``: the people of the CSV run at full precision, the calibration they
    are in kept with them, and the file read back as an estimate (eval, export)."""
    from skelfuse.evaluation.report import read_estimate
    from skelfuse.io import read_file

    sim = simulate_folder(tmp_path_factory, "thesis-90", "--export", "csv")
    recording = str(sim / "recording.skf")
    assert main(["fuse", recording, "-o", str(tmp_path / "fused.csv")]) == 0
    assert main(["fuse", recording, "-o", str(tmp_path / "fused.skf")]) == 0
    from_csv, from_skf = (read_estimate(tmp_path / name) for name in ("fused.csv", "fused.skf"))
    np.testing.assert_array_equal(from_csv.timestamps.round(6), from_skf.timestamps.round(6))
    np.testing.assert_allclose(from_skf.positions, from_csv.positions, atol=1e-6)
    assert np.isnan(from_skf.positions).sum() == np.isnan(from_csv.positions).sum()
    stored = read_file(tmp_path / "fused.skf")
    assert not stored.cameras and stored.metadata["poses"] == "fused"
    truth_rig = read_file(recording).calibration
    assert stored.calibration is not None
    assert list(stored.calibration.cameras) == list(truth_rig.cameras)
    for name, camera in truth_rig.cameras.items():
        np.testing.assert_allclose(stored.calibration.cameras[name].world_from_camera,
                                   camera.world_from_camera)
    assert main(["eval", str(tmp_path / "fused.skf"), "--truth", recording]) == 0
    assert main(["export", str(tmp_path / "fused.skf"), "-o", str(tmp_path / "f.trc")]) == 0


def test_a_fused_csv_exported_as_c3d_keeps_its_spreads_as_residuals(tmp_path_factory,
                                                                    tmp_path):
    """The fused CSV's ``spread`` column is read back: exported from the CSV, a C3D has the
    residuals it has when the recording is fused in the export (to the CSV's micrometre)."""
    import ezc3d

    sim = simulate_folder(tmp_path_factory, "thesis-90", "--export", "csv")
    recording = str(sim / "recording.skf")
    assert main(["fuse", recording, "-o", str(tmp_path / "fused.csv")]) == 0
    assert main(["export", str(tmp_path / "fused.csv"), "-o", str(tmp_path / "a.c3d")]) == 0
    assert main(["export", recording, "-o", str(tmp_path / "b.c3d")]) == 0
    from_csv, direct = (ezc3d.c3d(str(tmp_path / name))["data"]["meta_points"]["residuals"][0]
                        for name in ("a.c3d", "b.c3d"))
    assert from_csv.shape == direct.shape and (from_csv > 0).any()
    # C3D stores residuals in whole units of its scale (1 mm here): the CSV's micrometres
    # round the same way but where a value sits on a half
    np.testing.assert_allclose(from_csv, direct, atol=1.0)
    assert np.mean(from_csv == direct) > 0.99


@pytest.mark.parametrize("spread, message", [
    ("abc", "spread 'abc' is not a number"), ("-0.01", "spread '-0.01' is negative"),
    ("nan", "spread 'nan' is not a finite number")])
def test_a_bad_spread_in_a_fused_csv_is_one_clear_error(tmp_path, capsys, spread, message):
    path = tmp_path / "fused.csv"
    path.write_text("frame,time,body,joint,x,y,z,spread\n0,0.0,1,SpineBase,0,1,2,0.01\n"
                    f"0,0.0,1,SpineMid,0,1.2,2,{spread}\n1,0.033,1,SpineBase,0,1,2,\n")
    assert main(["export", str(path), "-o", str(tmp_path / "f.c3d")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "fused.csv" in err, err
    assert "line 3" in err and not (tmp_path / "f.c3d").exists()
