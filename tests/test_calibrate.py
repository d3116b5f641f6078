"""Calibration from the user's own body (issue 5): simulated rigs against their true poses,
the real Azure Kinect pair against itself, the quality report, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from conftest import SHARED_DATA, make_stream, shared
from skelfuse.calibrate import calibrate, kabsch_calibration
from skelfuse.errors import InputError
from skelfuse.io import read_recording
from skelfuse.io.calibration import read_calibration
from skelfuse.io.native import write_native
from skelfuse.model.geometry import invert, rotation_angle_deg
from skelfuse.model.recording import CameraStream, Recording
from skelfuse.sim.chain import chain_motion
from skelfuse.sim.simulate import simulate


def _walks() -> list[str]:
    clips = sorted(str(p) for p in SHARED_DATA.glob("bvh/**/*walk*.bvh"))
    return clips or ["sample"]


def _errors(estimate, truth, names):
    """Largest relative-pose rotation (deg) and translation (cm) error over camera pairs,
    and largest relative clock error (frames at 30 Hz)."""
    rotation, translation, clock = [], [], []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            est = invert(estimate.camera(a).world_from_camera) @ \
                estimate.camera(b).world_from_camera
            ref = invert(truth.camera(a).world_from_camera) @ truth.camera(b).world_from_camera
            rotation.append(rotation_angle_deg(est[:3, :3].T @ ref[:3, :3]))
            translation.append(100 * np.linalg.norm(est[:3, 3] - ref[:3, 3]))
            est_clock = estimate.camera(b).time_offset - estimate.camera(a).time_offset
            ref_clock = truth.camera(b).time_offset - truth.camera(a).time_offset
            clock.append(30 * abs(est_clock - ref_clock))
    return max(rotation), max(translation), max(clock)


def _up_error(estimate, truth, reference):
    """Angle (deg) between the estimated and true up directions, in the reference camera."""
    up = np.array([0.0, 1.0, 0.0])
    est = invert(estimate.camera(reference).world_from_camera)[:3, :3] @ up
    ref = invert(truth.camera(reference).world_from_camera)[:3, :3] @ up
    return float(np.degrees(np.arccos(np.clip(est @ ref, -1, 1))))


@pytest.fixture(scope="module")
def random_rig():
    """40 s of walking and turning, seen by 3 Kinect v2 at random places with every sensor
    error on, clocks up to ±0.5 s apart."""
    motion = chain_motion(_walks(), 40.0, seed=1)
    return simulate(motion, "random:1", "kinect2", 1).recording


@pytest.fixture(scope="module")
def random_rig_calibration(random_rig):
    return calibrate(random_rig)


def test_a_random_rig_calibrates_close_to_its_true_poses(random_rig, random_rig_calibration):
    """Measured 0.32° / 1.9 cm on this rig (the issue's target, 0.3° / 1 cm, is not met yet;
    a plain Kabsch given the true clocks gets 0.33° / 1.9 cm here); tolerances 0.4° / 2.5 cm."""
    rotation, translation, _ = _errors(random_rig_calibration, random_rig.calibration,
                                       random_rig.camera_names)
    assert rotation <= 0.4
    assert translation <= 2.5  # the issue's target is 1 cm: not met (see docs/calibration.md)


def test_rotation_meets_the_issue_target_on_the_shared_walks(random_rig,
                                                             random_rig_calibration):
    shared("bvh")  # the target is set on the shared motion capture, not the shipped sample
    rotation, _, _ = _errors(random_rig_calibration, random_rig.calibration,
                             random_rig.camera_names)
    assert rotation <= 0.3


def test_clock_offsets_come_out_within_a_frame(random_rig, random_rig_calibration):
    _, _, clock = _errors(random_rig_calibration, random_rig.calibration,
                          random_rig.camera_names)
    true = [random_rig.calibration.camera(n).time_offset for n in random_rig.camera_names]
    assert max(true) - min(true) > 0.1  # the clocks really are apart
    assert clock <= 1.0


def test_the_world_is_levelled_on_the_floor(random_rig, random_rig_calibration):
    cal = random_rig_calibration
    assert _up_error(cal, random_rig.calibration, random_rig.camera_names[0]) <= 1.0
    assert cal.extra["floor_method"] == "feet"
    # the standing feet lie on y = 0 and the walked area is centred on the origin
    fused_feet = []
    for name, stream in random_rig.cameras.items():
        world = cal.camera(name).to_world(stream.positions[:, 0])
        world[stream.states[:, 0] != 2] = np.nan
        feet = [stream.skeleton.index(n) for n in ("FootLeft", "FootRight")]
        fused_feet.append(world[:, feet].reshape(-1, 3))
    feet = np.concatenate(fused_feet)
    feet = feet[np.isfinite(feet).all(axis=1)]
    assert abs(np.median(feet[:, 1])) < 0.05
    assert np.linalg.norm(np.median(feet[:, [0, 2]], axis=0)) < 0.8


def test_the_quality_report_is_in_the_file_and_good_here(random_rig_calibration, tmp_path):
    from skelfuse.io.calibration import read_calibration, write_calibration

    path = tmp_path / "calib.json"
    write_calibration(random_rig_calibration, path)
    data = json.loads(path.read_text())
    quality = data["quality"]
    assert quality["verdict"] == "good" and quality["advice"] == []
    for name, entry in quality["cameras"].items():
        assert entry["frames_used"] > 300
        assert 10 < entry["median_mm"] < entry["p95_mm"]
        assert set(entry["groups_median_mm"]) == {"torso", "head", "arm", "hand", "leg", "foot"}
        assert data["cameras"][name]["residual_median_mm"] == entry["median_mm"]
    assert len(quality["pairs"]) == 3
    assert read_calibration(path).camera(random_rig_calibration.extra["reference"])


def test_calibration_is_repeatable(random_rig, random_rig_calibration):
    again = calibrate(random_rig)
    for name, camera in again.cameras.items():
        assert np.array_equal(camera.world_from_camera,
                              random_rig_calibration.camera(name).world_from_camera)


def test_steady_per_joint_offsets_of_a_tracker_do_not_tilt_the_rig(monkeypatch):
    """Each camera places every joint a steady 2 cm off in its own way (and nothing else
    errs): learning those offsets keeps them out of the poses."""
    from skelfuse.calibrate import refine
    from skelfuse.sim.sensors import get_sensor

    errors = replace(get_sensor("kinect2").errors.without_errors(), joint_bias=0.02)
    recording = simulate(chain_motion(_walks(), 30.0, seed=4), "random:4", "kinect2", 4,
                         errors=errors).recording
    def errors_with(prior):
        monkeypatch.setattr(refine, "OFFSET_PRIOR", prior)
        return _errors(calibrate(recording), recording.calibration, recording.camera_names)

    plain = errors_with(1e12)  # offsets shrunk away to nothing
    default = errors_with(3000.0)
    unshrunk = errors_with(0.0)  # offsets learned in full: right when they are truly steady
    assert unshrunk[0] < 0.3 * plain[0] and unshrunk[1] < 0.8 * plain[1]
    # the default trusts a 30 s walk's offsets only in part (real trackers' are less steady)
    assert default[0] < plain[0] and default[1] < plain[1]


def test_a_camera_that_sees_the_back_calibrates():
    """Two cameras facing each other: one always sees the back, its labels mirrored."""
    motion = chain_motion(_walks(), 30.0, seed=2)
    recording = simulate(motion, "thesis-facing", "kinect2", 2).recording
    cal = calibrate(recording)
    rotation, translation, clock = _errors(cal, recording.calibration, recording.camera_names)
    assert rotation <= 0.5 and translation <= 3.0 and clock <= 1.0
    mirrored = [c.extra["mirrored_share"] for c in cal.cameras.values()]
    assert max(mirrored) > 0.3  # relative to the consensus, one camera's labels are swapped


def test_a_camera_with_little_shared_view_gets_advice(random_rig):
    """Keep only 2 s of one camera: the verdict drops and the advice names the camera."""
    streams = random_rig.streams()
    last = streams[-1]
    keep = slice(300, 360)
    short = CameraStream(last.name, last.skeleton, last.timestamps[keep], last.positions[keep],
                         last.states[keep], last.body_ids[keep])
    recording = Recording.from_streams(streams[:-1] + [short])
    quality = calibrate(recording).extra["quality"]
    assert quality["verdict"] == "poor"
    assert any(last.name in text and "walk where cameras" in text for text in quality["advice"])


def test_takes_of_one_rig_share_poses_and_keep_their_own_clocks():
    """Two takes of the same rig, cut at different moments: one pose, two sets of offsets."""
    motion = chain_motion(_walks(), 40.0, seed=3)
    recording = simulate(motion, "front-3", "kinect2", 3).recording

    def cut(start, stop):
        streams = []
        for s in recording.streams():
            keep = (s.timestamps >= start) & (s.timestamps < stop)
            streams.append(CameraStream(s.name, s.skeleton, s.timestamps[keep],
                                        s.positions[keep], s.states[keep], s.body_ids[keep]))
        return Recording.from_streams(streams)

    cal = calibrate([cut(-1, 20), cut(20, 41)])
    assert len(cal.extra["takes"]) == 2
    rotation, translation, clock = _errors(cal, recording.calibration, recording.camera_names)
    assert rotation <= 0.5 and translation <= 3.0 and clock <= 1.0


def test_bad_requests_are_clear_errors(random_rig):
    with pytest.raises(InputError, match="reference camera 'nope' is not an input"):
        calibrate(random_rig, "nope")
    one = Recording.from_streams(random_rig.streams()[:1])
    with pytest.raises(InputError, match="at least two cameras"):
        calibrate(one)
    with pytest.raises(InputError, match="same cameras"):
        calibrate([random_rig, one])
    first = random_rig.streams()[0]
    copied = Recording.from_streams([first, first.renamed("copy")])
    with pytest.raises(InputError, match=f"cameras {first.name} and copy hold the same data: "
                                         "nothing to calibrate"):
        calibrate(copied)


def test_the_two_azure_sets_calibrate_alike():
    """Real data: the two sets (same rig) agree within 0.5° and 1.5 cm (measured 0.37° and
    0.97 cm), and the residual is no worse than a plain robust Kabsch's (27.3 against 27.6 mm,
    29.0 against 29.6 mm)."""
    poses, residuals = [], []
    for session in ("01", "02"):
        recording = read_recording([
            f"master={shared('azure_kinect_dual', f'{session}_master', 'positions_3d.csv')}",
            f"sub={shared('azure_kinect_dual', f'{session}_sub', 'positions_3d.csv')}",
        ])
        cal = calibrate(recording)
        poses.append(invert(cal.camera("master").world_from_camera)
                     @ cal.camera("sub").world_from_camera)
        pair = cal.extra["quality"]["pairs"]["master-sub"]["median_mm"]
        plain = kabsch_calibration(recording).camera("sub").extra["residual_median_mm"]
        residuals.append((pair, plain))
        assert abs(cal.camera("sub").time_offset) < 1 / 60  # hardware-synchronised
    a, b = poses
    assert rotation_angle_deg(a[:3, :3].T @ b[:3, :3]) <= 0.5
    assert 100 * np.linalg.norm(a[:3, 3] - b[:3, 3]) <= 1.5
    for pair, plain in residuals:
        assert pair <= plain + 0.5


def test_inputs_group_into_takes_by_camera_name(tmp_path):
    from skelfuse.calibrate.session import read_takes
    from skelfuse.io.csv import write_camera_csv

    files = [tmp_path / f"a01_s01_e0{t}_v0{v}.csv" for t in (0, 1) for v in (1, 2)]
    for k, path in enumerate(files):
        write_camera_csv([make_stream(path.stem, seed=k)], path)
    takes = read_takes([str(f) for f in files], by_stem=True)
    assert [t.camera_names for t in takes] == [["v01", "v02"], ["v01", "v02"]]
    assert [t.cameras["v02"].metadata["path"] for t in takes] == [str(files[1]), str(files[3])]
    named = [f"a={files[0]}", f"b={files[1]}", f"a={files[2]}", f"b={files[3]}"]
    takes = read_takes(named)
    assert [t.camera_names for t in takes] == [["a", "b"], ["a", "b"]]
    assert takes[1].cameras["a"].metadata["path"] == str(files[2])
    # a file of several cameras is one take of them; naming them again starts the next
    both = tmp_path / "both.csv"
    write_camera_csv([make_stream("a"), make_stream("b", seed=1)], both)
    again = tmp_path / "again.csv"
    write_camera_csv([make_stream("a", seed=2), make_stream("b", seed=3)], again)
    assert [t.camera_names for t in read_takes([str(both), str(again)])] == [["a", "b"],
                                                                            ["a", "b"]]


def test_cli_calibrate_errors_are_one_line(tmp_path):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    result = subprocess.run([sys.executable, "-m", "skelfuse", "calibrate", f"master={master}",
                             "-o", str(tmp_path / "c.json")], capture_output=True, text=True)
    assert result.returncode == 2
    assert "at least two cameras" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c.json").exists()


def test_a_view_that_copies_another_is_left_out(random_rig):
    """A take where one camera's file holds another camera's data (as in some NW-UCLA
    triplets) must not pull the rig: both copies leave that take, and the advice says so."""
    streams = random_rig.streams()
    copied = CameraStream(streams[2].name, streams[1].skeleton, streams[1].timestamps,
                          streams[1].positions, streams[1].states, streams[1].body_ids)
    good = random_rig
    bad = Recording.from_streams([streams[0], streams[1], copied])
    cal = calibrate([good, bad])
    advice = cal.extra["quality"]["advice"]
    assert any("take 2" in a and "same data" in a for a in advice)
    rotation, translation, _ = _errors(cal, random_rig.calibration, random_rig.camera_names)
    assert rotation <= 0.4 and translation <= 2.5


def test_synchronised_cameras_can_keep_their_timestamps(tmp_path):
    from skelfuse.commands.main import main

    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    out = tmp_path / "c.json"
    assert main(["calibrate", f"master={master}", f"sub={sub}", "--no-time-offsets",
                 "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["cameras"]["sub"]["time_offset"] == 0.0
    assert data["quality"]["verdict"] == "good"


def test_eight_cameras_calibrate_from_the_body_and_fuse_as_with_their_true_poses():
    from skelfuse.evaluation.metrics import rigid_mpjpe_mm
    from skelfuse.fusion.fuser import fuse_recording
    from skelfuse.model.recording import PoseSequence

    recording = simulate(chain_motion(_walks(), 30.0, seed=3), "ring:8", "kinect2", 3).recording
    cal = calibrate(recording)
    rotation, translation, clock = _errors(cal, recording.calibration, recording.camera_names)
    assert rotation <= 0.8 and translation <= 5.0 and clock <= 1.0
    truth = recording.truth
    own = fuse_recording(recording, cal)
    # the calibration's clock is the reference camera's; put the output on the world's
    # (and its world is its own, floor and heading: the comparison aligns it rigidly)
    reference = cal.extra["reference"]
    shift = recording.calibration.camera(reference).time_offset
    own = PoseSequence(own.timestamps + shift, own.positions, own.person_ids, own.skeleton)
    assert rigid_mpjpe_mm(own, truth) <= 1.15 * rigid_mpjpe_mm(fuse_recording(recording),
                                                               truth) + 2.0


def test_calibrate_names_cameras_as_fuse_does(tmp_path, capsys):
    """A CSV names its camera itself: calibrate and fuse must both use that name, or the
    calibration they exchange does not fit (it once named them after the file stems)."""
    from skelfuse.commands.main import main
    from skelfuse.io.csv import write_camera_csv

    recording = simulate(chain_motion(_walks(), 40.0, seed=2), "thesis-90", "kinect2",
                         2).recording
    files = []
    for k, stream in enumerate(recording.streams()):
        path = tmp_path / f"file{k}.csv"  # the file's stem is not the camera's name
        write_camera_csv([stream], path)
        files.append(str(path))
    calib = tmp_path / "c.json"
    assert main(["calibrate", *files, "-o", str(calib)]) == 0
    assert set(json.loads(calib.read_text())["cameras"]) == {"cam1", "cam2"}
    assert main(["fuse", *files, "--calibration", str(calib), "-o",
                 str(tmp_path / "f.csv")]) == 0
    assert "fused 2 cameras" in capsys.readouterr().out


def test_calibrate_takes_multi_camera_files(tmp_path, capsys):
    """A native recording and a CSV of several cameras calibrate as fuse reads them."""
    from skelfuse.commands.main import main
    from skelfuse.io.csv import write_camera_csv

    recording = simulate(chain_motion(_walks(), 40.0, seed=4), "front-3", "kinect2",
                         4).recording
    write_native(recording, tmp_path / "rig.skf")
    write_camera_csv(recording.streams(), tmp_path / "rig.csv")
    for name in ("rig.skf", "rig.csv"):
        calib = tmp_path / f"{name}.json"
        assert main(["calibrate", str(tmp_path / name), "-o", str(calib)]) == 0
        cal = read_calibration(calib)
        assert list(cal.cameras) == ["cam1", "cam2", "cam3"]
        rotation, translation, _ = _errors(cal, recording.calibration, recording.camera_names)
        assert rotation <= 0.6 and translation <= 4.0
    assert "calibrated 3 cameras" in capsys.readouterr().out
