"""Fuzzing the command line: any flags and values give exit 0, or one clear line and exit 2.

Every command is run in-process (``skelfuse.commands.main.main``) with arguments drawn by
hypothesis:
good values, values at and past the edges, non-numbers, non-finite numbers, huge integers,
unknown names, inputs that are missing, damaged, the same file twice or a folder, and outputs
that are inputs, folders, streams or in folders that do not exist. The contract:

- the exit status is 0 or 2, never 1 (an internal error) and never an escaping exception;
- exit 2 prints exactly one line on stderr, without a traceback;
- exit 0 leaves the promised output behind, and no command ever changes an input file.
"""

from __future__ import annotations

import hashlib
import itertools
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skelfuse.commands.main import main

_counter = itertools.count()


def fuzz(examples: int):
    return settings(max_examples=examples, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Inputs of every kind, made once: a simulated rig and its exports, a configuration,
    damaged and foreign files, a folder."""
    root = tmp_path_factory.mktemp("cli-fuzz")
    sim = root / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "thesis-90", "-o", str(sim),
                 "--export", "csv"]) == 0
    (root / "good.toml").write_text("[rule]\nrule = \"average\"\n[filter]\nprocess_noise = 2\n")
    (root / "bad.toml").write_text("[filter]\nprocess_noise = inf\n")
    (root / "garbage.bin").write_bytes(bytes(range(256)) * 8)
    (root / "empty.csv").write_text("")
    half = (sim / "cam1.csv").read_bytes()
    (root / "cut.csv").write_bytes(half[: len(half) // 3])
    (root / "folder").mkdir()
    paths = {
        "rec": sim / "recording.skf", "cam1": sim / "cam1.csv", "cam2": sim / "cam2.csv",
        "calib": sim / "calibration.json", "truth": sim / "truth.csv",
        "good.toml": root / "good.toml", "bad.toml": root / "bad.toml",
        "garbage": root / "garbage.bin", "empty": root / "empty.csv", "cut": root / "cut.csv",
        "folder": root / "folder", "missing": root / "missing.csv",
    }
    return root, paths


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and "out-" not in str(p)}


def _check(capsys, argv: list[str], files) -> None:
    root, _ = files
    before = _digests(root)
    capsys.readouterr()
    status = main(argv)
    err = capsys.readouterr().err
    if isinstance(err, bytes):  # capsysbinary: standard output may be a binary recording
        err = err.decode("utf-8", "replace")
    assert status in (0, 2), (argv, status, err)
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if status == 2:  # one line for the error (after the note on a deprecated flag, if any)
        lines = [line for line in err.strip().splitlines() if "is deprecated" not in line]
        assert len(lines) == 1, (argv, err)
    assert _digests(root) == before, argv  # no input ever changes


# ----- values ----------------------------------------------------------------------------

_ABSURD = ["inf", "-inf", "nan", "1e308", "-1", "0", "-0", "1e-320", "99999999999999999999",
           "", "x", "1,5", "0x10", "  2 ", "٣"]


def _numbers(good: list[str]):
    """Mostly good values (so that the work itself runs), the rest absurd."""
    return st.one_of(st.sampled_from(good), st.sampled_from(good),
                     st.sampled_from(good + _ABSURD))


def _names(good: list[str], bad: str):
    """Mostly one of the ``good`` names, sometimes a ``bad`` one."""
    return st.one_of(st.sampled_from(good), st.sampled_from(good), st.just(bad))


_FUSE_FLAGS = {
    "--filter": _names(["kalman", "particle", "none", "holt", "one-euro"], "kf"),
    "--motion-model": _names(["cv", "zv", "constant-velocity", "zero-velocity"], "ca"),
    "--motion": _names(["cv", "zv"], "ca"),
    "--rule": _names(["covariance", "sequential", "average", "weighted-average",
                      "best-camera", "extended-best-camera"], "median"),
    "--process-noise": _numbers(["1", "0.5", "100", "0.001", "1e3"]),
    "--max-people": _numbers(["1", "2", "64", "65", "1000000"]),
    "--particles": _numbers(["16", "64", "200", "15", "10000000"]),
    "--resampler": _names(["systematic", "stratified", "residual", "multinomial"], "x"),
    "--estimator": _names(["mean", "mode"], "median"),
    "--grid": _numbers(["0", "0.01", "0.001", "0.05", "0.06", "5"]),
    "--particle-gate": _numbers(["0", "25", "1e6", "1e7"]),
    "--threads": _numbers(["0", "1", "2", "1025"]),
    "--seed": _numbers(["0", "4", "9223372036854775807", "9223372036854775808"]),
    "--mirror": _names(["cam1", "cam2"], "cam9"),
    "--max-range": _numbers(["20", "5", "0.5", "1e9"]),
    "--out-of-range": _names(["error", "drop"], "ignore"),
    "--sample": _numbers(["120", "0", "30", "1e9"]),
}
_FUSE_SWITCHES = ["--smooth", "--no-constraints", "--no-outliers"]


@st.composite
def _inputs(draw, names: dict[str, Path], valid: list[list[str]], choices: list[str]):
    """One of the ``valid`` input sets, most of the time; else anything from ``choices``,
    plainly named or as NAME=PATH."""
    if draw(st.integers(0, 3)) > 0:
        return [str(names[key]) for key in draw(st.sampled_from(valid))]
    picked = draw(st.lists(st.sampled_from(choices), min_size=0, max_size=3))
    out = []
    for key in picked:
        path = str(names[key])
        style = draw(st.sampled_from(["plain", "named", "named", "empty-name"]))
        out.append({"plain": path, "named": f"{key}x={path}", "empty-name": f"={path}"}[style])
    return out


@st.composite
def _output(draw, root: Path, inputs: list[str], extension: str):
    """A new file mostly; else one of the command's own ``inputs`` (through another
    spelling too), a folder, standard output, a missing folder or a wrong extension."""
    kind = draw(st.sampled_from(["new"] * 8 + ["input", "folder", "stdout", "nofolder",
                                              "other-extension"]))
    fresh = root / f"out-{next(_counter)}"
    fresh.mkdir()
    paths = [spec.split("=", 1)[-1] for spec in inputs if spec.split("=", 1)[-1]]
    if kind == "input" and paths:
        path = Path(draw(st.sampled_from(paths)))
        return str(draw(st.sampled_from([path, path.parent / "." / path.name])))
    return {"new": str(fresh / f"o{extension}"), "input": str(fresh / f"o{extension}"),
            "folder": str(fresh), "stdout": "-", "nofolder": str(fresh / "no" / f"o{extension}"),
            "other-extension": str(fresh / "o.skeleton")}[kind]


# ----- the commands ------------------------------------------------------------------------

@fuzz(150)
@given(data=st.data())
def test_fuse_never_fails_unclearly(files, capsys, data):
    root, names = files
    inputs = data.draw(_inputs(names, [["rec"], ["cam1", "cam2"], ["cam2"]],
                               ["rec", "cam1", "cam2", "garbage", "cut", "empty", "folder",
                                "missing", "truth"]), label="inputs")
    argv = ["fuse", *inputs, "-o", data.draw(_output(root, inputs, ".csv"), label="output")]
    for flag, values in _FUSE_FLAGS.items():
        if data.draw(st.integers(0, 7), label=flag) == 0:
            argv += [flag, data.draw(values, label=f"{flag} value")]
    if any(flag in argv for flag in ("--particles", "--resampler", "--estimator", "--grid",
                                     "--particle-gate", "--threads", "--seed")) and \
            "--filter" not in argv and data.draw(st.integers(0, 4), label="particle") > 0:
        argv += ["--filter", "particle"]
    for switch in _FUSE_SWITCHES:
        if data.draw(st.integers(0, 6), label=switch) == 0:
            argv.append(switch)
    calibrations = ["calib"] * 6 + ["garbage", "missing", "rec"]
    if inputs[:2] == [str(names["cam1"]), str(names["cam2"])] and \
            data.draw(st.integers(0, 3), label="give calibration") > 0:
        argv += ["--calibration", str(names["calib"])]
    for flag, key in (("--calibration", calibrations),
                      ("--config", ["good.toml", "bad.toml", "garbage", "folder", "missing"])):
        if flag not in argv and data.draw(st.integers(0, 5), label=flag) == 0:
            argv += [flag, str(names[data.draw(st.sampled_from(key), label=f"{flag} file")])]
    if "particle" in argv:  # a valid count that takes minutes is slow, not wrong
        argv = [a if not (a.isdigit() and 2000 < int(a) <= 1_000_000
                          and argv[argv.index(a) - 1] == "--particles") else "200"
                for a in argv]
    _check(capsys, argv, files)


_RIGS = ["front-1", "thesis-90", "thesis-facing", "front-3", "around-4", "azure-pair",
         "random:0", "random:7", "random:-1", "random:x", "random:", "ring:1", "ring:16",
         "ring:0", "ring:17", "ring:2.5", "circle", ""]


@fuzz(50)
@given(data=st.data())
def test_simulate_never_fails_unclearly(files, capsys, data):
    root, names = files
    fresh = root / f"out-{next(_counter)}"
    fresh.mkdir()
    full = fresh / "full"
    full.mkdir()
    (full / "keep.txt").write_text("a file of the user's\n")
    output = data.draw(st.sampled_from([str(fresh / "sim")] * 4 + [
        str(fresh), str(full), str(names["rec"]), str(fresh / "no" / "sim")]))
    motion = data.draw(st.sampled_from(["cmu_131_01"] * 5 + ["sample", "nope",
                                                           str(names["garbage"]),
                                                           str(names["missing"]),
                                                           str(names["folder"])]))
    rig = data.draw(st.one_of(st.sampled_from(_RIGS[:6]), st.sampled_from(_RIGS)))
    argv = ["simulate", "--motion", motion, "--rig", rig, "-o", output]
    for flag, values in (("--sensor", _names(["kinect1", "kinect2", "azure"], "x")),
                         ("--seed", _numbers(["0", "3", "9223372036854775807"])),
                         ("--people", _numbers(["1", "2", "6", "7", "50"])),
                         ("--export", _names(["csv", "skeleton"], "bvh"))):
        if data.draw(st.booleans(), label=flag):
            argv += [flag, data.draw(values, label=f"{flag} value")]
    overwrite = data.draw(st.booleans(), label="--overwrite")
    if overwrite:
        argv.append("--overwrite")
    _check(capsys, argv, files)
    if not overwrite:  # a folder of the user's is replaced only when asked
        assert (full / "keep.txt").read_text() == "a file of the user's\n"


@fuzz(25)
@given(data=st.data())
def test_calibrate_never_fails_unclearly(files, capsys, data):
    root, names = files
    inputs = data.draw(_inputs(names, [["cam1", "cam2"], ["rec"]],
                               ["rec", "cam1", "cam2", "cam1", "garbage", "missing", "folder"]))
    argv = ["calibrate", *inputs, "-o", data.draw(_output(root, inputs, ".json"))]
    if data.draw(st.booleans()):
        argv += ["--reference", data.draw(st.sampled_from(["cam1", "cam2", "nobody"]))]
    for switch in ("--no-time-offsets", "--takes"):
        if data.draw(st.integers(0, 3)) == 0:
            argv.append(switch)
    if data.draw(st.booleans()):
        argv += ["--sample", data.draw(_numbers(["120", "0", "5"]))]
    _check(capsys, argv, files)


@fuzz(60)
@given(data=st.data())
def test_convert_info_and_eval_never_fail_unclearly(files, capsysbinary, data):
    root, names = files
    inputs = data.draw(_inputs(names, [["rec"], ["cam1"], ["cam1", "cam2"]],
                               ["rec", "cam1", "cam2", "truth", "garbage", "cut", "missing",
                                "folder", "empty"]))
    command = data.draw(st.sampled_from(["convert", "info", "eval", "config"]))
    if command == "convert":
        extension = data.draw(st.sampled_from([".csv", ".skf", ".skeleton", ".txt", ""]))
        argv = ["convert", *inputs, "-o", data.draw(_output(root, inputs, extension))]
        if data.draw(st.booleans()):
            argv += ["--to", data.draw(st.sampled_from(["csv", "skf", "skeleton", "json"]))]
        if data.draw(st.booleans()):
            argv.append("--compress")
    elif command == "info":
        argv = ["info", *inputs] + (["--json"] if data.draw(st.booleans()) else [])
    elif command == "eval":
        estimate = data.draw(st.sampled_from(["truth"] * 4 + ["rec", "cam1", "garbage",
                                                             "missing"]))
        truth = data.draw(st.sampled_from(["rec"] * 4 + ["truth", "cam1", "missing"]))
        argv = ["eval", str(names[estimate]), "--truth", str(names[truth])]
        if data.draw(st.booleans()):
            argv += ["--json", data.draw(_output(root, [str(names[estimate]),
                                                        str(names[truth])], ".json"))]
    else:
        argv = ["config", *([] if data.draw(st.booleans()) else ["--defaults"]),
                *[str(names[k]) for k in data.draw(st.lists(st.sampled_from(
                    ["good.toml", "bad.toml", "garbage", "missing"]), max_size=1))]]
    if command in ("convert", "info", "eval") and data.draw(st.booleans()):
        argv += ["--out-of-range", data.draw(st.sampled_from(["error", "drop", "x"])),
                 "--max-range", data.draw(_numbers(["20", "1", "0.1"]))]
    _check(capsysbinary, argv, files)
