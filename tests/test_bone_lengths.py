"""Bone lengths offline: learned from the whole recording, held from the first frame.

The Azure Kinect tracker reports the whole body up to a fifth small for its first seconds;
offline fusion learns each person's lengths over the whole take first, so the fused person
does not grow (docs/fusion.md, *Bone lengths*).
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import azure_pair, cameras_in_world, limb_lengths, limb_spread
from skelfuse.calibrate import kabsch_calibration
from skelfuse.commands.main import main
from skelfuse.evaluation.baselines import naive_average
from skelfuse.evaluation.metrics import evaluate
from skelfuse.fusion import lengths
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import Fuser, fuse_recording
from skelfuse.fusion.observe import frames_from_recording, observations
from skelfuse.sim.simulate import simulate

RUNNING = FusionConfig().with_changes(constraints={"lengths": "running"})


@pytest.fixture(scope="module", params=["01", "02"])
def azure_set(request):
    recording = azure_pair(request.param)
    return recording, kabsch_calibration(recording)


def test_the_real_azure_pair_has_its_bones_from_the_first_frame(azure_set):
    """Target of issue 17: the whole take's bone-length spread at most half the better
    camera's, the joints within 40 mm (median) of the cameras' mean and not behind it."""
    recording, calibration = azure_set
    skeleton = recording.streams()[0].skeleton
    better = min(limb_spread(c, skeleton) for c in cameras_in_world(recording, calibration))
    fused = fuse_recording(recording, calibration).positions[:, 0]
    assert limb_spread(fused, skeleton) <= 0.5 * better
    prepared = observations(frames_from_recording(recording, calibration), calibration,
                            skeleton, FusionConfig())
    mean = naive_average(np.moveaxis(prepared.positions[:, :, 0], 1, 0),
                         np.moveaxis(prepared.states[:, :, 0], 1, 0))
    assert fused.shape == mean.shape
    distance = np.linalg.norm(fused - mean, axis=-1)
    assert np.nanmedian(distance) <= 0.040
    shifted = [np.nanmedian(np.linalg.norm(fused[max(s, 0):len(fused) + min(s, 0)]
                                           - mean[max(-s, 0):len(mean) - max(s, 0)], axis=-1))
               for s in range(-3, 4)]
    assert int(np.argmin(shifted)) == 3  # no lag: closest unshifted
    # nobody grows: the first two seconds' limbs are the last ten seconds', within 5 mm
    limbs = limb_lengths(fused, skeleton)
    first, last = np.nanmedian(limbs[:60], axis=0), np.nanmedian(limbs[-300:], axis=0)
    np.testing.assert_allclose(first, last, rtol=0, atol=0.005)
    # learned as they come (online), the same fusion grows with the tracker
    running = fuse_recording(recording, calibration, RUNNING).positions[:, 0]
    assert limb_spread(running, skeleton) > 2 * limb_spread(fused, skeleton)


def test_lengths_from_the_recording_are_nearer_the_truth():
    """On a simulated rig with a tracker that does not smooth (the Azure Kinect model), the
    whole recording's lengths make the fused bones steadier and the joints more accurate
    than lengths learned as they come."""
    recording = simulate("cmu_131_01", "front-3", "azure", 3).recording
    whole = evaluate(fuse_recording(recording), recording.truth)
    running = evaluate(fuse_recording(recording, config=RUNNING), recording.truth)
    assert whole.mpjpe_mm < running.mpjpe_mm - 1.0
    assert np.median(whole.bone_length_std_mm) < 0.5 * np.median(running.bone_length_std_mm)


@pytest.mark.parametrize("kind", ["kalman", "particle", "smooth"])
def test_a_recording_too_long_to_keep_is_fused_twice_to_the_same_result(kind, monkeypatch):
    """Past KEEP_BYTES the first pass's estimates are not kept: the recording is fused again
    and corrected. The tick loop is deterministic (the particle filter's draws too), so the
    result is the same, and the progress counts both passes."""
    recording = simulate("cmu_131_01", "thesis-90", "kinect2", 5, people=2).recording
    changes = {"particle": {"filter": {"kind": "particle"}, "particles": {"count": 300}},
               "smooth": {"filter": {"smooth": True}}}.get(kind, {})
    config = FusionConfig().with_changes(**changes)

    def fused(progress=None):
        fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                      recording.calibration, config)
        return fuser.run(recording, progress=progress)

    kept = fused()
    monkeypatch.setattr(lengths, "KEEP_BYTES", 0)
    seen = []
    twice = fused(lambda done, total: seen.append((done, total)))
    np.testing.assert_array_equal(twice.person_ids, kept.person_ids)
    np.testing.assert_array_equal(twice.positions, kept.positions)
    assert len(kept.person_ids) == 2
    done, total = np.array(seen).T
    assert (np.diff(done) > 0).all() and done[-1] == total[-1]
    assert total[-1] == 2 * len(kept.timestamps)


class _State:
    """A kernel state's person slots and bone learning, as RecordingLengths reads them."""

    def __init__(self, ids, counts, learned):
        from types import SimpleNamespace

        self.people = SimpleNamespace(person_ids=np.array(ids))
        self.bones = SimpleNamespace(count=np.array(counts), learned=np.array(learned, float))


def test_each_person_keeps_the_lengths_learned_from_the_most_frames():
    learned = lengths.RecordingLengths()
    learned.see(_State([0, -1], [[10, 10], [0, 0]], [[0.30, 0.40], [0, 0]]))
    learned.see(_State([0, 1], [[50, 40], [5, 5]], [[0.31, 0.41], [0.2, 0.2]]))
    # slot 0 is taken by person 2: person 0's learning from before stays theirs
    learned.see(_State([2, 1], [[3, 3], [9, 9]], [[0.5, 0.5], [0.21, 0.22]]))
    result = learned.lengths()
    assert sorted(result) == [0, 1, 2]
    np.testing.assert_array_equal(result[0], [0.31, 0.41])
    np.testing.assert_array_equal(result[1], [0.21, 0.22])
    np.testing.assert_array_equal(result[2], [0.5, 0.5])


def test_fuse_takes_bones_as_they_come_when_asked(tmp_path):
    """``skelfuse fuse --bones running`` writes what live would (lengths learned as they
    come); the default, the whole recording's; a config file with another value is refused
    in one line."""
    folder = tmp_path / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "front-3", "--sensor", "azure",
                 "-o", str(folder)]) == 0
    outputs = {}
    for bones in ("recording", "running"):
        out = tmp_path / f"{bones}.csv"
        assert main(["fuse", str(folder / "recording.skf"), "-o", str(out),
                     "--bones", bones]) == 0
        outputs[bones] = out.read_bytes()
    default = tmp_path / "default.csv"
    assert main(["fuse", str(folder / "recording.skf"), "-o", str(default)]) == 0
    assert default.read_bytes() == outputs["recording"] != outputs["running"]
    config = tmp_path / "bad.toml"
    config.write_text('[constraints]\nlengths = "whole"\n')
    assert main(["fuse", str(folder / "recording.skf"), "-o", str(tmp_path / "x.csv"),
                 "--config", str(config)]) == 2


def test_what_is_kept_is_counted_over_the_people_there_and_overflow_fuses_again(monkeypatch):
    """The keep-or-fuse-again decision counts the estimates actually kept (the person slots
    in use), not every slot the tick loop has: one person's take that fits is fused once,
    even where all six slots would not fit; one that outgrows the limit midway is fused a
    second time to the same result, the progress's total doubling then."""
    recording = simulate("cmu_131_01", "front-3", "kinect2", 0).recording
    fuser = Fuser(recording.camera_names, [s.skeleton for s in recording.streams()],
                  recording.calibration)
    whole = fuser.run(recording)
    ticks = len(whole.timestamps)
    one_person = ticks * fuser.skeleton.n_joints * 8 * 4  # positions and spreads, float64
    results = {}
    for name, limit in (("fits", 2 * one_person), ("overflows", one_person // 2)):
        monkeypatch.setattr(lengths, "KEEP_BYTES", limit)
        seen = []
        results[name] = fuser.run(recording,
                                  progress=lambda d, t, seen=seen: seen.append((d, t)))
        done, total = np.array(seen).T
        assert (np.diff(done) > 0).all() and done[-1] == total[-1]
        assert total[-1] == (ticks if name == "fits" else 2 * ticks), name
    for result in results.values():
        np.testing.assert_array_equal(result.positions, whole.positions)
