"""The viewer's playback and tuning without a browser: a recording fused as it is watched
is the offline fusion, tick for tick; a change at a frame re-fuses from that frame on and
leaves the frames before it alone; the running error is the ground truth's; every tuning
control reaches its configuration field, and a refused value names it."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.fusion.config import FusionConfig


@pytest.fixture(scope="module")
def rig():
    from skelfuse.io.source import RecordingSource
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "around-4", seed=1).recording
    return recording, RecordingSource.from_recording(recording)


def _player(rig, config=None, **kwargs):
    from skelfuse.viewer.playback import Player

    recording, source = rig
    return Player(source, recording.calibration, config or FusionConfig(),
                  truth=recording.truth, **kwargs)


def _offline(rig, config):
    """The offline fusion, person slots by tick: ``(T, J, 3)`` of the first person, with
    bone lengths learned as they come, as the player (online, tick by tick) learns them."""
    from skelfuse.fusion.fuser import Fuser

    recording, source = rig
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration,
                  config.with_changes(constraints={"lengths": "running"}))
    return fuser.run(source)


def _people(player, index):
    frame = player.frame(index)
    return frame.fused, frame.fused_ids


@pytest.mark.parametrize("lag", [1, 3])
def test_watching_a_recording_gives_the_offline_fusion_tick_for_tick(rig, lag):
    """Also with a lag of several frames: the last ticks come out of the lag at the end."""
    config = FusionConfig().with_changes(filter={"fixed_lag": lag})
    player = _player(rig, config)
    offline = _offline(rig, config)
    assert len(player) == offline.timestamps.size
    # out of order, as a person scrubbing would: the player fuses forward as needed
    for index in (100, 3, len(player) - 1, 0, 57):
        positions, ids = _people(player, index)
        expected = offline.positions[index]
        present = np.isfinite(expected).any(axis=(1, 2))
        np.testing.assert_array_equal(ids, offline.person_ids[present])
        np.testing.assert_array_equal(positions, expected[present])


def test_a_change_at_a_frame_refuses_from_there_and_keeps_the_frames_before(rig):
    from skelfuse.fusion.fuser import Fuser
    from skelfuse.viewer import playback

    old = FusionConfig()
    new = old.with_changes(filter={"process_noise": 8.0}, rule={"rule": "average"})
    player = _player(rig, old)
    last = len(player) - 1
    before = [_people(player, k)[0].copy() for k in range(len(player))]  # fused to the end
    change = 150  # between two checkpoints: the player goes back to 128 and fuses up to it
    assert change % playback.CHECKPOINT_EVERY
    player.retune(change, new)
    after = [_people(player, k)[0] for k in range(len(player))]
    # the reference: one fuser, the old configuration up to the change, the new one after
    recording, source = rig
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration, old)
    streams, offsets = source.streams(), player.offsets
    chunks = fuser.advance(streams, player.times[:change], offsets)
    fuser.set_config(new)
    chunks += fuser.advance(streams, player.times[change:], offsets)
    final = fuser.flush()
    reference = [chunk.positions[k][chunk.ids[k] >= 0] for chunk in chunks
                 for k in range(len(chunk))] + [final.positions]
    assert len(reference) == len(after)
    for k, (got, want) in enumerate(zip(after, reference, strict=True)):
        np.testing.assert_array_equal(got[np.isfinite(got).any(axis=(1, 2))],
                                      want[np.isfinite(want).any(axis=(1, 2))],
                                      err_msg=f"tick {k}")
    # frames before the change (and the one its lag smooths) are as they were; later
    # frames moved
    for k in range(change - 1):
        np.testing.assert_array_equal(after[k], before[k])
    moved = max(float(np.nanmax(np.abs(after[k] - before[k])))
                for k in range(change, last + 1) if after[k].shape == before[k].shape)
    assert moved > 0.005
    assert player.config == new


def test_the_running_error_is_the_ground_truths(rig):
    from skelfuse.evaluation.metrics import mpjpe_mm

    config = FusionConfig()
    player = _player(rig, config)
    last = len(player) - 1
    player.frame(last)
    running = player.running_error_mm(last)
    overall = mpjpe_mm(_offline(rig, config), rig[0].truth)
    assert np.isfinite(running)
    assert abs(running - overall) < 0.05 * overall  # one person: the same error, per tick
    assert running < 60


def test_a_given_fused_result_is_shown_as_it_is_and_not_fused(rig, tmp_path):
    config = FusionConfig()
    offline = _offline(rig, config)
    player = _player(rig, config, fused=offline)
    positions, ids = _people(player, 80)
    present = np.isfinite(offline.positions[80]).any(axis=(1, 2))
    np.testing.assert_array_equal(positions, offline.positions[80][present])
    np.testing.assert_array_equal(ids, offline.person_ids[present])
    assert player.fused_ticks == len(player)
    # judged against the truth as a fused one is
    fused_here = _player(rig, config)
    fused_here.frame(len(player) - 1)
    assert player.running_error_mm(len(player) - 1) == pytest.approx(
        fused_here.running_error_mm(len(player) - 1))
    with pytest.raises(ValueError, match="does not fuse"):
        player.retune(10, config)


def test_camera_status_counts_ticks_without_a_frame_and_shares(rig):
    player = _player(rig)
    frame = player.frame(200)
    rows = player.camera_status(200, frame)
    assert [r["camera"] for r in rows] == player.cameras
    for row, matched in zip(rows, player._matched, strict=True):
        assert row["dropped"] == int((matched[:201] < 0).sum())
        assert 25 < row["rate"] < 35
        assert row["state"] == ("frame" if matched[200] >= 0 else "none")
        if row["state"] == "frame":
            assert 0.0 <= row["tracked"] <= 1.0
    # around-4: the cameras behind the walker see a mirrored skeleton at some point
    seen = [player.camera_status(k)[c]["mirrored"] for k in range(0, len(player), 10)
            for c in range(4)]
    assert any(share == 1.0 for share in seen) and any(share == 0.0 for share in seen)


def test_every_tuning_control_reaches_its_field_and_a_refused_value_is_named():
    from skelfuse.model.skeletons import JOINT_GROUPS
    from skelfuse.viewer import tuning

    config = FusionConfig()
    values = {"rule": "best-camera", "filter": "particle", "motion": "zero-velocity",
              "process_noise": 3.5, "gate": 60.0, "outliers": False, "particles": 2000,
              "estimator": "mode", "constraints": False}
    assert set(values) == set(tuning.KEYS)
    for key, value in values.items():
        changed = tuning.changed(config, key, value)
        assert tuning.value_of(changed, key) == value
        assert changed != config
    hands = tuning.changed(config, "noise.hand", 99.0)
    assert hands.filter.group_process_noise["hand"] == 99.0
    assert all(hands.filter.group_process_noise[g] == config.filter.group_process_noise[g]
               for g in JOINT_GROUPS if g != "hand")
    mirrored = tuning.changed(tuning.changed(config, "mirror.cam2", True), "mirror.cam3", True)
    assert mirrored.labels.mirror == ("cam2", "cam3")
    assert tuning.changed(mirrored, "mirror.cam2", False).labels.mirror == ("cam3",)
    with pytest.raises(InputError, match="outliers.gate"):
        tuning.changed(config, "gate", 2.0)
    with pytest.raises(InputError, match="particles.count"):
        tuning.changed(config, "particles", 3)
    with pytest.raises(KeyError, match="no tuning control"):
        tuning.changed(config, "colour", 1)


def test_a_checkpoint_puts_the_fuser_back_exactly(rig):
    """``Fuser.checkpoint`` and ``restore``: fusing on from a restored checkpoint gives
    what fusing on from there gave the first time, the particle filter's clouds included."""
    from skelfuse.fusion.fuser import Fuser

    recording, source = rig
    for config in (FusionConfig(), FusionConfig().with_changes(
            filter={"kind": "particle"}, particles={"count": 200}),
            FusionConfig().with_changes(filter={"kind": "holt"})):
        fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                      recording.calibration, config)
        player = _player(rig, config)
        streams, times, offsets = source.streams(), player.times, player.offsets
        fuser.advance(streams, times[:90], offsets)
        saved = fuser.checkpoint()
        first = fuser.advance(streams, times[90:140], offsets)
        fuser.set_config(config.with_changes(rule={"rule": "average"}))
        fuser.advance(streams, times[140:160], offsets)
        fuser.restore(saved)
        assert fuser.config == config
        again = fuser.advance(streams, times[90:140], offsets)
        for a, b in zip(first, again, strict=True):
            np.testing.assert_array_equal(a.positions, b.positions)
            np.testing.assert_array_equal(a.ids, b.ids)


def test_the_real_azure_pair_is_shown_with_both_cameras_on_the_fused_person():
    """Two real Azure Kinects (set 01), calibrated from the skeletons as ``view`` does:
    a frame mid-walk holds both cameras' skeletons, placed in the world by the
    calibration, and one fused person among them."""
    from conftest import shared
    from skelfuse.io.source import open_recording
    from skelfuse.pipeline.offline import resolve_calibration
    from skelfuse.viewer.playback import Player

    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    source = open_recording([f"master={master}", f"sub={sub}"])
    calibration, calibrated = resolve_calibration(source, None)
    assert calibrated
    player = Player(source, calibration, FusionConfig())
    frame = player.frame(len(player) // 2)
    assert set(frame.cameras) == {"master", "sub"} and len(frame.fused_ids) == 1
    fused_pelvis = frame.fused[0, player.skeleton.index("PELVIS")]
    for name, camera in frame.cameras.items():
        pelvis = camera.skeleton.index("PELVIS")
        seen = camera.states[:, pelvis] > 0
        assert seen.any()
        # each camera's pelvis within 15 cm of the fused one (calibration residuals are ~3 cm)
        gap = np.linalg.norm(camera.positions[seen, pelvis] - fused_pelvis, axis=-1).min()
        assert gap < 0.15, f"{name}: {gap:.3f} m from the fused pelvis"
