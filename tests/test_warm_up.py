"""The first run: a command that compiles says so once, with the seconds so far; one that
only loads the kernels says nothing; compile time stays out of frames per second; and the
commands that do not fuse never load the kernels."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time

import pytest

from conftest import simulate_folder
from skelfuse.commands.compiling import COMPILING, CompileNote
from skelfuse.commands.main import main
from skelfuse.fusion import warmup
from skelfuse.fusion.config import FusionConfig
from skelfuse.model.calibration import Calibration
from skelfuse.pipeline.offline import FuseResult

PARTICLE = FusionConfig().with_changes(filter={"kind": "particle"})


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    return simulate_folder(tmp_path_factory, "front-3")


def _fuse_args(sim, output) -> list[str]:
    return ["fuse", *(str(sim / f"cam{i}.csv") for i in (1, 2, 3)), "--calibration",
            str(sim / "calibration.json"), "-o", str(output)]


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_compiling_is_said_once_then_a_line_every_interval_off_a_terminal():
    stream = io.StringIO()
    with CompileNote("fuse", stream, interval=0.05):
        time.sleep(0.28)
    lines = stream.getvalue().splitlines()
    assert lines[0] == f"skelfuse fuse: {COMPILING}"
    assert sum(COMPILING in line for line in lines) == 1
    assert 3 <= len(lines[1:]) <= 6
    assert all(line.startswith("skelfuse fuse: compiling, ") and line.endswith(" s so far")
               for line in lines[1:])


def test_on_a_terminal_compiling_is_one_line_that_ends_with_the_seconds_taken():
    stream = _Terminal()
    with CompileNote("demo", stream, refresh=0.05):
        time.sleep(0.28)
    text = stream.getvalue()
    assert text.startswith(f"skelfuse demo: {COMPILING}") and text.endswith(" s\n")
    assert text.count("\n") == 1 and text.count("\r") >= 2  # rewritten in place


def test_the_note_is_entered_only_when_the_kernels_compile(monkeypatch):
    entered = []

    class Note:
        def __enter__(self):
            entered.append(True)

        def __exit__(self, *exc):
            return None

    warm = warmup.warm_up(FusionConfig(), PARTICLE, note=Note())  # warm: loaded at start
    assert entered == [] and not warm.compiled and warm.seconds < 1.0
    monkeypatch.setattr(warmup, "needs_compiling", lambda *configs: True)
    warmup.warm_up(FusionConfig(), PARTICLE, note=Note())
    assert entered == [True]


def test_whether_a_run_will_compile_is_read_from_numbas_cache(tmp_path):
    """Here every kernel is in memory (the session compiled them); a fresh process with
    the same cache loads them; a process with an empty cache folder would compile."""
    assert not warmup.needs_compiling(FusionConfig(), PARTICLE)
    code = ("from skelfuse.fusion.config import FusionConfig; "
            "from skelfuse.fusion.warmup import needs_compiling; "
            "print(needs_compiling(FusionConfig(), "
            "FusionConfig().with_changes(filter={'kind': 'particle'})))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    answers = []
    for extra in ({}, {"NUMBA_CACHE_DIR": str(tmp_path / "empty")}):
        done = subprocess.run([sys.executable, "-c", code], env={**env, **extra},
                              capture_output=True, text=True, timeout=120, check=True)
        answers.append(done.stdout.strip())
    assert answers == ["False", "True"]


def test_a_fuse_that_loads_the_kernels_says_nothing_of_compiling(sim, tmp_path):
    done = subprocess.run([sys.executable, "-m", "skelfuse", *_fuse_args(sim, tmp_path / "f.csv")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "compiling" not in done.stderr and "compiling" not in done.stdout
    assert "frames/s" in done.stdout


def test_compile_time_stays_out_of_frames_per_second():
    seconds = {"read": 1.0, "calibrate": 0.0, "compile": 60.0, "fuse": 1.0, "total": 62.0}
    result = FuseResult(Calibration({}), False, ["a", "b"], 2000, 2000, 1, seconds, True)
    assert result.timing() == ("62.0 s in all (reading 1.0, compiling 60.0, fusing and "
                               "writing 1.0 s; 1,000 frames/s)")
    loaded = FuseResult(Calibration({}), False, ["a", "b"], 2000, 2000, 1,
                        {**seconds, "compile": 0.5, "total": 2.5}, False)
    assert "loading the kernels 0.5, fusing" in loaded.timing()
    assert loaded.timing().endswith("; 1,000 frames/s)")


def test_fuse_reports_its_stages_in_process(sim, tmp_path, capsys):
    assert main(_fuse_args(sim, tmp_path / "f.csv")) == 0
    captured = capsys.readouterr()
    assert "compiling" not in captured.err
    assert "s in all (reading " in captured.out and "frames/s" in captured.out


def test_commands_that_do_not_fuse_never_load_the_kernels(sim, tmp_path):
    code = f"""
import sys
from skelfuse.commands.main import main
sim = {str(sim)!r}
cams = [f"{{sim}}/cam{{i}}.csv" for i in (1, 2, 3)]
for argv in (["simulate", "--motion", "cmu_131_01", "--rig", "front-1",
              "-o", {str(tmp_path / "s")!r}],
             ["calibrate", *cams, "-o", {str(tmp_path / "c.json")!r}],
             ["info", cams[0]],
             ["convert", cams[0], "-o", {str(tmp_path / "c.skf")!r}],
             ["eval", f"{{sim}}/truth.csv", "--truth", f"{{sim}}/recording.skf"]):
    assert main(argv) == 0, argv
print(sorted(m for m in sys.modules if m == "numba" or m.startswith("skelfuse.fusion.kernel")))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"
    assert "compiling" not in done.stderr


def test_a_cached_kalman_loop_does_not_count_for_the_particle_filter():
    """The tick loop is compiled once for the Kalman filter and once for the particle
    filter: each configuration looks for its own in the cache, so a particle run after a
    Kalman one still says that it compiles."""
    from skelfuse.fusion import warmup
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.fusion.kernel import ticks

    kalman = FusionConfig()
    particle = kalman.with_changes(filter={"kind": "particle"})
    warmup.warm_up(kalman, particle)
    signatures = list(ticks.fuse_ticks.overloads)
    kalman_wants = [warmup._signature_wanted(ticks.fuse_ticks, kalman, s) for s in signatures]
    particle_wants = [warmup._signature_wanted(ticks.fuse_ticks, particle, s)
                      for s in signatures]
    assert any(kalman_wants) and any(particle_wants)
    # no compiled loop serves both
    assert not any(a and b for a, b in zip(kalman_wants, particle_wants, strict=True))


class _Child:
    """A stand-in for the compiling child process: ``wait`` records when it was waited
    for."""

    def __init__(self, log: list, config) -> None:
        self.log, self.config, self.returncode = log, config, None

    def wait(self):
        self.log.append(("waited", self.config.filter.kind))
        self.returncode = 0
        return 0

    def poll(self):
        return self.returncode

    def kill(self) -> None:
        self.log.append(("killed", self.config.filter.kind))


def _orchestration(monkeypatch, cores: int, compiling: set[str], start=True) -> list:
    """What warm_up does, with compiling and the child processes replaced by a log."""
    log: list = []
    monkeypatch.setattr(warmup, "_cores", lambda: cores)
    monkeypatch.setattr(warmup, "needs_compiling",
                        lambda *configs: any(c.filter.kind in compiling for c in configs))

    def child(config):
        log.append(("child", config.filter.kind))
        return _Child(log, config) if start else None

    monkeypatch.setattr(warmup, "_compile_in_child", child)
    monkeypatch.setattr(warmup, "_fuse_one_tick",
                        lambda config: log.append(("here", config.filter.kind)))
    warmup.warm_up(FusionConfig(), PARTICLE)
    return log


def test_two_loops_that_compile_are_compiled_side_by_side_on_two_cores(monkeypatch):
    """The particle loop compiles in a child while this process compiles the Kalman loop;
    it is loaded here only after the child has put it in the cache."""
    log = _orchestration(monkeypatch, 2, {"kalman", "particle"})
    assert log == [("child", "particle"), ("here", "kalman"), ("waited", "particle"),
                   ("here", "particle")]


def test_one_core_a_cached_loop_or_a_child_that_cannot_start_compile_here(monkeypatch):
    assert _orchestration(monkeypatch, 1, {"kalman", "particle"}) == [
        ("here", "kalman"), ("here", "particle")]
    assert _orchestration(monkeypatch, 2, {"particle"}) == [
        ("here", "kalman"), ("here", "particle")]  # one to compile: nothing to share
    assert _orchestration(monkeypatch, 2, {"kalman", "particle"}, start=False) == [
        ("child", "particle"), ("here", "kalman"), ("here", "particle")]


def test_the_compiling_child_reads_its_configuration_and_exits_cleanly():
    """The real child, on kernels the suite has cached (so it only loads them): the
    configuration reaches it as TOML, a changed one included, and it exits 0."""
    config = PARTICLE.with_changes(particles={"count": 300}, filter={"process_noise": 2.0})
    child = warmup._compile_in_child(config)
    assert child is not None
    assert child.wait(120) == 0
