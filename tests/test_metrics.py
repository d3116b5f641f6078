"""Metrics, baselines and the eval report: constructed errors must give their known values."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.evaluation.baselines import (
    NAIVE_AVERAGE,
    WEIGHTED_AVERAGE,
    WINNER_TAKES_ALL,
    baselines,
    naive_average,
    nearest_bodies,
)
from skelfuse.evaluation.metrics import align_to_truth, evaluate, mpjpe_mm
from skelfuse.evaluation.report import evaluate_files, format_table, read_estimate
from skelfuse.io import read_file, write
from skelfuse.io.csv import write_camera_csv
from skelfuse.io.fused_csv import write_fused_csv
from skelfuse.io.native import write_native
from skelfuse.model.calibration import Calibration, CameraCalibration
from skelfuse.model.recording import CameraStream, PoseSequence, Recording
from skelfuse.model.skeletons import KINECT_V1, KINECT_V2, joint_mapping, map_joints

RATE = 30.0
#: Mean length of a 3D Gaussian error of per-axis std sigma is sigma * 2 sqrt(2 / pi).
CHI3_MEAN = 2.0 * math.sqrt(2.0 / math.pi)


# --------------------------------------------------------------------------------------
# Synthetic motion: a rigid pose turning and swaying, so bone lengths never change


def base_pose(skeleton=KINECT_V2) -> np.ndarray:
    """``(J, 3)`` metres: left joints at +x, right ones at -x, spread up the body."""
    x = np.array([{"left": 0.2, "right": -0.2}.get(side, 0.0) for side in skeleton.sides])
    y = np.linspace(0.1, 1.7, skeleton.n_joints)
    z = np.random.default_rng(1).normal(scale=0.05, size=skeleton.n_joints)
    return np.stack([x, y, z], axis=-1)


def motion(times: np.ndarray, shift=(0.0, 0.0, 0.0), skeleton=KINECT_V2) -> np.ndarray:
    """``(T, J, 3)`` metres, world frame: smooth rigid motion, about 1 m/s at the extremities."""
    yaw = 1.2 * np.sin(2 * np.pi * 0.4 * times)
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.zeros((times.size, 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 2], rotation[:, 1, 1] = c, s, 1.0
    rotation[:, 2, 0], rotation[:, 2, 2] = -s, c
    out = np.einsum("tij,nj->tni", rotation, base_pose(skeleton))
    sway = np.stack([0.5 * np.sin(2 * np.pi * 0.3 * times),
                     0.05 * np.sin(2 * np.pi * 1.1 * times),
                     0.3 * np.cos(2 * np.pi * 0.25 * times)], axis=-1)
    return out + sway[:, None] + np.asarray(shift)


def truth_sequence(n_frames: int = 300, n_persons: int = 1) -> PoseSequence:
    times = np.arange(n_frames) / RATE
    positions = np.stack([motion(times, (2.0 * p, 0.0, 2.0 * p)) for p in range(n_persons)], 1)
    return PoseSequence(times, positions, np.arange(n_persons), KINECT_V2)


def like(truth: PoseSequence, positions: np.ndarray, ids=None, times=None) -> PoseSequence:
    return PoseSequence(truth.timestamps if times is None else times, positions,
                        truth.person_ids if ids is None else ids, truth.skeleton)


# --------------------------------------------------------------------------------------
# Constructed errors


def test_a_constant_1cm_offset_is_10mm_and_1cm2_per_joint_frame():
    truth = truth_sequence()
    result = evaluate(like(truth, truth.positions + (0.01, 0.0, 0.0)), truth)
    joint_frames = 300 * 25
    assert result.joint_frames == joint_frames
    assert result.mpjpe_mm == pytest.approx(10.0, abs=1e-9)
    np.testing.assert_allclose(result.mpjpe_per_joint_mm, 10.0, atol=1e-9)
    np.testing.assert_allclose(result.mpjpe_per_frame_mm, 10.0, atol=1e-9)
    assert result.total_squared_error_m2 == pytest.approx(1e-4 * joint_frames, rel=1e-9)
    assert result.pck_5cm == result.pck_10cm == 1.0
    assert result.coverage == 1.0
    assert result.left_right_error_rate == 0.0
    assert abs(result.lag_ms) < 5.0
    assert result.jitter_m_s2 == pytest.approx(result.jitter_truth_m_s2, rel=1e-6)
    assert result.bone_length_std_median_mm == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(("delay_frames", "expected_ms"), [(3, 100.0), (-3, -100.0)])
def test_a_pure_3_frame_delay_at_30hz_is_a_100ms_lag(delay_frames, expected_ms):
    truth = truth_sequence()
    delayed = motion(truth.timestamps - delay_frames / RATE)[:, None]
    result = evaluate(like(truth, delayed), truth)
    assert result.lag_ms == pytest.approx(expected_ms, abs=5.0)
    assert result.mpjpe_mm > 20.0  # a delay is an error too


def test_a_fractional_delay_is_refined_below_a_frame():
    truth = truth_sequence()
    noise = np.random.default_rng(2).normal(scale=0.005, size=truth.positions.shape)
    delayed = motion(truth.timestamps - 0.045)[:, None] + noise
    assert evaluate(like(truth, delayed), truth).lag_ms == pytest.approx(45.0, abs=5.0)


def test_swapped_left_right_labels_are_all_errors():
    truth = truth_sequence()
    mirrored = truth.positions[:, :, KINECT_V2.mirror]
    result = evaluate(like(truth, mirrored), truth)
    assert result.left_right_error_rate == 1.0
    centre = [j for j, side in enumerate(KINECT_V2.sides) if side == "centre"]
    np.testing.assert_array_equal(result.mpjpe_per_joint_mm[centre], 0.0)


def test_an_identical_estimate_scores_zero_everywhere():
    truth = truth_sequence(n_persons=2)
    result = evaluate(like(truth, truth.positions.copy(), ids=np.array([5, 9])), truth)
    assert result.mpjpe_mm == 0.0
    assert result.total_squared_error_m2 == 0.0
    assert result.lag_ms == 0.0
    assert result.left_right_error_rate == 0.0
    assert result.bone_length_std_median_mm == pytest.approx(0.0, abs=1e-6)
    assert result.bone_length_std_truth_median_mm == pytest.approx(0.0, abs=1e-6)
    assert result.jitter_m_s2 == result.jitter_truth_m_s2 > 0.0
    assert result.coverage == result.pck_5cm == 1.0
    assert result.person_matches == ((0, 5), (1, 9))


def test_noise_shows_as_jitter_above_the_truths():
    """White noise of std s per axis has acceleration std sqrt(6) s / dt² per axis."""
    times = np.arange(3000) / RATE
    still = np.broadcast_to(base_pose(), (times.size, 1, 25, 3))
    truth = PoseSequence(times, still, np.array([0]), KINECT_V2)
    sigma = 0.001
    noisy = still + np.random.default_rng(4).normal(scale=sigma, size=still.shape)
    result = evaluate(like(truth, noisy), truth)
    assert result.jitter_truth_m_s2 == 0.0
    expected = CHI3_MEAN * math.sqrt(6.0) * sigma * RATE**2
    assert result.jitter_m_s2 == pytest.approx(expected, rel=0.03)


def test_a_bone_that_stretches_shows_its_length_std():
    truth = truth_sequence()
    head, neck = KINECT_V2.index("Head"), KINECT_V2.index("Neck")
    estimate = truth.positions.copy()
    along = estimate[:, :, head] - estimate[:, :, neck]
    along /= np.linalg.norm(along, axis=-1, keepdims=True)
    sign = np.where(np.arange(300) % 2 == 0, 1.0, -1.0)[:, None, None]
    estimate[:, :, head] += 0.005 * sign * along  # the head bone is 5 mm longer, then shorter
    result = evaluate(like(truth, estimate), truth)
    bone = result.bone_names.index("Neck-Head")
    assert result.bone_length_std_mm[bone] == pytest.approx(5.0, abs=1e-6)
    others = np.delete(result.bone_length_std_mm, bone)
    np.testing.assert_allclose(others, 0.0, atol=1e-6)
    assert result.bone_length_std_median_mm == pytest.approx(0.0, abs=1e-6)


# --------------------------------------------------------------------------------------
# Coverage, frames, persons, skeletons


def test_coverage_counts_missing_joints_and_frames():
    truth = truth_sequence()
    estimate = truth.positions.copy()
    hand = KINECT_V2.index("HandLeft")
    estimate[:, :, hand] = np.nan  # never estimated
    estimate[10:20] = np.nan  # ten frames lost
    truth_positions = truth.positions.copy()
    truth_positions[:, :, KINECT_V2.index("FootRight")] = np.nan  # the truth lacks a joint
    truth = like(truth, truth_positions)
    result = evaluate(like(truth, estimate), truth)
    truth_joint_frames = 300 * 24
    assert result.truth_joint_frames == truth_joint_frames
    assert result.joint_frames == 290 * 23
    assert result.coverage == pytest.approx(290 * 23 / truth_joint_frames, rel=1e-12)
    assert np.isnan(result.mpjpe_per_joint_mm[hand])
    assert np.isnan(result.mpjpe_per_frame_mm[10:20]).all()
    assert result.mpjpe_per_frame_mm[20] == 0.0
    assert result.matched_frames == 300  # frames are matched; their joints are missing


def test_frames_are_matched_by_time_at_any_rate():
    truth = truth_sequence()
    fast = np.arange(600) / 60.0  # 60 Hz estimate
    result = evaluate(like(truth, motion(fast)[:, None], times=fast), truth)
    assert result.mpjpe_mm == pytest.approx(0.0, abs=1e-9)
    late = truth.timestamps[150:] + 0.004  # starts half way through, 4 ms off
    result = evaluate(like(truth, motion(late)[:, None], times=late), truth)
    assert result.matched_frames == 150
    assert result.coverage == pytest.approx(0.5)
    assert np.isnan(result.mpjpe_per_frame_mm[:150]).all()


def test_persons_are_matched_by_distance_not_by_id_order():
    truth = truth_sequence(n_persons=2)
    ghost = truth.positions[:, :1] + (10.0, 0.0, 0.0)  # an extra person nobody is
    swapped = np.concatenate([truth.positions[:, ::-1], ghost], axis=1)
    estimate = like(truth, swapped, ids=np.array([3, 7, 8]))
    result = evaluate(estimate, truth)
    assert result.mpjpe_mm == 0.0
    assert result.person_matches == ((0, 7), (1, 3))
    # a missing person halves the coverage
    one = evaluate(like(truth, truth.positions[:, 1:], ids=np.array([4])), truth)
    assert one.person_matches == ((1, 4),)
    assert one.coverage == pytest.approx(0.5)
    assert one.mpjpe_mm == 0.0


def test_an_estimate_on_a_subset_of_joints_is_mapped_by_name():
    """A fused CSV lacking SpineBase, Neck, … reads as Kinect v1 names; Head etc. still count."""
    truth = truth_sequence()
    shared = [n for n in KINECT_V1.joint_names if KINECT_V2.has_joint(n)]
    positions = np.full((300, 1, KINECT_V1.n_joints, 3), np.nan)
    positions[:, :, KINECT_V1.indices(shared)] = truth.positions[:, :, KINECT_V2.indices(shared)]
    result = evaluate(PoseSequence(truth.timestamps, positions, [0], KINECT_V1), truth)
    assert result.mpjpe_mm == 0.0
    assert result.coverage == pytest.approx(len(shared) / 25)
    # HipCenter is not a Kinect v2 joint: a mismatch, not a silent zero coverage
    positions[:, :, KINECT_V1.index("HipCenter")] = 0.0
    with pytest.raises(InputError, match="skeleton mismatch.*HipCenter"):
        evaluate(PoseSequence(truth.timestamps, positions, [0], KINECT_V1), truth)


def test_bad_timestamps_are_refused():
    truth = truth_sequence(n_frames=10)
    times = truth.timestamps.copy()
    times[5] = times[4]
    with pytest.raises(InputError, match="estimate's timestamps are not strictly increasing"):
        evaluate(like(truth, truth.positions, times=times), truth)


def test_nothing_estimated_gives_nan_not_an_error():
    truth = truth_sequence(n_frames=30)
    result = evaluate(like(truth, np.full(truth.positions.shape, np.nan)), truth)
    assert result.coverage == 0.0 and result.joint_frames == 0
    assert np.isnan(result.mpjpe_mm) and np.isnan(result.lag_ms)
    assert result.person_matches == ()
    json.dumps(result.to_dict(), allow_nan=False)
    assert "-" in format_table({"nothing": result})


def test_to_dict_is_json_and_names_every_joint():
    truth = truth_sequence(n_frames=60)
    result = evaluate(like(truth, truth.positions + 0.002), truth)
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert list(data["mpjpe_per_joint_mm"]) == list(KINECT_V2.joint_names)
    assert len(data["bone_length_std_mm"]) == 24
    assert len(data["mpjpe_per_frame_mm"]) == 60
    assert data["mpjpe_mm"] == pytest.approx(2.0 * math.sqrt(3.0), rel=1e-9)


def test_the_table_is_fixed_width_and_readable():
    truth = truth_sequence(n_frames=60)
    rows = {
        "fused": evaluate(like(truth, truth.positions + (0.01, 0, 0)), truth),
        "a much longer name": evaluate(like(truth, truth.positions), truth),
    }
    lines = format_table(rows).splitlines()
    assert len(lines) == 4
    assert len({len(line) for line in lines}) == 1
    for heading in ("MPJPE", "PCK@5cm", "PCK@10cm", "jitter", "(truth)", "lag", "bone std",
                    "coverage", "L/R err", "total sq err"):
        assert heading in lines[0]
    assert "m/s²" in lines[1] and "m²" in lines[1]
    assert lines[2].split()[1] == "10.0" and lines[2].split()[2] == "100.0"
    tiny = dataclasses.replace(rows["fused"], lag_ms=-0.004)
    assert "-0.0" not in format_table({"fused": tiny})


# --------------------------------------------------------------------------------------
# Baselines on a small synthetic rig


def look_at(position, target) -> np.ndarray:
    """``world_from_camera`` of a level camera (Kinect convention: +z forward, +y up)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross((0.0, 1.0, 0.0), z)
    x /= np.linalg.norm(x)
    out = np.eye(4)
    out[:3, :3] = np.stack((x, np.cross(z, x), z), axis=1)
    out[:3, 3] = position
    return out


RIG = {
    "A": look_at((1.0, 1.0, 5.0), (1.0, 0.9, 1.0)),
    "B": look_at((5.0, 1.2, 1.0), (1.0, 0.9, 1.0)),
}
NOISE = {"A": 0.010, "B": 0.012}  # per-axis std, metres
OFFSET = {"A": 0.0, "B": 2.5}  # B's clock is 2.5 s behind the world's


def observe(name: str, truth: PoseSequence, rng: np.random.Generator,
            skeleton=KINECT_V2, drop: int | None = None) -> CameraStream:
    """What camera ``name`` of :data:`RIG` reports of ``truth``: noise, states, its own clock."""
    pose = RIG[name]
    world = truth.positions[:, ::-1]  # the camera lists the persons the other way round
    in_camera = (world - pose[:3, 3]) @ pose[:3, :3]
    in_camera = in_camera + rng.normal(scale=NOISE[name], size=in_camera.shape)
    states = rng.choice(np.array([0, 1, 2], np.uint8), p=[0.03, 0.07, 0.9],
                        size=in_camera.shape[:3])
    in_camera[states == 0] = 0.0  # as the Kinect SDK reports a joint it lost
    if skeleton is not KINECT_V2:
        in_camera, states = map_joints(in_camera, states, joint_mapping(KINECT_V2, skeleton))
        states[~np.isfinite(in_camera).all(axis=-1)] = 0
    n_persons = truth.person_ids.size
    ids = np.tile(np.arange(n_persons, dtype=np.int64)[::-1] + 72057594037927936, (300, 1))
    times = truth.timestamps - OFFSET[name]
    keep = np.ones(times.size, bool)
    if drop is not None:
        keep[drop] = False
    return CameraStream(name=name, skeleton=skeleton, timestamps=times[keep],
                        positions=in_camera[keep], states=states[keep], body_ids=ids[keep])


def rig_recording(seed: int = 0, skeleton_b=KINECT_V2) -> Recording:
    truth = truth_sequence(n_persons=2)
    rng = np.random.default_rng(seed)
    cameras = [observe("A", truth, rng), observe("B", truth, rng, skeleton_b, drop=50)]
    calibration = Calibration({n: CameraCalibration(RIG[n], OFFSET[n]) for n in RIG})
    return Recording.from_streams(cameras, calibration=calibration, truth=truth)


def test_each_camera_alone_scores_its_noise_level():
    recording = rig_recording()
    out = baselines(recording)
    assert list(out) == ["A", "B", "best camera (A)", NAIVE_AVERAGE, WEIGHTED_AVERAGE,
                         WINNER_TAKES_ALL]
    truth = recording.truth
    for name in ("A", "B"):
        result = evaluate(out[name], truth)
        assert result.mpjpe_mm == pytest.approx(CHI3_MEAN * NOISE[name] * 1000, rel=0.05)
        assert result.person_matches == ((0, 0), (1, 1))
    # state 0 joints are not estimates; B's time offset was applied and its dropped frame is
    # a hole, not a neighbour repeated
    coverage_a = evaluate(out["A"], truth).coverage
    coverage_b = evaluate(out["B"], truth).coverage
    assert coverage_a == pytest.approx(0.97, abs=0.01)
    assert coverage_b == pytest.approx(0.97 * 299 / 300, abs=0.01)
    assert np.isnan(out["B"].positions[50]).all()
    assert out["best camera (A)"] is out["A"]


def test_the_naive_average_beats_each_camera_when_noise_is_independent():
    recording = rig_recording(seed=1)
    out = baselines(recording)
    truth = recording.truth
    average = evaluate(out[NAIVE_AVERAGE], truth)
    assert average.mpjpe_mm < min(evaluate(out[n], truth).mpjpe_mm for n in "AB")
    assert average.coverage > 0.99  # each camera fills the other's lost joints
    # mostly both cameras track a joint: about the noise of the mean of two
    expected = CHI3_MEAN * math.hypot(NOISE["A"], NOISE["B"]) / 2 * 1000
    assert average.mpjpe_mm == pytest.approx(expected, rel=0.15)


def test_naive_average_prefers_tracked_joints_and_falls_back_to_inferred():
    positions = np.array([[[0.0, 0, 0]] * 4, [[1.0, 0, 0]] * 4])  # (C=2, J=4, 3)
    states = np.array([[2, 1, 2, 0], [0, 1, 1, 0]], np.uint8)
    out = naive_average(positions, states)
    np.testing.assert_array_equal(out[:, 0], [0.0, 0.5, 0.0, np.nan])


def test_nearest_bodies_gives_each_person_one_body():
    anchors = np.array([[[0.0, 0, 0], [2.0, 0, 0]]])  # (K=1, P=2, 3)
    bodies = np.full((1, 3, 2, 3), np.nan)  # (K, B=3, J=2, 3), root joint 0
    bodies[0, 0, 0] = (2.1, 0, 0)
    bodies[0, 1, 0] = (0.05, 0, 0)
    bodies[0, 2, 1] = (1.9, 0, 0)  # no root: placed at its joints' mean
    np.testing.assert_array_equal(nearest_bodies(bodies, anchors, root=0), [[1, 0]])
    far = nearest_bodies(bodies + 5.0, anchors, root=0)
    np.testing.assert_array_equal(far, [[-1, -1]])


def test_a_camera_of_another_skeleton_is_mapped_onto_the_truths():
    recording = rig_recording(skeleton_b=KINECT_V1)
    out = baselines(recording)
    result = evaluate(out["B"], recording.truth)
    assert result.mpjpe_mm == pytest.approx(CHI3_MEAN * NOISE["B"] * 1000, rel=0.05)
    assert result.coverage == pytest.approx(0.97 * 20 / 25, abs=0.02)  # v1 has 20 of the 25


def test_baselines_need_calibration_for_every_camera_and_truth():
    recording = rig_recording()
    del recording.calibration.cameras["B"]
    with pytest.raises(InputError, match="camera 'B' is missing from the calibration"):
        baselines(recording)
    with pytest.raises(InputError, match="no ground truth"):
        baselines(Recording(recording.cameras))
    with pytest.raises(InputError, match="no calibration"):
        baselines(Recording(recording.cameras, truth=recording.truth))
    assert baselines(Recording({}, truth=recording.truth)) == {}


def test_baselines_on_other_ticks():
    recording = rig_recording()
    ticks = recording.truth.timestamps[::2]  # 15 Hz output
    out = baselines(recording, ticks)
    np.testing.assert_array_equal(out["A"].timestamps, ticks)
    assert mpjpe_mm(out["A"], recording.truth) == pytest.approx(
        CHI3_MEAN * NOISE["A"] * 1000, rel=0.07)
    assert align_to_truth(out["A"], recording.truth).frame_index[1] == -1


# --------------------------------------------------------------------------------------
# The eval command end to end


@pytest.fixture
def files(tmp_path):
    recording = rig_recording(seed=2)
    truth = recording.truth
    rec = tmp_path / "rec.skf"
    write_native(recording, rec)
    noise = np.random.default_rng(5).normal(scale=0.005, size=truth.positions.shape)
    estimate = tmp_path / "fused.csv"
    write_fused_csv(estimate, truth.timestamps, truth.positions + noise, truth.person_ids,
                    KINECT_V2.joint_names)
    return tmp_path, rec, estimate, recording


def test_evaluate_files_shows_the_estimate_beside_the_baselines(files):
    folder, rec, estimate, _ = files
    out = folder / "eval.json"
    text = evaluate_files(estimate, rec, json_out=out)
    lines = text.splitlines()
    assert lines[0].startswith("fused.csv against the truth in rec.skf: 300 frames, 2 persons")
    labels = [line.split("  ")[0].strip() for line in lines[3:]]
    assert labels == ["fused.csv", "A", "B", "best camera (A)", NAIVE_AVERAGE,
                      WEIGHTED_AVERAGE, WINNER_TAKES_ALL]
    report = json.loads(out.read_text())
    fused = report["results"]["fused.csv"]
    assert fused["mpjpe_mm"] == pytest.approx(CHI3_MEAN * 5.0, rel=0.05)
    assert fused["coverage"] == 1.0
    assert len(fused["mpjpe_per_joint_mm"]) == 25 and len(fused["mpjpe_per_frame_mm"]) == 300
    assert report["results"]["A"]["mpjpe_mm"] == pytest.approx(CHI3_MEAN * 10.0, rel=0.05)
    assert report["truth"]["skeleton"] == "kinect_v2"


def test_a_native_estimate_reads_like_the_csv(files):
    folder, rec, estimate, _ = files
    native = folder / "fused.skf"
    write(read_file(estimate), native)
    from_csv, from_native = read_estimate(estimate), read_estimate(native)
    np.testing.assert_array_equal(from_csv.positions, from_native.positions)
    np.testing.assert_array_equal(from_native.person_ids, [0, 1])
    text = evaluate_files(native, rec)
    assert "fused.skf" in text and NAIVE_AVERAGE in text


def test_a_recording_without_cameras_has_no_baselines(files):
    folder, _, estimate, recording = files
    bare = folder / "truth-only.skf"
    write_native(Recording({}, truth=recording.truth), bare)
    lines = evaluate_files(estimate, bare).splitlines()
    assert "no baselines" in lines[0]
    assert len(lines) == 4


def test_evaluate_files_names_the_bad_file(files):
    folder, rec, estimate, recording = files
    cameras_csv = folder / "cameras.csv"
    write_camera_csv(recording.streams(), cameras_csv)
    with pytest.raises(InputError, match=r"cameras\.csv: no ground truth"):
        evaluate_files(estimate, cameras_csv)
    with pytest.raises(InputError, match=r"cameras\.csv: per-camera observations"):
        evaluate_files(cameras_csv, rec)
    v1 = folder / "v1.csv"
    write_fused_csv(v1, recording.truth.timestamps, recording.truth.positions[:, :, :20],
                    recording.truth.person_ids, KINECT_V1.joint_names)
    with pytest.raises(InputError, match=r"v1\.csv: skeleton mismatch"):
        evaluate_files(v1, rec)
    del recording.calibration.cameras["A"]
    partial = folder / "partial.skf"
    write_native(recording, partial)
    with pytest.raises(InputError, match=r"partial\.skf: camera 'A' is missing"):
        evaluate_files(estimate, partial)
    with pytest.raises(InputError, match="cannot read"):
        evaluate_files(folder / "absent.csv", rec)
