"""The fusion kernel's per-joint stages one by one, each against its written-out model:
Kalman predict and update (thesis §2.4.2, §2.6.1), each camera's report and its noise, the
reports a rule counts and the combination rules (§3.2.5), gating, bone constraints and their
learned lengths, per-camera offsets, facing from the labels, and impossible joints. The
whole tick loop is held by the fusion tests; these show each stage does what its docstring
says, so a change to one is caught where it is made."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.kernel import (
    bones,
    combine,
    facing,
    gate,
    glitches,
    kalman,
    offsets,
    reports,
)
from skelfuse.fusion.state import kernel_params

RNG = np.random.default_rng(12)


def _spd(n: int, scale: float) -> np.ndarray:
    """A random symmetric positive definite ``(n, n)`` matrix, eigenvalues about ``scale``."""
    a = RNG.normal(size=(n, n))
    return scale * (a @ a.T / n + np.eye(n))


def _work():
    return np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((6, 3))


# --- Kalman filter -------------------------------------------------------------------------

def test_predict_is_the_constant_velocity_model_with_white_noise_acceleration():
    x = np.array([0.1, 1.0, 2.0, 0.5, -1.0, 0.25])
    p = _spd(6, 0.01)
    dt, q = 1 / 30, 2.0
    f = np.eye(6)
    f[:3, 3:] = dt * np.eye(3)
    noise = q * np.kron(np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), np.eye(3))
    want_x, want_p = f @ x, f @ p @ f.T + noise
    kalman.predict(x, p, dt, q, False)
    np.testing.assert_allclose(x, want_x, rtol=1e-14)
    np.testing.assert_allclose(p, want_p, rtol=1e-12, atol=1e-16)


def test_zero_velocity_prediction_keeps_the_position_and_only_grows_its_variance():
    x = np.array([0.1, 1.0, 2.0, 0.5, -1.0, 0.25])
    p = _spd(6, 0.01)
    want = p.copy()
    want[[0, 1, 2], [0, 1, 2]] += 2.0 * 0.1
    kalman.predict(x, p, 0.1, 2.0, True)
    np.testing.assert_array_equal(x, [0.1, 1.0, 2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(p, want, rtol=1e-14)


def test_update_is_the_kalman_update_for_a_position_measurement():
    x = RNG.normal(size=6)
    p, r = _spd(6, 0.02), _spd(3, 0.005)
    z = x[:3] + RNG.normal(scale=0.05, size=3)
    h = np.hstack([np.eye(3), np.zeros((3, 3))])
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    want_x, want_p = x + gain @ (z - h @ x), p - gain @ h @ p
    kalman.update(x, p, z, r, *_work())
    np.testing.assert_allclose(x, want_x, rtol=1e-12)
    np.testing.assert_allclose(p, want_p, rtol=1e-10, atol=1e-15)
    np.testing.assert_array_equal(p, p.T)  # kept exactly symmetric


def test_an_update_with_a_singular_innovation_covariance_changes_nothing():
    x, p = np.zeros(6), np.zeros((6, 6))
    kalman.update(x, p, np.ones(3), np.zeros((3, 3)), *_work())
    assert not x.any() and not p.any()


def test_mahalanobis_distance_of_a_camera_report():
    x, p = RNG.normal(size=6), _spd(6, 0.02)
    z = RNG.normal(size=(3, 3))
    r = np.stack([_spd(3, 0.01) for _ in range(3)])
    work3, inv3, _ = _work()
    for c in range(3):
        d = z[c] - x[:3]
        want = d @ np.linalg.inv(p[:3, :3] + r[c]) @ d
        assert kalman.mahalanobis2(x, p, z, r, c, work3, inv3) == pytest.approx(want, rel=1e-11)
    singular = np.zeros((1, 3, 3))
    assert kalman.mahalanobis2(x, np.zeros((6, 6)), z, singular, 0, work3, inv3) == 1e300


def test_inverse3_inverts_and_refuses_a_singular_matrix():
    a, out = _spd(3, 1.0), np.zeros((3, 3))
    assert kalman.inverse3(a, out)
    np.testing.assert_allclose(out @ a, np.eye(3), atol=1e-12)
    assert not kalman.inverse3(np.ones((3, 3)), out)


# --- combining the reports by the rule -----------------------------------------------------

def _reports(cameras: int):
    z_cam = RNG.normal(size=(cameras, 3))
    z_raw = z_cam + 0.01
    r_cam = np.stack([_spd(3, 0.001 * (c + 1)) for c in range(cameras)])
    outputs = np.zeros(3), np.zeros(3), np.zeros((3, 3))
    scratch = np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3))
    return z_cam, z_raw, r_cam, outputs, scratch


def _combine(rule: str, keep, best_cam=0, **weights):
    params = kernel_params(FusionConfig().with_changes(rule={"rule": rule, **weights}))
    z_cam, z_raw, r_cam, (z, raw_z, r), scratch = _reports(keep.size)
    ok = combine.combine(best_cam, params, keep, z_cam, z_raw, r_cam, z, raw_z, r, *scratch)
    return ok, (z, raw_z, r), (z_cam, z_raw, r_cam)


def test_the_covariance_rule_weighs_each_kept_report_by_its_inverse_covariance():
    keep = np.array([True, False, True, True])
    ok, (z, raw_z, r), (z_cam, z_raw, r_cam) = _combine("covariance", keep)
    kept = np.flatnonzero(keep)
    want_r = np.linalg.inv(sum(np.linalg.inv(r_cam[c]) for c in kept))
    want_z = want_r @ sum(np.linalg.inv(r_cam[c]) @ z_cam[c] for c in kept)
    want_raw = want_r @ sum(np.linalg.inv(r_cam[c]) @ z_raw[c] for c in kept)
    assert ok
    np.testing.assert_allclose(z, want_z, rtol=1e-10)
    np.testing.assert_allclose(r, want_r, rtol=1e-10)
    np.testing.assert_allclose(raw_z, want_raw, rtol=1e-10)


def test_the_average_rule_is_the_plain_mean_of_the_kept_reports():
    keep = np.array([True, True, False])
    ok, (z, raw_z, r), (z_cam, z_raw, r_cam) = _combine("average", keep)
    assert ok
    np.testing.assert_allclose(z, z_cam[:2].mean(axis=0), rtol=1e-14)
    np.testing.assert_allclose(raw_z, z_raw[:2].mean(axis=0), rtol=1e-14)
    np.testing.assert_allclose(r, r_cam[:2].sum(axis=0) / 4, rtol=1e-14)  # of a mean of two


def test_the_weighted_average_gives_the_best_camera_its_weight():
    keep = np.ones(3, bool)
    ok, (z, _, _), (z_cam, _, _) = _combine("weighted-average", keep, best_cam=2,
                                             best_weight=0.8, other_weight=0.2)
    assert ok
    np.testing.assert_allclose(z, (0.2 * z_cam[0] + 0.2 * z_cam[1] + 0.8 * z_cam[2]) / 1.2,
                               rtol=1e-14)
    ok, _, _ = _combine("weighted-average", np.array([True, True, False]), best_cam=2,
                        best_weight=0.8, other_weight=0.0)
    assert not ok  # only zero weights kept: no measurement, never a division by zero


# --- gating --------------------------------------------------------------------------------

def _gate(offsets_m, hard: float, soft: float, force_after: int = 3, reject=None):
    """Gate one tracked report per camera at the given distances (m, along x) from a
    prediction at the origin with 1 cm² position variance and 1 cm² report noise;
    ``reject`` ``(1,)`` carries the joint's frames of rejection from call to call."""
    cameras = len(offsets_m)
    config = FusionConfig().with_changes(outliers={"soft_gate": soft, "relative": False,
                                                   "force_after": force_after})
    params = kernel_params(config)
    x, pc = np.zeros(6), np.eye(6) * 1e-4
    z_cam = np.zeros((cameras, 3))
    z_cam[:, 0] = offsets_m
    r_cam = np.stack([np.eye(3) * 1e-4] * cameras)
    used = np.ones(cameras, bool)
    states = np.full((cameras, 1, 1), 2, np.uint8)
    body_of = np.zeros(cameras, np.int64)
    keep, source = np.zeros(cameras, bool), np.zeros(cameras, np.int64)
    d2 = np.zeros(cameras)
    reject = np.zeros(1, np.int64) if reject is None else reject
    work3, inv3, _ = _work()
    result = gate.gate_reports(x, pc, True, reject, 0, states, body_of, hard, params, True,
                               True, used, keep, source, z_cam, r_cam, d2, work3, inv3)
    return result, keep, r_cam, d2, reject


def test_a_report_past_the_hard_gate_is_rejected_and_one_past_the_soft_gate_trusted_less():
    # innovation variance 2 cm²: 1 cm off is d² = 0.5, 5 cm is 12.5, 30 cm is 450
    (measure, restart, tracked), keep, r_cam, d2, _ = _gate([0.01, 0.05, 0.3], 100.0, 4.0)
    np.testing.assert_allclose(d2, [0.5, 12.5, 450.0], rtol=1e-10)
    assert measure and tracked and not restart
    np.testing.assert_array_equal(keep, [True, True, False])
    np.testing.assert_allclose(r_cam[0], np.eye(3) * 1e-4)  # inside the soft gate: as is
    np.testing.assert_allclose(r_cam[1], np.eye(3) * 1e-4 * 12.5 / 4.0, rtol=1e-10)


def test_a_joint_whose_reports_all_fail_waits_then_restarts_from_them():
    reject = np.zeros(1, np.int64)
    for frame in range(1, 3):  # two frames of nothing but far reports: not measured
        (measure, restart, _), keep, _, _, _ = _gate([0.5, 0.6], 9.0, 4.0, 3, reject)
        assert not measure and not restart and not keep.any() and reject[0] == frame
    (measure, restart, _), keep, _, _, _ = _gate([0.5, 0.6], 9.0, 4.0, 3, reject)
    assert measure and restart and keep.all()  # the third: it starts afresh from them
    assert reject[0] == 0
    (measure, _, _), _, _, _, _ = _gate([0.01], 9.0, 4.0, 3, reject)
    assert measure and reject[0] == 0


# --- bone lengths --------------------------------------------------------------------------

def test_a_stretched_bone_is_brought_inside_its_tolerance_and_the_uncertain_end_moves():
    positions = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    covariance = np.zeros((2, 6, 6))
    covariance[0, :3, :3] = np.eye(3) * 1e-4  # a well-seen parent
    covariance[1, :3, :3] = np.eye(3) * 3e-4  # a less certain child: it moves 3/4 of it
    links = np.array([[0, 1]], np.int64)
    bones.constrain_bones(positions, covariance, np.ones(2, bool), np.array([0.4]),
                          np.array([9.0]), links, 0.05, 0.0, 1)
    length = np.linalg.norm(positions[1] - positions[0])
    assert length == pytest.approx(0.42, abs=1e-12)
    assert positions[0, 0] == pytest.approx(0.045, abs=1e-12)  # 1/4 of the 0.18 m
    assert positions[1, 0] == pytest.approx(0.465, abs=1e-12)
    before = positions.copy()
    bones.constrain_bones(positions, covariance, np.array([True, False]), np.array([0.3]),
                          np.array([9.0]), links, 0.05, 1.0, 2)
    np.testing.assert_array_equal(positions, before)  # an end not estimated: left alone


def test_a_bone_not_yet_learned_is_held_only_to_its_bound():
    """Before its length is learned, a bone no body could have (a foot 0.55 m from its
    ankle) is brought to its bound, the uncertain end moving; one inside the bound, however
    far from typical, is left as it is."""
    covariance = np.zeros((2, 6, 6))
    covariance[0, :3, :3] = np.eye(3) * 1e-4  # the tracked ankle
    covariance[1, :3, :3] = np.eye(3) * 9e-4  # the guessed foot: it moves 9/10 of it
    links = np.array([[0, 1]], np.int64)
    positions = np.array([[0.0, 0.1, 0.0], [0.55, 0.1, 0.0]])
    bones.constrain_bones(positions, covariance, np.ones(2, bool), np.array([0.0]),
                          np.array([0.25]), links, 0.05, 0.8, 3)
    assert np.linalg.norm(positions[1] - positions[0]) == pytest.approx(0.25, abs=1e-12)
    assert positions[0, 0] == pytest.approx(0.03, abs=1e-12)  # 1/10 of the 0.3 m
    inside = np.array([[0.0, 0.1, 0.0], [0.2, 0.1, 0.0]])
    before = inside.copy()
    bones.constrain_bones(inside, covariance, np.ones(2, bool), np.array([0.0]),
                          np.array([0.25]), links, 0.05, 0.8, 3)
    np.testing.assert_array_equal(inside, before)  # no pull towards any length


def test_the_bounds_on_unlearned_bones_are_generous_for_every_skeleton():
    """Twice a typical adult's bone plus 5 cm: room for a tall person, a child's short
    bones and each tracker's placement of the joints (the Azure Kinect's 32, Kinect v1's)."""
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.fusion.lengths import unlearned_bounds
    from skelfuse.model.skeletons import get_skeleton

    for name in ("kinect_v1", "kinect_v2", "azure_kinect"):
        skeleton = get_skeleton(name)
        bound = unlearned_bounds(skeleton, FusionConfig().constraints)
        assert bound.shape == (skeleton.bones.shape[0],)
        assert np.all(bound >= 2.0 * skeleton.bone_lengths + 0.05 - 1e-12), name
        assert np.all(bound <= 1.3), name  # still well short of a wrong body part


def test_learned_bone_lengths_are_the_median_of_the_tracked_frames():
    links = np.array([[0, 1]], np.int64)
    hist, count = np.zeros((1, bones.BINS)), np.zeros(1, np.int64)
    median_bin, below = np.zeros(1, np.int64), np.zeros(1)
    learned = np.zeros(1)
    lengths = 0.35 + RNG.normal(scale=0.01, size=301)
    lengths[::10] = 0.9  # a tenth of the frames are glitches: the median ignores them
    for frame, length in enumerate(lengths):
        measured = np.array([[0.0, 1.0, 2.0], [0.0, 1.0 - length, 2.0]])
        tracked = np.array([True, frame % 7 != 3])  # sometimes the end is not tracked
        bones.learn_bone_lengths(hist, count, median_bin, below, learned, measured, tracked,
                                 links, frame, 20, 30)
    seen = lengths[np.arange(lengths.size) % 7 != 3]
    assert count[0] == seen.size
    assert learned[0] == pytest.approx(np.median(seen), abs=bones.BIN)


# --- per-camera offsets --------------------------------------------------------------------

def test_a_camera_that_reads_a_joint_off_by_a_steady_amount_learns_that_offset():
    offset = np.zeros((3, 3))
    consensus = np.array([0.0, 1.0, 2.0])
    zraw = consensus + np.array([[0.02, 0.0, 0.0], [-0.01, 0.0, 0.0], [0.5, 0.0, 0.0]])
    teach = np.array([True, True, False])
    for _ in range(200):
        offsets.follow_offsets(offset, teach, zraw, consensus, False, 0.05, 0.1)
    np.testing.assert_allclose(offset[:2], zraw[:2] - consensus, atol=1e-6)
    assert not offset[2].any()  # not teaching: fades (from zero, stays zero)
    spike = consensus + np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    offset[:] = 0.0
    offsets.follow_offsets(offset, teach, spike, consensus, False, 1.0, 0.1)
    assert offset[0, 0] == pytest.approx(0.1)  # clipped to the limit
    offsets.follow_offsets(offset, teach, spike, consensus, True, 0.5, 0.1)
    assert not offset.any()  # a restart forgets


# --- facing and impossible joints ----------------------------------------------------------

PAIRS4 = np.arange(10, dtype=np.int64)  # hips, shoulders, ankles, feet, knees at 0..9


def test_the_labels_give_the_facing_up_cross_right_minus_left():
    x = np.zeros((10, 6))
    x[0, 0], x[1, 0], x[2, 0], x[3, 0] = -0.15, 0.15, -0.2, 0.2  # left at -x, right at +x
    fx, fz, ok = facing.label_facing(x, PAIRS4)
    assert ok and (fx, fz) == pytest.approx((0.0, -1.0))
    x[[0, 1, 2, 3]] = x[[1, 0, 3, 2]]  # mirrored labels: the other way
    fx, fz, ok = facing.label_facing(x, PAIRS4)
    assert ok and (fx, fz) == pytest.approx((0.0, 1.0))
    assert not facing.label_facing(np.zeros((10, 6)), PAIRS4)[2]  # no width: no facing


def test_a_joint_beyond_a_body_s_reach_from_its_torso_is_far_and_others_are_not():
    positions = RNG.normal(scale=0.1, size=(2, 6, 3))
    positions[0, 5] = [3.0, 0.0, 0.0]  # a glitched hand
    positions[1, 4] = np.nan  # a seen joint that is not a number
    seen = np.ones((2, 6), bool)
    seen[1, 5] = False
    positions[1, 5] = [9.0, 9.0, 9.0]  # unseen: never flagged
    core = np.array([True, True, True, False, False, False])
    out = np.zeros((2, 6), bool)
    glitches.far_joints(positions, seen, core, 1.2, out)
    want = np.zeros((2, 6), bool)
    want[0, 5] = want[1, 4] = True
    np.testing.assert_array_equal(out, want)


# --- each camera's report, and the reports a rule counts -------------------------------------

def _camera_reports(flags=None, facing=(0.0, 0.0, False), states=None):
    """Joint 1 of one person seen by two cameras at (0, 0, 0) and (4, 0, 0), the person at
    (2, 0, 3); joint 1's mirror image is joint 2 (pair 0), the root is joint 0."""
    config = FusionConfig().with_changes(observation={"angle_gain": 1.0, "ray_factor": 3.0})
    params = kernel_params(config)
    cameras = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    positions = np.zeros((2, 1, 3, 3))
    positions[:, 0, 0] = [2.0, 0.0, 3.0]
    positions[:, 0, 1] = [2.1, 0.0, 3.0]
    positions[:, 0, 2] = [1.9, 0.0, 3.0]
    states = np.full((2, 1, 3), 2, np.uint8) if states is None else states
    sigmas = np.full((2, 1, 3), 0.01)
    offset = np.zeros((2, 3, 3))
    offset[0, 1] = [0.01, 0.0, 0.0]  # camera 0 reads joint 1 a centimetre off
    x = np.zeros((3, 6))
    x[0, :3] = [2.0, 0.0, 3.0]
    flags = np.zeros((2, 1), bool) if flags is None else flags
    used, tracked = np.zeros(2, bool), np.zeros(2, bool)
    source = np.zeros(2, np.int64)
    z_raw, z_cam, r_cam = np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3, 3))
    any_tracked = reports.camera_reports(1, 0, 2, 0, states, positions, sigmas, cameras,
                                         np.zeros(2, np.int64), flags, offset, x, params,
                                         facing, used, source, tracked, z_raw, z_cam, r_cam)
    return any_tracked, used, source, tracked, z_raw, z_cam, r_cam, positions, cameras


def test_a_camera_s_report_has_its_offset_taken_out_and_its_noise_long_along_the_ray():
    any_tracked, used, source, tracked, z_raw, z_cam, r_cam, positions, cameras = \
        _camera_reports()
    assert any_tracked and used.all() and tracked.all() and (source == 1).all()
    np.testing.assert_array_equal(z_raw, positions[:, 0, 1])
    np.testing.assert_allclose(z_cam[0], z_raw[0] - [0.01, 0.0, 0.0])
    np.testing.assert_array_equal(z_cam[1], z_raw[1])
    for c in range(2):
        ray = (z_raw[c] - cameras[c]) / np.linalg.norm(z_raw[c] - cameras[c])
        values, vectors = np.linalg.eigh(r_cam[c])
        np.testing.assert_allclose(values, [1e-4, 1e-4, 9e-4], rtol=1e-9)  # σ, σ, 3σ
        assert abs(vectors[:, 2] @ ray) == pytest.approx(1.0, abs=1e-9)


def test_a_swapped_pair_reports_the_mirror_joint_and_a_camera_behind_is_trusted_less():
    flags = np.array([[True], [False]])
    _, _, source, _, z_raw, _, _, positions, _ = _camera_reports(flags=flags)
    assert list(source) == [2, 1]
    np.testing.assert_array_equal(z_raw[0], positions[0, 0, 2])
    # facing camera 0 (at the origin, towards -x -z from the person): camera 1 sees more of
    # the back, so its σ across the ray grows by angle_gain · (1 - cosine) / 2
    to_0 = np.array([-2.0, -3.0]) / np.hypot(2.0, 3.0)
    *_, r_cam, _, _ = _camera_reports(facing=(to_0[0], to_0[1], True))
    across = [np.linalg.eigvalsh(r_cam[c])[0] for c in range(2)]
    to_1 = np.array([2.0, -3.0]) / np.hypot(2.0, 3.0)
    grow = [1.0, 1.0 + (1.0 - to_0 @ to_1) / 2.0]
    np.testing.assert_allclose(np.sqrt(across), 0.01 * np.array(grow), rtol=1e-9)


def test_an_absent_joint_is_no_report_and_inferred_ones_are_not_tracked():
    states = np.full((2, 1, 3), 2, np.uint8)
    states[0, 0, 1], states[1, 0, 1] = 0, 1
    any_tracked, used, _, tracked, *_ = _camera_reports(states=states)
    assert not any_tracked and list(used) == [False, True] and list(tracked) == [False, False]


def _choose(rule: str, joint_states, scores, side=0, best=(-1, -1, -1), soft=False):
    params = kernel_params(FusionConfig().with_changes(rule={"rule": rule,
                                                             "soft_inferred": soft}))
    cameras = len(joint_states)
    states = np.array(joint_states, np.uint8).reshape(cameras, 1, 1)
    used = states[:, 0, 0] > 0
    count = reports.choose_reports(side, states, np.array(scores, float).reshape(cameras, 1),
                                   np.zeros(cameras, np.int64), params, bool((states == 2).any()),
                                   best, used, np.zeros(cameras, np.int64))
    return count, list(used)


def test_tracked_reports_outrank_inferred_ones_and_without_any_the_best_camera_s_counts():
    assert _choose("covariance", [2, 1, 2], [0.5, 0.9, 0.4]) == (2, [True, False, True])
    assert _choose("covariance", [2, 1, 2], [0.5, 0.9, 0.4], soft=True) == (3, [True] * 3)
    assert _choose("average", [1, 1, 0], [0.3, 0.8, 1.0]) == (1, [False, True, False])


def test_the_best_camera_rules_keep_one_camera_per_person_or_per_side():
    tracked = [2, 2, 2]
    scores = [0.5, 0.9, 0.7]
    assert _choose("best-camera", tracked, scores, best=(2, 0, 1)) == (1, [False, False, True])
    assert _choose("extended-best-camera", tracked, scores, side=1, best=(2, 0, 1))[1] == \
        [True, False, False]  # a left joint: the best camera for the left side
    assert _choose("extended-best-camera", tracked, scores, side=2, best=(2, 0, 1))[1] == \
        [False, True, False]
    # the chosen camera does not report the joint: the best-scored one that does
    assert _choose("best-camera", [2, 2, 0], scores, best=(2, 0, 1)) == (1, [False, True, False])


# --- borrowed arrays -------------------------------------------------------------------------

def test_borrowed_arrays_are_the_caller_s_arrays_in_nested_tuples_and_views():
    from collections import namedtuple

    from numba import njit

    from skelfuse.fusion.kernel.borrow import borrowed

    Inner = namedtuple("Inner", "values scale")
    Outer = namedtuple("Outer", "inner flags nothing")

    @njit
    def fill(outer):
        outer = borrowed(outer)
        row = outer.inner.values[1]  # a view of a borrowed array
        for i in range(row.shape[0]):
            row[i] = outer.inner.scale * i
        outer.flags[:] = True
        return outer.inner.values.sum(), outer.nothing is None

    values, flags = np.zeros((2, 4)), np.zeros(3, bool)
    total, none = fill(Outer(Inner(values, 2.0), flags, None))
    np.testing.assert_array_equal(values, [[0, 0, 0, 0], [0, 2, 4, 6]])
    assert flags.all() and total == 12.0 and none


# --- left/right labels ------------------------------------------------------------------------

def test_a_camera_whose_labels_stay_crossed_against_the_estimate_is_flagged_after_hysteresis():
    from skelfuse.fusion.kernel import labels

    joints = 10
    pair_of = np.array([[0, 1], [2, 3]], np.int64)  # the hips, the shoulders
    pair_index = np.full(joints, -1, np.int64)
    pair_index[:4] = [0, 0, 1, 1]
    x = np.zeros((joints, 6))
    x[:4, :3] = [[-0.15, 1.0, 3.0], [0.15, 1.0, 3.0], [-0.2, 1.5, 3.0], [0.2, 1.5, 3.0]]
    init = np.ones(joints, bool)
    obs = np.stack([x[:, :3], x[:, :3]])[:, None].copy()  # (C=2, B=1, J, 3)
    obs[1, 0, [0, 1, 2, 3]] = obs[1, 0, [1, 0, 3, 2]]  # camera 1 reports left as right
    obs += RNG.normal(scale=0.005, size=obs.shape)
    states = np.full((2, 1, joints), 2, np.uint8)
    scores, body_of = np.ones((2, 1)), np.zeros(2, np.int64)
    flags, pending = np.zeros((2, 2), bool), np.zeros((2, 2), np.int64)
    offset = np.ones((2, joints, 3))

    def tick():
        labels.relabel(obs, states, scores, body_of, flags, pending, offset, x, init, 0,
                       PAIRS4, pair_of, pair_index, 0.05, 3)

    for frame in (1, 2):  # crossed, but not yet for long enough
        tick()
        assert not flags.any() and pending[1, 0] == frame and pending[0, 0] == 0
    tick()
    np.testing.assert_array_equal(flags, [[False, False], [True, True]])  # all pairs at once
    assert pending[1, 0] == 0
    assert not offset[1, :4].any() and (offset[1, 4:] == 1).all()  # its paired offsets go
    assert (offset[0] == 1).all()
    for _ in range(5):  # now it agrees with the estimate: it stays flagged
        tick()
    np.testing.assert_array_equal(flags, [[False, False], [True, True]])
