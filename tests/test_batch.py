"""skelfuse batch on whole folders of takes: simulated takes in the NTU RGB+D and
Northwestern-UCLA namings (with their ground truth), the shared real files, on Dask and
serially; resuming, bad takes, and a worker killed mid-batch."""

from __future__ import annotations

import csv
import os
import re
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from conftest import shared
from skelfuse.commands.main import main
from skelfuse.evaluation.metrics import rigid_mpjpe_mm
from skelfuse.evaluation.report import read_estimate
from skelfuse.io.calibration import read_calibration

pytest.importorskip("dask.distributed", reason="skelfuse[batch] (Dask) is not installed")

#: The fused takes lie this close (mm, MPJPE after one rigid alignment) to the simulator's
#: truth: the rig calibrated from the takes, each take fused with it (the single-recording
#: figures in the README are 25-45 mm for three Kinect v2 cameras).
TRUTH_MM = 60.0


def _summary(out: Path) -> list[dict[str, str]]:
    with open(out / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def _fused_files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.glob("*/*.csv"))}


def _hidden(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob(".*")
                  if p.name != ".skelfuse-batch.lock")


@pytest.fixture(scope="module")
def ntu(tmp_path_factory) -> tuple[Path, Path]:
    """Two setups of three Kinect v2 cameras, four takes each, as NTU .skeleton files;
    and the folder of their ground truth."""
    root = tmp_path_factory.mktemp("ntu") / "sim"
    assert main(["simulate", "--dataset", "ntu", "--motion", "cmu_131_01", "--rigs", "2",
                 "--takes", "4", "--seconds", "5", "-o", str(root)]) == 0
    return root / "takes", root / "truth"


@pytest.fixture(scope="module")
def serial_run(ntu, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("serial") / "out"
    assert main(["batch", str(ntu[0]), "-o", str(out), "--engine", "serial"]) == 0
    return out


def test_every_take_is_fused_close_to_the_truth_with_its_rig_calibrated_once(ntu, serial_run):
    _, truth = ntu
    rows = _summary(serial_run)
    assert [(r["rig"], r["take"]) for r in rows] == [
        (f"S00{s}", f"S00{s}P001R001A00{a}") for s in (1, 2) for a in (1, 2, 3, 4)]
    for row in rows:
        assert row["status"] == "ok" and row["error"] == ""
        assert row["cameras"] == "C001 C002 C003"
        assert int(row["frames"]) == 150 and row["people"] == "1"
        assert row["calibration"] == "rig"
        residuals = dict(pair.split("=") for pair in row["residual_mm"].split())
        assert sorted(residuals) == ["C001", "C002", "C003"]
        assert all(0 < float(v) < 60 for v in residuals.values())
        assert row["verdict"] == "good"
        fused = read_estimate(serial_run / row["output"])
        error = rigid_mpjpe_mm(fused, read_estimate(truth / f"{row['take']}.csv"))
        assert error < TRUTH_MM, (row["take"], error)
    for rig in ("S001", "S002"):
        calibration = (serial_run / rig / "calibration.json").read_text()
        assert '"takes": [' in calibration and "S001P001R001A004" in (
            serial_run / "S001" / "calibration.json").read_text()
    assert _hidden(serial_run) == []


def test_a_batch_take_is_what_fuse_gives_with_its_calibration(ntu, serial_run, tmp_path):
    """One code path: the take's files fused by skelfuse fuse with the calibration the
    batch wrote for the take give the same bytes."""
    takes, _ = ntu
    name = "S002P001R001A003"
    inputs = [f"C00{c}={takes / f'S002C00{c}P001R001A003.skeleton'}" for c in (1, 2, 3)]
    out = tmp_path / "fused.csv"
    assert main(["fuse", *inputs, "--calibration",
                 str(serial_run / "S002" / f"{name}.calibration.json"), "-o", str(out)]) == 0
    assert out.read_bytes() == (serial_run / "S002" / f"{name}.csv").read_bytes()


def test_dask_gives_the_serial_bytes_and_a_second_run_has_nothing_to_do(ntu, serial_run,
                                                                      tmp_path, capsys):
    takes, _ = ntu
    out = tmp_path / "out"
    assert main(["batch", str(takes), "-o", str(out), "--workers", "2", "--no-dashboard"]) == 0
    assert _fused_files(out) == _fused_files(serial_run)
    strip = [{k: v for k, v in row.items() if k != "seconds"} for row in _summary(out)]
    assert strip == [{k: v for k, v in row.items() if k != "seconds"}
                     for row in _summary(serial_run)]
    capsys.readouterr()
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*/*.csv")}
    assert main(["batch", str(takes), "-o", str(out), "--workers", "2", "--no-dashboard"]) == 0
    assert "8 of 8 takes fused (8 done before)" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/*.csv")} == stamps
    assert len(_summary(out)) == 8


def test_resume_fuses_only_what_changed_and_redo_everything(ntu, serial_run, tmp_path,
                                                           capsys):
    takes, out = tmp_path / "takes", tmp_path / "out"
    shutil.copytree(ntu[0], takes)  # (copies keep their times: the same inputs)
    shutil.copytree(serial_run, out)
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial"]) == 0
    assert "8 of 8 takes fused (8 done before)" in capsys.readouterr().out
    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("*/*.csv")}
    changed = takes / "S001C002P001R001A002.skeleton"
    changed.write_bytes(changed.read_bytes())  # a new modification time: fused again
    time.sleep(0.01)
    capsys.readouterr()
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial"]) == 0
    assert "(7 done before)" in capsys.readouterr().out
    now = {p.name: p.stat().st_mtime_ns for p in out.glob("*/*.csv")}
    assert [name for name in now if now[name] != stamps[name]] == ["S001P001R001A002.csv"]
    # other fusion settings: every take again, the rigs' calibrations reused
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial", "--rule",
                 "average"]) == 0
    captured = capsys.readouterr()
    assert "(and" not in captured.err and "done before" not in captured.out
    assert "its calibration from before is used" in captured.err
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial", "--rule",
                 "average", "--redo"]) == 0
    assert "done before" not in capsys.readouterr().out


def test_a_bad_take_is_listed_and_the_batch_goes_on(ntu, serial_run, tmp_path, capsys):
    takes = tmp_path / "takes"
    shutil.copytree(ntu[0], takes)
    broken = takes / "S001C003P001R001A002.skeleton"
    broken.write_bytes(broken.read_bytes()[: broken.stat().st_size // 2])  # truncated
    (takes / "S002C002P001R001A004.skeleton").unlink()  # a take that lost a camera
    (takes / "S002C002P001R001A001.csv").write_text("frame,time\n")  # C002 named twice
    out = tmp_path / "out"
    for rig in ("S001", "S002"):  # the rigs' calibrations from before, to save the time
        (out / rig).mkdir(parents=True)
        shutil.copy(serial_run / rig / "calibration.json", out / rig)
    assert main(["batch", str(takes), "-o", str(out), "--workers", "2", "--dashboard",
                 "127.0.0.1:0"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"^skelfuse batch: dashboard: http://127\.0\.0\.1:\d+/status$", err, re.M)
    assert "6 of 8 takes fused, 2 failed" in err and "summary.csv" in err.splitlines()[-1]
    rows = {r["take"]: r for r in _summary(out)}
    assert len(rows) == 8
    bad = rows["S001P001R001A002"]
    assert bad["status"] == "failed" and str(broken) in bad["error"]
    assert len(bad["error"].splitlines()) == 1 and "Traceback" not in bad["error"]
    assert not (out / "S001" / "S001P001R001A002.csv").exists()
    twin = rows["S002P001R001A001"]
    assert twin["status"] == "failed" and "camera C002 has two files" in twin["error"]
    lost = rows["S002P001R001A004"]  # its clock offsets are the calibration's still
    assert lost["status"] == "ok" and lost["cameras"] == "C001 C003"
    assert lost["calibration"] == "rig" and lost["verdict"] == "good"
    assert sum(r["status"] == "ok" for r in rows.values()) == 6
    broken.write_bytes((ntu[0] / broken.name).read_bytes())  # mended: fused on the next run
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial"]) == 2
    assert _summary(out)[1]["status"] == "ok"


def test_a_worker_killed_mid_batch_leaves_every_take_done_once(ntu, serial_run, tmp_path,
                                                              capsys):
    """The fault test: a worker process of a running cluster (--scheduler) is killed
    (SIGKILL) while the batch runs. Dask runs its task again on a worker it starts in its
    place; every take ends up done, exactly once, with the serial run's bytes, and no
    partial file is left."""
    from dask.distributed import Client, LocalCluster

    takes, _ = ntu
    out = tmp_path / "out"
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None)
    client = Client(cluster)
    killed: list[int] = []
    try:
        pids = sorted(client.run(os.getpid).values())

        def kill_when_started() -> None:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                if any(out.glob("*/*.result.json")):  # the rigs calibrated, takes under way
                    os.kill(pids[0], signal.SIGKILL)
                    killed.append(len(list(out.glob("*/*.result.json"))))
                    return
                time.sleep(0.005)

        watcher = threading.Thread(target=kill_when_started, daemon=True)
        watcher.start()
        assert main(["batch", str(takes), "-o", str(out), "--scheduler",
                     cluster.scheduler_address]) == 0
        watcher.join(5)
        alive = sorted(client.run(os.getpid).values())
    finally:
        client.close()
        cluster.close()
    assert killed and killed[0] < 8, "the worker was killed before the last take"
    assert pids[0] not in alive
    rows = _summary(out)
    assert [r["take"] for r in rows] == [r["take"] for r in _summary(serial_run)]
    assert all(r["status"] == "ok" for r in rows), rows
    assert "8 of 8 takes fused, 0 failed" in capsys.readouterr().out
    assert _fused_files(out) == _fused_files(serial_run)
    assert len(list(out.glob("*/*.result.json"))) == 8
    assert _hidden(out) == []


@pytest.mark.parametrize("sample", [0, 10])
def test_nwucla_takes_are_each_timed_against_the_rig(tmp_path, sample, capsys):
    """Northwestern-UCLA views were cut separately: each take's clocks differ, so each take
    has its own offsets, from the rig's calibration when the take was one of the takes it
    calibrated from, else found for it against the rig's poses (re-timed). Written as .skf
    this time."""
    assert main(["simulate", "--dataset", "nwucla", "--motion", "cmu_131_01", "--rigs", "1",
                 "--takes", "4", "--seed", "3", "-o", str(tmp_path / "sim")]) == 0
    takes, truth = tmp_path / "sim" / "takes", tmp_path / "sim" / "truth"
    out = tmp_path / "out"
    assert main(["batch", str(takes), "-o", str(out), "--engine", "serial", "--format",
                 "skf", "--sample", str(sample)]) == 0
    rows = _summary(out)
    assert [r["take"] for r in rows] == ["a01_s01_e00", "a02_s01_e00", "a03_s01_e00",
                                         "a04_s01_e00"]
    assert [r["calibration"] for r in rows] == (
        # all four takes, or two of them (6 s each: 10 s needs two): the first and the last
        ["rig"] * 4 if sample == 0 else ["rig", "rig, re-timed", "rig, re-timed", "rig"])
    assert main(["info", str(out / rows[0]["output"])]) == 0
    assert "fused people: 180 frames, 1 person(s), kinect_v1" in capsys.readouterr().out
    for row in rows:
        assert row["status"] == "ok" and row["output"].endswith(".skf")
        fused = read_estimate(out / row["output"])
        found = read_calibration(out / "s01" / f"{row['take']}.calibration.json").cameras
        true = read_calibration(truth / f"{row['take']}.calibration.json").cameras
        # the fused world clock is the reference camera's: on the simulator's clock, each
        # camera's offset from it is its true one less the reference's, within half a frame
        # (16.7 ms): the benchmark's largest errors are 9 ms (calibrated) and 16 ms (re-timed)
        shift = true["v01"].time_offset
        for camera in ("v02", "v03"):
            error = found[camera].time_offset - (true[camera].time_offset - shift)
            assert abs(error) < 1 / 60, (row["take"], camera, error)
        fused.timestamps += shift
        error = rigid_mpjpe_mm(fused, read_estimate(truth / f"{row['take']}.csv"))
        assert error < TRUTH_MM, (row["take"], error)


def test_the_shared_real_takes(tmp_path):
    """Real files: the NTU RGB+D takes (one camera each, so each in its own frame, as
    skelfuse fuse does it) and nine Northwestern-UCLA triplets (their subject's rig
    calibrated from them, every take fused)."""
    ntu, nwucla = shared("ntu"), shared("nw_ucla")
    takes = tmp_path / "takes"
    shutil.copytree(ntu, takes / "ntu")
    for path in sorted(nwucla.glob("a0[56]_s01_e0[0-4]_v0*.json"))[:27]:
        shutil.copy(path, takes / path.name)
    out = tmp_path / "ntu-out"
    assert main(["batch", str(takes / "ntu"), "-o", str(out), "--engine", "serial"]) == 0
    rows = _summary(out)
    assert len(rows) == 7 and all(r["status"] == "ok" for r in rows)
    assert all(r["calibration"] == "own frame" and r["verdict"] == "single camera"
               for r in rows)
    single = tmp_path / "single.csv"
    assert main(["fuse", str(ntu / "S001C003P008R002A058.skeleton"), "-o", str(single)]) == 0
    fused = (out / "S001" / "S001P008R002A058.csv").read_bytes()
    assert fused == single.read_bytes()
    out = tmp_path / "nwucla-out"
    assert main(["batch", str(takes), "-o", str(out), "--scheme", "nwucla", "--engine",
                 "serial"]) == 0
    rows = _summary(out)
    assert len(rows) == 9 and all(r["status"] == "ok" for r in rows)
    assert all(r["cameras"] == "v01 v02 v03" and int(r["frames"]) > 20 for r in rows)
    # the real views agree with the fused people to within a typical tracker's spread
    worst = sorted(float(r["worst_residual_mm"]) for r in rows)
    assert worst[len(worst) // 2] < 150, worst


def test_simulate_makes_a_dataset_of_takes(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--dataset", "nwucla", "--motion", "cmu_131_01", "--rigs", "2",
                 "--takes", "2", "--seconds", "2", "-o", str(out)]) == 0
    assert "2 takes in each of 2 rigs (front-3, ring:3) with kinect1 cameras" in (
        capsys.readouterr().out)
    assert sorted(p.name for p in (out / "takes").iterdir()) == [
        f"a0{a}_s0{s}_e00_v0{v}.csv" for a in (1, 2) for s in (1, 2) for v in (1, 2, 3)]
    assert sorted(p.name for p in (out / "truth").iterdir()) == sorted(
        f"a0{a}_s0{s}_e00.{ext}" for a in (1, 2) for s in (1, 2)
        for ext in ("csv", "calibration.json"))
    assert main(["batch", str(out / "takes"), "-o", str(tmp_path / "b"), "--dry-run"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 4
    for flags, message in ((["--rig", "front-3"], "--rig does not go with --dataset"),
                           (["--sensor", "azure"], "--sensor does not go with --dataset"),
                           (["--takes", "0"], "--takes: must be from 1")):
        assert main(["simulate", "--dataset", "ntu", "--motion", "cmu_131_01", *flags, "-o",
                     str(tmp_path / "x")]) == 2
        assert message in capsys.readouterr().err
    assert main(["simulate", "--motion", "cmu_131_01", "-o", str(tmp_path / "y")]) == 2
    assert "--rig is needed" in capsys.readouterr().err
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "front-1", "--takes", "3",
                 "-o", str(tmp_path / "y")]) == 2
    assert "go with --dataset" in capsys.readouterr().err


def test_ctrl_c_keeps_what_is_done_and_the_next_run_goes_on(ntu, serial_run, tmp_path):
    """SIGINT while takes are being fused: the batch stops with status 130, summary.csv
    lists the takes done so far, no partial file is left, and the same command again
    fuses only the rest, to the serial run's bytes."""
    import subprocess
    import sys

    takes, _ = ntu
    out = tmp_path / "out"
    for rig in ("S001", "S002"):  # calibrated before, so that takes start at once
        (out / rig).mkdir(parents=True)
        shutil.copy(serial_run / rig / "calibration.json", out / rig)
    command = [sys.executable, "-m", "skelfuse", "batch", str(takes), "-o", str(out),
               "--engine", "serial"]
    child = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    deadline = time.monotonic() + 120
    while len(list(out.glob("*/*.result.json"))) < 2 and time.monotonic() < deadline:
        time.sleep(0.005)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err
    assert "run the same command again" in err
    done = [r for r in _summary(out) if r["status"] == "ok"]
    assert 2 <= len(done) < 8
    assert _hidden(out) == []
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    # (a take whose result file was written as the signal came counts as done, too)
    before = int(re.search(r"8 of 8 takes fused \((\d) done before\)", finished.stdout)[1])
    assert len(done) <= before < 8
    assert _fused_files(out) == _fused_files(serial_run)
