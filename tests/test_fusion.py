"""Fusion: online equals offline, accuracy against ground truth, labels, gating, bones."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import azure_pair, best_camera_mpjpe, cameras_in_world, limb_spread
from skelfuse.errors import InputError
from skelfuse.evaluation.baselines import baselines
from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.config_file import defaults_toml, load_config
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.model.calibration import Calibration, CameraCalibration
from skelfuse.model.recording import PoseSequence, Recording
from skelfuse.model.skeletons import KINECT_V2
from skelfuse.sim.camera import simulate_camera
from skelfuse.sim.procedural import animate_skeleton
from skelfuse.sim.rigs import make_rig
from skelfuse.sim.sensors import get_sensor
from skelfuse.sim.simulate import simulate


@pytest.fixture(scope="module")
def front3():
    return simulate("cmu_131_01", "front-3", "kinect2", 3).recording


@pytest.fixture(scope="module")
def thesis90():
    return simulate("cmu_131_01", "thesis-90", "kinect2", 3).recording


def _world_times(recording: Recording, stream) -> np.ndarray:
    return stream.timestamps + recording.calibration.camera(stream.name).time_offset


def _truth_at(recording: Recording, times: np.ndarray) -> np.ndarray:
    from skelfuse.sync.match import match_frames

    index = match_frames(recording.truth.timestamps, times)
    out = recording.truth.positions[np.clip(index, 0, None), 0]
    out[index < 0] = np.nan
    return out




def test_fusion_beats_the_best_camera_and_every_naive_combination(front3):
    """Three cameras: fused MPJPE at most 0.7 x the best camera's, below the averages."""
    truth = front3.truth
    fused = evaluate(fuse_recording(front3), truth)
    rows = {k: evaluate(v, truth) for k, v in baselines(front3).items()}
    best = next(r for k, r in rows.items() if k.startswith("best camera"))
    assert fused.mpjpe_mm <= 0.7 * best.mpjpe_mm
    for name in ("naive average", "confidence-weighted average", "winner-takes-all"):
        assert fused.mpjpe_mm < rows[name].mpjpe_mm, name
    assert fused.lag_ms <= 33.4  # at most one frame behind
    assert fused.left_right_error_rate == 0.0
    # every joint-frame some camera sees is estimated
    assert fused.coverage >= 0.99 * rows["naive average"].coverage


def test_two_cameras_and_the_thesis_finding_on_its_90_degree_layout(thesis90):
    """Thesis fig. 4.3: extended best camera beats the best single camera; the default
    beats both, and is at most 0.8 x the best camera with two cameras."""
    truth = thesis90.truth
    best = best_camera_mpjpe(thesis90)
    extended = evaluate(fuse_recording(
        thesis90, config=FusionConfig().with_changes(rule={"rule": "extended-best-camera"})),
        truth)
    default = evaluate(fuse_recording(thesis90), truth)
    assert extended.mpjpe_mm < best
    assert default.mpjpe_mm < extended.mpjpe_mm
    assert default.mpjpe_mm <= 0.8 * best


def _turning_recording(seconds: float = 8.0, seed: int = 0) -> Recording:
    """A person turning a full circle on the spot, seen by four cameras around them."""
    sensor = get_sensor("kinect2")
    times = np.arange(int(30 * seconds)) / 30.0
    turn = 2 * np.pi / seconds
    truth = animate_skeleton(KINECT_V2, times, turn_rate=turn)[:, None]
    yaw = turn * times
    facing = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=-1)[:, None]
    streams, cameras = [], {}
    for k, (name, pose) in enumerate(make_rig("around-4").items()):
        stream, _, offset = simulate_camera(name, pose, truth, facing, times, sensor,
                                            np.random.default_rng([seed, k]))
        streams.append(stream)
        cameras[name] = CameraCalibration(pose, offset)
    return Recording.from_streams(streams, calibration=Calibration(cameras),
                                  truth=PoseSequence(times, truth, np.array([0]), KINECT_V2))


def test_four_cameras_around_a_full_turn_keep_left_and_right_after_the_first_second():
    recording = _turning_recording()
    fused = fuse_recording(recording)
    late = fused.timestamps >= 1.0
    tail = PoseSequence(fused.timestamps[late], fused.positions[late], fused.person_ids,
                        fused.skeleton)
    result = evaluate(tail, recording.truth)
    assert result.left_right_error_rate == 0.0
    # each camera sees the back for a good part of the turn
    assert all(s.metadata["back_view_share"] > 0.3 for s in recording.streams())


def test_a_manual_mirror_flag_swaps_a_camera_before_anything_else(thesis90):
    config = FusionConfig().with_changes(labels={"auto": False, "mirror": ("cam1",)})
    mirrored = evaluate(fuse_recording(thesis90, config=config), thesis90.truth)
    plain = evaluate(fuse_recording(thesis90, config=FusionConfig().with_changes(
        labels={"auto": False})), thesis90.truth)
    # cam1 sees the front: swapping it by hand mislabels the fused skeleton
    assert mirrored.left_right_error_rate > 0.1 > plain.left_right_error_rate
    assert mirrored.mpjpe_mm > plain.mpjpe_mm
    with pytest.raises(InputError, match="--mirror names camera 'nope'"):
        fuse_recording(thesis90, config=FusionConfig().with_changes(
            labels={"mirror": ("nope",)}))


def test_bone_constraints_never_hurt_and_hold_a_lost_hand_to_its_arm(front3):
    truth = front3.truth
    on = evaluate(fuse_recording(front3), truth)
    off = evaluate(fuse_recording(front3, config=FusionConfig().with_changes(
        constraints={"enabled": False})), truth)
    assert on.mpjpe_mm <= off.mpjpe_mm * 1.01
    assert on.bone_length_std_median_mm < off.bone_length_std_median_mm
    # hide the right hand from every camera for 0.3 s: predicted, it must stay near the arm
    hand = KINECT_V2.index("HandRight")
    wrist = KINECT_V2.index("WristRight")
    hidden = Recording.from_streams([s.renamed(s.name) for s in front3.streams()],
                                    calibration=front3.calibration, truth=truth)
    for stream in hidden.streams():
        stream.positions = stream.positions.copy()
        stream.states = stream.states.copy()
        world = _world_times(front3, stream)
        gap = (world > 4.0) & (world < 4.3)
        stream.states[gap, :, hand] = 0
        stream.positions[gap, :, hand] = np.nan
    drift = {}
    for label, enabled in (("on", True), ("off", False)):
        # let the filter predict the hand through the whole gap
        fused = fuse_recording(hidden, config=FusionConfig().with_changes(
            constraints={"enabled": enabled}, filter={"max_uncertainty": 1.0}))
        during = (fused.timestamps > 4.05) & (fused.timestamps < 4.3)
        length = np.linalg.norm(fused.positions[during, 0, hand]
                                - fused.positions[during, 0, wrist], axis=-1)
        drift[label] = np.nanmax(np.abs(length - np.nanmedian(length[:2])))
    assert drift["on"] <= drift["off"]


def test_gating_rejects_a_spike_and_a_lost_joint_reacquires(front3):
    spiked = Recording.from_streams([s.renamed(s.name) for s in front3.streams()],
                                    calibration=front3.calibration, truth=front3.truth)
    head = KINECT_V2.index("Head")
    # one camera's tracker glitches: a 0.5 m spike for 2 frames that still claims "tracked"
    stream = spiked.cameras["cam2"]
    stream.positions = stream.positions.copy()
    stream.states = stream.states.copy()
    world = _world_times(front3, stream)
    spike = (world > 3.0) & (world < 3.07)
    stream.positions[spike, :, head, 0] += 0.5
    stream.states[spike, :, head] = 2
    gated = fuse_recording(spiked)
    during = (gated.timestamps > 3.0) & (gated.timestamps < 3.07)
    truth_head = _truth_at(front3, gated.timestamps)[:, head]
    error = np.linalg.norm(gated.positions[during, 0, head] - truth_head[during], axis=-1)
    assert error.max() < 0.15
    # the whole person jumps 0.4 m (say, every camera's clock slipped): all reports are
    # rejected at first, then accepted after force_after frames, and the estimate follows
    moved = Recording.from_streams([s.renamed(s.name) for s in front3.streams()],
                                   calibration=front3.calibration, truth=front3.truth)
    jump = np.array([0.4, 0.0, 0.0])
    for stream in moved.streams():
        rotation = front3.calibration.camera(stream.name).world_from_camera[:3, :3]
        stream.positions = stream.positions.copy()
        stream.positions[_world_times(front3, stream) > 3.0] += jump @ rotation
    fused = fuse_recording(moved)
    truth_head = _truth_at(front3, fused.timestamps)[:, head]
    later = fused.timestamps > 3.5
    offset = fused.positions[later, 0, head, 0] - truth_head[later, 0]
    assert np.nanmedian(offset) == pytest.approx(0.4, abs=0.08)


@pytest.mark.parametrize("lengths", ["running", "recording"])
def test_offline_smoothing_is_smoother_and_no_less_accurate(front3, lengths):
    """The RTS smoother is steadier than the filter with its one-frame lag. With bone
    lengths learned as they come it is also more accurate; with the whole recording's
    lengths (which the filtered estimates get too) as accurate, within half a millimetre."""
    truth = front3.truth
    config = FusionConfig().with_changes(constraints={"lengths": lengths})
    filtered = evaluate(fuse_recording(front3, config=config), truth)
    smoothed = evaluate(fuse_recording(front3, config=config.with_changes(
        filter={"smooth": True})), truth)
    if lengths == "running":
        assert smoothed.mpjpe_mm < filtered.mpjpe_mm
    else:
        assert smoothed.mpjpe_mm < filtered.mpjpe_mm + 0.5
    assert smoothed.jitter_m_s2 < filtered.jitter_m_s2


@pytest.mark.parametrize("rule", ["covariance", "sequential", "average", "weighted-average",
                                  "best-camera", "extended-best-camera"])
@pytest.mark.parametrize("motion", ["constant-velocity", "zero-velocity"])
def test_every_rule_and_motion_model_beats_thebest_camera_mpjpe(front3, rule, motion):
    config = FusionConfig().with_changes(rule={"rule": rule}, filter={"motion": motion})
    fused = evaluate(fuse_recording(front3, config=config), front3.truth)
    assert fused.mpjpe_mm < best_camera_mpjpe(front3)


def test_a_camera_missing_from_the_calibration_is_named(front3):
    partial = Calibration({"cam1": front3.calibration.camera("cam1")})
    with pytest.raises(InputError, match="camera 'cam2' is missing from the calibration"):
        fuse_recording(front3, partial)


def test_two_people_get_two_stable_ids():
    recording = simulate("cmu_131_01", "front-3", "kinect2", 0, people=2).recording
    fused = fuse_recording(recording)
    assert fused.person_ids.size == 2
    result = evaluate(fused, recording.truth)
    assert result.mpjpe_mm < best_camera_mpjpe(recording)


def test_config_round_trips_through_toml_and_refuses_unknown_keys(tmp_path):
    path = tmp_path / "fusion.toml"
    path.write_text(defaults_toml())
    assert load_config(path) == FusionConfig()
    path.write_text('[rule]\nrule = "average"\n[filter]\nprocess_noise = 2.0\n'
                    "group_process_noise = { hand = 50.0 }\n")
    config = load_config(path)
    assert config.rule.rule == "average" and config.filter.process_noise == 2.0
    assert config.filter.group_process_noise["hand"] == 50.0
    assert config.filter.group_process_noise["torso"] == 2.0
    path.write_text("[filter]\nsmoothness = 3\n")
    with pytest.raises(InputError, match="unknown key filter.smoothness"):
        load_config(path)
    path.write_text('[rule]\nrule = "magic"\n')
    with pytest.raises(InputError, match="rule.rule is 'magic'; expected one of covariance"):
        load_config(path)


def test_the_two_azure_kinects_fuse_into_a_steadier_skeleton():
    """Real data: the fused skeleton's jitter and bone-length spread are each at most 0.6 x
    those of the better of the two real Azure Kinects (a plain average reaches about 0.8 x
    in jitter and makes the bones less steady)."""
    from skelfuse.calibrate import kabsch_calibration

    for session in ("01", "02"):
        recording = azure_pair(session)
        calibration = kabsch_calibration(recording)
        fused = fuse_recording(recording, calibration).positions[:, 0]
        skeleton = recording.streams()[0].skeleton
        cameras = cameras_in_world(recording, calibration)
        jitter = [_jitter(p) for p in cameras]
        spread = [limb_spread(p, skeleton) for p in cameras]
        assert _jitter(fused) <= 0.6 * min(jitter)
        assert limb_spread(fused, skeleton) <= 0.6 * min(spread)


def _jitter(positions: np.ndarray) -> float:
    second = positions[2:] - 2 * positions[1:-1] + positions[:-2]
    return float(np.nanmedian(np.linalg.norm(second, axis=-1)))


def test_a_body_that_started_a_person_of_its_own_is_folded_into_the_person(front3):
    """cam3's first reports of the walker are a metre off (beyond the association gate), so
    its body starts a second person; once its reports are right again, the two estimates
    coincide and no camera tells them apart: they are one person followed twice, and the
    newer is folded into the older instead of living on beside it."""
    streams = [s.renamed(s.name) for s in front3.streams()]
    late = streams[2]
    late.positions, late.states = late.positions.copy(), late.states.copy()
    late.states[:30] = 0  # cam3 joins late ...
    late.positions[30:36, ..., 0] += 1.0  # ... with six frames a metre off
    recording = Recording.from_streams(streams, calibration=front3.calibration,
                                       truth=front3.truth)
    fused = fuse_recording(recording)
    present = np.isfinite(fused.positions).any(axis=(2, 3))  # (frames, people)
    assert present.sum(axis=1).max() == 2  # the second person did start ...
    settled = fused.timestamps > fused.timestamps[0] + 2.0
    assert np.all(present[settled].sum(axis=1) == 1)  # ... and is gone within a second
    assert present[settled, 0].all()  # the first person (the older id) goes on
    assert evaluate(fused, front3.truth).mpjpe_mm < best_camera_mpjpe(front3)
