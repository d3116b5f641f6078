"""Bad values give one clear line and exit 2 before any work; values that pass are safe.

Findings of issue 11: non-finite and absurd parameters (``--process-noise inf`` wrote an empty
file and reported success), flags a filter ignores, coordinates far beyond any camera's
range, outliers that start tracks, allocations of tens of gigabytes, files with a byte-order
mark, an evaluation with nothing to compare. And the other side: every configuration the
bounds accept fuses to skeletons, never to joints flying off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from conftest import shared, simulate_folder
from skelfuse.commands.main import MAX_SIMULATED_PEOPLE, main
from skelfuse.errors import InputError
from skelfuse.evaluation.metrics import mpjpe_mm
from skelfuse.fusion.config import BOUNDS, CHOICES, FusionConfig
from skelfuse.fusion.config_file import load_config
from skelfuse.fusion.fuser import Fuser, fuse_recording
from skelfuse.io import read_file
from skelfuse.io.csv import read_csv, write_camera_csv
from skelfuse.model.recording import Recording
from skelfuse.model.skeletons import JOINT_GROUPS
from skelfuse.sim.simulate import MAX_PEOPLE, simulate


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A simulated thesis-90 recording, with each camera exported as a CSV."""
    return simulate_folder(tmp_path_factory, "thesis-90")


@pytest.fixture(scope="module")
def two_people():
    return simulate("cmu_131_01", "thesis-90", "kinect2", 0, people=2).recording


def _fails_cleanly(capsys, args: list[str], *needles: str) -> str:
    assert main(args) == 2, args
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "internal error" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


# ----- parameters ------------------------------------------------------------------------

@pytest.mark.parametrize("flags, message", [
    (["--process-noise", "inf"], "--process-noise: expected a finite number"),
    (["--process-noise", "nan"], "--process-noise: expected a finite number"),
    (["--process-noise", "1e200"], "--process-noise: must be a number from 0.01 to 10,"),
    (["--process-noise", "0"], "--process-noise: must be a number"),
    (["--max-people", "1000000"], "--max-people: must be a whole number from 1 to 64"),
    (["--max-people", "0"], "--max-people: must be a whole number"),
    (["--filter", "particle", "--particles", "10000000"], "--particles: must be a whole number"),
    (["--filter", "particle", "--seed", "-1"], "--seed: must be a whole number from 0"),
    (["--filter", "particle", "--grid", "5"], "--grid: must be a number from 0 to 0.05"),
    (["--filter", "particle", "--particle-gate", "inf"], "--particle-gate: expected a finite"),
    (["--filter", "particle", "--threads", "-2"], "--threads: must be a whole number"),
    (["--max-range", "nan"], "--max-range: expected a finite number"),
    (["--sample", "inf"], "--sample: expected a finite number"),
    (["--seed", "x"], "expected a whole number"),
])
def test_absurd_fusion_flags_are_refused_before_any_work(sim, tmp_path, capsys, flags,
                                                         message):
    out = tmp_path / "f.csv"
    _fails_cleanly(capsys, ["fuse", str(sim / "recording.skf"), "-o", str(out), *flags],
                   message)
    assert not out.exists()


@pytest.mark.parametrize("toml, message", [
    ("[filter]\nprocess_noise = inf\n", "filter.process_noise must be a number from"),
    ("[filter]\nprocess_noise = nan\n", "filter.process_noise must be a number from"),
    ("[filter]\nprocess_noise = 1e200\n", "filter.process_noise must be a number from"),
    ("[particles]\ncount = 10000000\n", "particles.count must be a whole number from 16"),
    ("[particles]\nseed = -1\n", "particles.seed must be a whole number from 0"),
    ("[association]\nmax_people = 1000000\n", "association.max_people must be a whole number"),
    ("[observation]\ngroup_scale = { hand = inf }\n", "observation.group_scale.hand must be"),
    ("[filter]\nfixed_lag = true\n", "filter.fixed_lag must be a whole number"),
    ("[constraints]\nenabled = 1\n", "constraints.enabled must be true or false"),
])
def test_absurd_configuration_values_are_refused_naming_the_file(sim, tmp_path, capsys, toml,
                                                                 message):
    config = tmp_path / "bad.toml"
    config.write_text(toml)
    _fails_cleanly(capsys, ["fuse", str(sim / "recording.skf"), "--config", str(config),
                            "-o", str(tmp_path / "f.csv")], str(config), message)


@pytest.mark.parametrize("content", [b"\x7fELF\x02\x01\x01\x00\xff\xfe" * 40, b"[filter\n",
                                     b"x" * (2**20 + 10)])
def test_a_file_that_is_not_a_configuration_is_one_line(sim, tmp_path, capsys, content):
    config = tmp_path / "garbage.bin"
    config.write_bytes(content)
    _fails_cleanly(capsys, ["fuse", str(sim / "recording.skf"), "--config", str(config),
                            "-o", str(tmp_path / "f.csv")], str(config))
    _fails_cleanly(capsys, ["fuse", str(sim / "recording.skf"), "--config", str(tmp_path),
                            "-o", str(tmp_path / "f.csv")], "is a folder")


def test_a_configuration_with_a_byte_order_mark_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[rule]\nrule = \"average\"\n")
    assert load_config(path).rule.rule == "average"


@pytest.mark.parametrize("flags, ignored", [
    (["--filter", "none", "--no-outliers"], "--no-outliers"),
    (["--filter", "holt", "--process-noise", "2"], "--process-noise"),
    (["--filter", "one-euro", "--motion-model", "zv"], "--motion-model"),
    (["--filter", "none", "--particles", "100"], "--particles"),
    (["--filter", "holt", "--smooth"], "--smooth"),
])
def test_flags_the_chosen_filter_ignores_are_refused(sim, tmp_path, capsys, flags, ignored):
    _fails_cleanly(capsys, ["fuse", str(sim / "recording.skf"), "-o", str(tmp_path / "f.csv"),
                            *flags], ignored)


@pytest.mark.parametrize("args, message", [
    (["--seed", "-1"], "--seed: must be from 0"),
    (["--rig", "random:-1"], "random:SEED with a whole-number seed"),
    (["--rig", "ring:1000"], "ring:N with 1 to 16 cameras"),
    (["--people", "50"], f"--people: must be from 1 to {MAX_SIMULATED_PEOPLE}"),
    (["--people", "0"], "--people: must be from 1"),
])
def test_absurd_simulation_flags_are_refused(tmp_path, capsys, args, message):
    base = {"--motion": "cmu_131_01", "--rig": "front-3"}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        base[flag] = value
    flat = [item for pair in base.items() for item in pair]
    _fails_cleanly(capsys, ["simulate", *flat, "-o", str(tmp_path / "s")], message)
    assert not (tmp_path / "s").exists()


def test_the_cli_and_the_simulator_agree_on_how_many_people():
    assert MAX_SIMULATED_PEOPLE == MAX_PEOPLE
    with pytest.raises(InputError, match="people must be from 1 to 6"):
        simulate("cmu_131_01", "front-3", people=MAX_PEOPLE + 1)


def test_memory_is_checked_before_the_state_is_allocated(two_people, monkeypatch):
    import skelfuse.fusion.memory

    monkeypatch.setattr(skelfuse.fusion.memory, "available_bytes", lambda: 50 * 2**20)
    config = FusionConfig().with_changes(filter={"kind": "particle"},
                                         particles={"count": 200_000})
    with pytest.raises(InputError, match=r"--particles 200,000 for 25 joints needs [0-9.]+ "
                                         r"GiB of memory, and this machine has 0.0 GiB free"):
        Fuser(two_people.camera_names, [s.skeleton for s in two_people.streams()],
              two_people.calibration, config)


# ----- what the bounds accept is safe ------------------------------------------------------

def _within(key: str, value, default):
    """``value`` shaped like the field's default (a joint-group table gets it per group)."""
    return {group: value for group in default} if hasattr(default, "keys") else value


def _fused_safely(recording: Recording, changes: dict) -> None:
    """Estimates in most frames, and no joint run away: none beyond 10 m of where the
    people are. Extreme settings may make the filter poor (lag, overshoot a turn by a
    metre, coast on a velocity for the seconds ``max_prediction`` allows), but before the
    ranges and the restart fix a precise σ alone sent joints to 10¹¹ m."""
    config = FusionConfig().with_changes(**changes)
    sequence = fuse_recording(recording, config=config)
    finite = np.isfinite(sequence.positions).all(axis=-1)
    assert finite.any(axis=(1, 2)).mean() > 0.5, changes
    reach = np.nanmax(np.abs(recording.truth.positions)) + 10.0
    assert np.nanmax(np.abs(sequence.positions)) < reach, changes


@pytest.mark.parametrize("key", sorted(BOUNDS))
def test_both_ends_of_every_bound_fuse_to_skeletons(two_people, key):
    table, name = key.split(".")
    default = getattr(getattr(FusionConfig(), table), name)
    for value in BOUNDS[key]:
        if key == "particles.count" and value > 10_000:
            value = 10_000  # the top of the range is the same filter, only slower
        changes = {table: {name: _within(key, value, default)}}
        if table == "particles":
            changes["filter"] = {"kind": "particle"}
            changes["particles"].setdefault("count", 64)
        _fused_safely(two_people, changes)


def _value(key: str):
    low, high = BOUNDS[key]
    if isinstance(low, int):
        return st.integers(low, min(high, 10_000))
    if low > 0:
        return st.floats(math.log(low), math.log(high)).map(math.exp).map(
            lambda v: min(max(v, low), high))
    return st.one_of(st.just(0.0), st.floats(0.0, high))


@st.composite
def configurations(draw):
    changes: dict = {}
    for key in sorted(BOUNDS):
        if key.startswith("particles") or not draw(st.booleans()):
            continue
        table, name = key.split(".")
        default = getattr(getattr(FusionConfig(), table), name)
        if hasattr(default, "keys"):
            value = {group: draw(_value(key)) for group in JOINT_GROUPS}
        else:
            value = draw(_value(key))
        changes.setdefault(table, {})[name] = value
    for key in ("filter.motion", "rule.rule"):
        if draw(st.booleans()):
            table, name = key.split(".")
            changes.setdefault(table, {})[name] = draw(st.sampled_from(CHOICES[key]))
    kind = draw(st.sampled_from(["kalman", "kalman", "particle", "none"]))
    changes.setdefault("filter", {})["kind"] = kind
    if kind == "particle":
        changes["particles"] = {"count": 64}
    elif kind == "kalman" and draw(st.booleans()):
        changes["filter"]["smooth"] = True
    if kind == "none" and changes["filter"].get("fixed_lag", 0) > 1:
        changes["filter"]["fixed_lag"] = 1  # several frames smooth a filter's states: none
    return changes


_GROUPS_AT_1 = {"torso": 1.0, "head": 1.0, "arm": 1.0, "hand": 1.0, "leg": 1.0, "foot": 1.0}


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(changes=configurations())
# found by this test: weights so small that their square underflows divided by zero
@example(changes={"rule": {"rule": "weighted-average", "other_weight": 2.2485169112991733e-230},
                  "filter": {"kind": "particle"}, "particles": {"count": 64}})
# found by this test: a particle cloud's summary that was not a covariance, which a fixed
# lag of 9 frames amplified to joints 20 m away
@example(changes={
    "constraints": {"stiffness": 0.0, "tolerance": 1.0, "update_every": 1},
    "filter": {"kind": "particle", "fixed_lag": 9,
               "group_process_noise": {**_GROUPS_AT_1, "hand": 98.32313949628097,
                                       "foot": 0.02486926471240924}},
    "observation": {"inferred_factor": 1.0, "reference_depth": 1.0},
    "outliers": {"group_gate": {**_GROUPS_AT_1, "head": 0.5000000000000001},
                 "reacquire_frames": 1},
    "particles": {"count": 64}})
def test_any_accepted_configuration_fuses_to_skeletons(two_people, changes):
    """Many settings at their extremes at once (the way a fuzzer or a hasty user sets them):
    the filter may be poor, but it never lets a joint run away."""
    _fused_safely(two_people, changes)


# ----- coordinates beyond any camera's range; outliers --------------------------------------

def _csv_with(tmp_path, sim, camera: str, frame: int, joint: str, axis: int, value: float):
    """The camera's CSV with one joint's coordinate replaced."""
    (stream,) = read_csv(sim / f"{camera}.csv")
    j = stream.skeleton.index(joint)
    stream.positions[frame, 0, j, axis] = value
    stream.states[frame, 0, j] = 2
    path = tmp_path / f"{camera}.csv"
    write_camera_csv([stream], path)
    return path


def test_a_joint_at_1e308_metres_is_an_error_naming_file_and_frame_or_is_dropped(
        sim, tmp_path, capsys, caplog):
    bad = _csv_with(tmp_path, sim, "cam1", 7, "SpineBase", 0, 1e308)
    inputs = [str(bad), str(sim / "cam2.csv"), "--calibration", str(sim / "calibration.json")]
    _fails_cleanly(capsys, ["fuse", *inputs, "-o", str(tmp_path / "f.csv")],
                   str(bad), "frame 7", "SpineBase", "1e+308 m", "--out-of-range drop")
    assert main(["fuse", *inputs, "-o", str(tmp_path / "f.csv"), "--out-of-range",
                 "drop"]) == 0
    assert "cam1.csv: left out 1 joint report(s) beyond 20 m" in caplog.text
    dropped = read_csv(tmp_path / "f.csv")[0]
    assert main(["fuse", str(sim / "cam1.csv"), str(sim / "cam2.csv"), "--calibration",
                 str(sim / "calibration.json"), "-o", str(tmp_path / "g.csv")]) == 0
    clean = read_csv(tmp_path / "g.csv")[0]
    spine = dropped.skeleton.index("SpineBase")
    # no frame lost its SpineBase, and the output is the clean file's within a few mm
    assert dropped.n_frames == clean.n_frames
    np.testing.assert_array_equal(np.isfinite(dropped.positions[:, 0, spine, 0]),
                                  np.isfinite(clean.positions[:, 0, spine, 0]))
    assert np.nanmax(np.abs(dropped.positions - clean.positions)) < 0.05


def test_a_range_of_our_own_choosing_is_honoured(sim, tmp_path, capsys):
    bad = _csv_with(tmp_path, sim, "cam1", 3, "HandLeft", 2, 9.0)  # 9 m deep: within 20 m
    assert main(["info", str(bad)]) == 0
    capsys.readouterr()
    _fails_cleanly(capsys, ["info", str(bad), "--max-range", "8"], "frame 3", "HandLeft")


def test_an_outlier_in_the_first_frame_never_starts_a_person(two_people):
    """One camera reports one joint metres from its body in the very first frame (within
    any camera's range): it must neither start a person of its own nor drag the estimate."""
    streams = [s.renamed(s.name) for s in two_people.streams()]
    stream = streams[0]
    stream.positions = stream.positions.copy()
    pelvis = stream.skeleton.index("SpineBase")
    first = np.flatnonzero((stream.states[:, :, pelvis] == 2).any(axis=1))[0]
    slots = np.flatnonzero(stream.states[first, :, pelvis] == 2)
    stream.positions[first, slots, pelvis, 0] += 4.0
    recording = Recording.from_streams(streams, calibration=two_people.calibration,
                                       truth=two_people.truth)
    fused = fuse_recording(recording)
    clean = fuse_recording(two_people)
    assert fused.person_ids.size == clean.person_ids.size == 2
    assert np.nanmax(np.abs(fused.positions)) < 5.0
    assert mpjpe_mm(fused, two_people.truth) < mpjpe_mm(clean, two_people.truth) + 1.0


def test_a_real_azure_pelvis_50_m_off_in_the_first_frame_splits_nobody(tmp_path, capsys):
    master = shared("azure_kinect_dual", "01_master", "positions_3d.csv")
    sub = shared("azure_kinect_dual", "01_sub", "positions_3d.csv")
    lines = master.read_text().splitlines()
    fields = lines[1].split(";")
    fields[3] = str(float(fields[3]) + 50_000.0)  # PELVIS (x), mm
    lines[1] = ";".join(fields)
    bad = tmp_path / "master.csv"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "f.csv"
    _fails_cleanly(capsys, ["fuse", f"master={bad}", f"sub={sub}", "-o", str(out)],
                   "frame 0", "PELVIS", "49.89 m")
    assert main(["fuse", f"master={bad}", f"sub={sub}", "-o", str(out), "--out-of-range",
                 "drop"]) == 0
    (fused,) = read_csv(out)
    assert fused.n_bodies == 1 and set(fused.body_ids[fused.present].tolist()) == {0}


# ----- what a command reports -------------------------------------------------------------

def test_the_report_counts_the_frames_in_the_file(sim, tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(out)]) == 0
    report = capsys.readouterr().out
    frames = {line.split(",", 1)[0] for line in out.read_text().splitlines()[1:]}
    assert f"{len(frames):,} of" in report and "frames have an estimate" in report
    assert "s in all (reading" in report


def test_nobody_seen_is_an_error_and_writes_nothing(sim, tmp_path, capsys):
    (stream,) = read_csv(sim / "cam1.csv")
    stream.positions[:] = np.nan
    stream.states[:] = 0
    stream.body_ids[:] = -1  # a camera reporting frames with nobody in them
    path = tmp_path / "empty.skf"
    from skelfuse.io.native import write_native

    write_native(Recording.from_streams([stream]), path)
    out = tmp_path / "f.csv"
    _fails_cleanly(capsys, ["fuse", str(path), "-o", str(out)], "no camera saw anybody")
    assert not out.exists()


def test_eval_of_an_estimate_that_shares_no_time_with_the_truth_fails(sim, tmp_path, capsys):
    out = tmp_path / "f.csv"
    assert main(["fuse", str(sim / "recording.skf"), "-o", str(out)]) == 0
    lines = out.read_text().splitlines()
    shifted = [lines[0]] + [",".join([f[0], f"{float(f[1]) + 1000:.6f}", *f[2:]])
                            for f in (line.split(",") for line in lines[1:])]
    late = tmp_path / "late.csv"
    late.write_text("\n".join(shifted) + "\n")
    capsys.readouterr()
    _fails_cleanly(capsys, ["eval", str(late), "--truth", str(sim / "recording.skf")],
                   "share no time")


def test_a_skeleton_file_with_a_byte_order_mark_reads(tmp_path):
    source = shared("ntu", "S001C001P001R001A001.skeleton")
    path = tmp_path / "bom.skeleton"
    path.write_bytes(b"\xef\xbb\xbf" + source.read_bytes())
    assert read_file(path).streams()[0].equals(read_file(source, "bom").streams()[0])
