"""skelfuse simulate: the promised files, determinism, exports, and the fit to real data."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import shared
from skelfuse.commands.main import main
from skelfuse.errors import InputError
from skelfuse.io import read_file, read_recording
from skelfuse.io.calibration import read_calibration
from skelfuse.io.csv import read_csv
from skelfuse.sim.rigs import PRESETS, make_rig
from skelfuse.sim.simulate import simulate
from skelfuse.sim.validation import pair_disagreement


def test_simulate_writes_recording_calibration_and_truth(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "front-3", "--sensor",
                 "kinect2", "--seed", "4", "-o", str(out), "--export", "skeleton"]) == 0
    recording = read_file(out / "recording.skf")
    calibration = read_calibration(out / "calibration.json")
    assert list(calibration.cameras) == recording.camera_names == ["cam1", "cam2", "cam3"]
    for name in recording.camera_names:
        exported = read_file(out / f"{name}.skeleton").streams()[0]
        # frame k of every exported file is one instant: dropped frames are empty frames
        assert exported.n_frames == recording.truth.timestamps.size
        assert exported.name == name
    (truth,) = read_csv(out / "truth.csv")
    np.testing.assert_allclose(truth.positions, recording.truth.positions, atol=1e-6)
    assert "wrote" in capsys.readouterr().out


def test_the_same_seed_gives_byte_identical_files(tmp_path):
    def run(folder, seed):
        main(["simulate", "--motion", "cmu_131_01", "--rig", "around-4", "--seed", str(seed),
              "-o", str(folder), "--export", "csv"])
        return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}

    first, again = run(tmp_path / "a", 7), run(tmp_path / "b", 7)
    assert first == again
    assert run(tmp_path / "c", 8)["recording.skf"] != first["recording.skf"]
    assert {"cam1.csv", "cam4.csv", "truth.csv", "calibration.json"} <= set(first)


def test_calibration_holds_the_true_extrinsics_and_clock_offsets():
    result = simulate("cmu_131_01", "thesis-90", "kinect2", 1)
    recording = result.recording
    truth = recording.truth
    for stream in recording.streams():
        camera = recording.calibration.camera(stream.name)
        # the camera clock plus its offset lands on the world clock
        world_times = stream.timestamps + camera.time_offset
        nearest = np.abs(world_times[:, None] - truth.timestamps[None]).min(axis=1)
        assert nearest.max() < 0.01
        assert camera.time_offset != 0.0


@pytest.mark.parametrize("rig", [*PRESETS, "random:3", "ring:8"])
def test_rigs_look_at_the_actor(rig):
    for pose in make_rig(rig).values():
        forward = pose[:3, 2]
        to_centre = np.array([0.0, 0.9, 0.0]) - pose[:3, 3]
        cosine = forward @ to_centre / np.linalg.norm(to_centre)
        assert cosine > 0.99
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3))


def test_a_ring_spreads_its_cameras_evenly_and_bad_names_are_clear():
    ring = make_rig("ring:8")
    assert list(ring) == [f"cam{k}" for k in range(1, 9)]
    azimuths = sorted(np.degrees(np.arctan2(p[0, 3], p[2, 3])) % 360 for p in ring.values())
    assert np.allclose(np.diff(azimuths), 45.0)
    for bad in ("ring:0", "ring:17", "ring:x"):
        with pytest.raises(InputError, match="ring:N with 1 to 16 cameras"):
            make_rig(bad)


def test_thesis_facing_rig_has_one_camera_seeing_the_back():
    recording = simulate("cmu_131_01", "thesis-facing", "kinect2", 0).recording
    shares = [s.metadata["back_view_share"] for s in recording.streams()]
    assert min(shares) < 0.2 and max(shares) > 0.8


def test_two_people_are_two_bodies():
    recording = simulate("cmu_131_01", "front-1", "kinect2", 0, people=2).recording
    assert recording.truth.positions.shape[1] == 2
    (stream,) = recording.streams()
    assert stream.bodies_per_frame().max() == 2


def test_eval_runs_on_a_simulation_and_shows_the_baselines(tmp_path, capsys):
    out = tmp_path / "sim"
    main(["simulate", "--motion", "cmu_131_01", "--rig", "front-3", "-o", str(out)])
    capsys.readouterr()
    assert main(["eval", str(out / "truth.csv"), "--truth", str(out / "recording.skf"),
                 "--json", str(out / "eval.json")]) == 0
    table = capsys.readouterr().out
    for row in ("truth", "cam1", "best camera", "naive average"):
        assert row in table
    figures = json.loads((out / "eval.json").read_text())
    assert figures  # every figure, per joint too


@pytest.mark.parametrize("sensor", ["kinect1", "kinect2", "azure"])
def test_every_sensor_simulates_its_own_skeleton(sensor):
    recording = simulate("cmu_131_01", "front-1", sensor, 0).recording
    (stream,) = recording.streams()
    assert stream.skeleton is recording.truth.skeleton
    assert stream.state_shares()["tracked"] > 0.6


def test_simulated_azure_pair_disagrees_like_the_real_one():
    """The error model's fit: the median disagreement of two simulated Azure Kinects, after a
    robust rigid alignment, is within 20 % of the real pair's (about 28.6 mm)."""
    real = []
    for session in ("01", "02"):
        master = shared("azure_kinect_dual", f"{session}_master", "positions_3d.csv")
        sub = shared("azure_kinect_dual", f"{session}_sub", "positions_3d.csv")
        recording = read_recording([f"m={master}", f"s={sub}"])
        real.append(pair_disagreement(*recording.streams())["median_mm"])
    clips = [str(p) for p in shared("bvh", "bandai").glob("*.bvh")
             if any(k in p.name for k in ("bow", "punch", "raise", "wave"))]
    simulated = []
    for clip in clips:
        recording = simulate(clip, "azure-pair", "azure", 0).recording
        a, b = recording.streams()
        cal = recording.calibration
        simulated.append(pair_disagreement(a, b, offset_a=cal.camera(a.name).time_offset,
                                           offset_b=cal.camera(b.name).time_offset)["median_mm"])
    assert np.median(simulated) == pytest.approx(np.median(real), rel=0.2)


def _all_clips() -> list[str]:
    from conftest import SHARED_DATA

    return ["cmu_131_01", *sorted(str(p.relative_to(SHARED_DATA))
                                  for p in SHARED_DATA.glob("bvh/**/*.bvh"))]


@pytest.mark.parametrize("clip", _all_clips())
def test_simulate_and_eval_run_on_every_clip(tmp_path, clip):
    motion = clip if clip == "cmu_131_01" else str(shared(clip))
    out = tmp_path / "sim"
    assert main(["simulate", "--motion", motion, "--rig", "front-3", "-o", str(out)]) == 0
    from skelfuse.evaluation.report import evaluate_files

    table = evaluate_files(None, out / "recording.skf")
    best = next(line for line in table.splitlines() if line.startswith("best camera"))
    mpjpe = float(best.split(")")[1].split()[0])
    assert 10 < mpjpe < 250  # a Kinect's error: centimetres, not metres, not zero


@pytest.mark.parametrize("rig", ["front-3", "around-4"])
def test_six_people_stand_where_the_cameras_see_every_one(rig):
    """At most six people (what the trackers follow), placed in two rows around the first:
    on a rig of several cameras, some camera tracks each of them nearly all the time."""
    recording = simulate("cmu_131_01", rig, "kinect2", 0, people=6).recording
    truth = recording.truth
    seen = np.zeros((truth.timestamps.size, 6), bool)
    for stream in recording.streams():
        camera = recording.calibration.camera(stream.name)
        world = camera.to_world(stream.positions[:, :, 0])  # (T, B, 3) pelvis
        tick = np.clip(np.searchsorted(truth.timestamps,
                                       stream.timestamps + camera.time_offset - 0.005),
                       0, truth.timestamps.size - 1)
        for b in range(stream.n_bodies):
            distance = np.linalg.norm(world[:, b, None] - truth.positions[tick, :, 0], axis=-1)
            who = np.argmin(np.nan_to_num(distance, nan=1e9), axis=1)
            close = (stream.states[:, b, 0] > 0) & (distance[np.arange(len(who)), who] < 0.3)
            seen[tick[close], who[close]] = True
    assert seen.mean(axis=0).min() >= 0.9, seen.mean(axis=0)
    with pytest.raises(InputError, match="people must be from 1 to 6"):
        simulate("cmu_131_01", rig, "kinect2", 0, people=7)
