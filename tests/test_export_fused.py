"""``skelfuse export`` of camera recordings: fused first, as ``fuse`` would, then written;
the rotations of a fused person return its joints but for the stretch of its bones."""

from __future__ import annotations

import numpy as np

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
