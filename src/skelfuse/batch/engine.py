"""Run a batch: every rig calibrated once, every take fused, on Dask or in this process.

:func:`run_batch` works out what is left to do (takes already done are skipped), hands the
tasks of :mod:`.tasks` to an engine, and keeps ``summary.csv`` and the progress display up
to date as results come back. The engines:

``dask`` (default)
    A ``dask.distributed`` cluster: a local one of ``workers`` processes with one thread
    each (one take in memory per worker), its scheduler and dashboard on 127.0.0.1; or a
    running cluster by address (``--scheduler tcp://HOST:8786``), whose workers must see the
    input and output folders at the same paths. Each rig's calibration is a task; each take
    is a task that depends on its rig's, so takes of a calibrated rig start while other
    rigs still calibrate. A task returns only its summary row (a few hundred bytes): the
    fused people go to disk. A worker that dies takes its task with it; Dask runs the task
    again elsewhere, and a task whose workers die three times is a failed take.
``serial``
    The same tasks one after another in this process, without Dask.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError
from .naming import Plan, Take
from .state import BatchLock, done_rows, failed_row, remove_temporary, write_summary
from .tasks import SAMPLE_SECONDS, calibrate_rig, fuse_take, rig_result

__all__ = ["ENGINES", "BatchResult", "Progress", "batch_settings", "run_batch"]

ENGINES = ("dask", "serial")
#: summary.csv is rewritten at most this often (s) while a batch runs, and at its end.
SUMMARY_EVERY = 5.0
#: The default dashboard address of a local cluster (another free port if it is taken).
DASHBOARD = "127.0.0.1:8787"


def batch_settings(config, *, output_format: str = "csv", calibration: str | None = None,
                   sample: float = SAMPLE_SECONDS, max_range: float = 20.0,
                   out_of_range: str = "error") -> dict[str, Any]:
    """What every task needs to know, as plain data (sent to the workers as it is), with
    ``key``: a digest of everything that changes a take's output, so a take done with
    other settings is fused again, and ``calibration_key`` for a rig's calibration."""
    from .. import __version__
    from ..fusion.config_file import defaults_toml

    settings = {"config": defaults_toml(config), "format": output_format,
                "calibration": None if calibration is None else os.path.abspath(calibration),
                "sample": float(sample), "max_range": float(max_range),
                "out_of_range": out_of_range, "version": __version__}
    settings["key"] = _digest(settings)
    settings["calibration_key"] = _digest({k: settings[k] for k in (
        "sample", "max_range", "out_of_range", "version")})
    return settings


def _digest(data: dict) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class BatchResult:
    """What a batch did. ``rows`` holds every take's summary row by ``rig/take``."""

    rows: dict[str, dict[str, Any]]
    done_before: int
    fused: int = 0
    failed: int = 0
    rigs: dict[str, dict[str, Any]] = field(default_factory=dict)
    seconds: float = 0.0
    cleaned: int = 0
    dashboard: str | None = None


class Progress:
    """Takes done, failed and left, with the rate and the time to go: a live bar on a
    terminal (rich), else a line every ``every`` seconds, so a log shows the work going on."""

    def __init__(self, total: int, done_before: int = 0, stream=None, every: float = 10.0):
        self.total, self.before = total, done_before
        self.done = self.failed = 0
        self.stream = sys.stderr if stream is None else stream
        self.every, self.last = every, time.monotonic()
        self.first: float | None = None
        self._bar = None
        if total and getattr(self.stream, "isatty", lambda: False)():
            with contextlib.suppress(ImportError):
                from rich.console import Console
                from rich.progress import BarColumn, TextColumn
                from rich.progress import Progress as Bar

                self._bar = Bar(TextColumn("batch"), BarColumn(), TextColumn("{task.description}"),
                                console=Console(file=self.stream), transient=False)
                self._task = self._bar.add_task(self.text(), total=total)
                self._bar.start()

    def text(self) -> str:
        """``"120 of 200 takes done, 2 failed, 78 left; 3.4 takes/s, about 23 s to go"``:
        the rate since the first take finished (a rig's calibration comes before it)."""
        finished = self.done + self.failed
        left = self.total - finished
        rate = 0.0
        if self.first is not None and finished > 1:
            elapsed = time.monotonic() - self.first
            rate = (finished - 1) / elapsed if elapsed > 0 else 0.0
        speed = f"; {rate:.3g} takes/s" if rate else ""
        eta = f", about {_duration(left / rate)} to go" if rate and left else ""
        before = f" (and {self.before:,} done before)" if self.before else ""
        return (f"{self.done:,} of {self.total:,} takes done{before}, {self.failed:,} failed, "
                f"{left:,} left{speed}{eta}")

    def update(self, ok: bool) -> None:
        if self.first is None:
            self.first = time.monotonic()
        if ok:
            self.done += 1
        else:
            self.failed += 1
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done + self.failed,
                             description=self.text())
        elif time.monotonic() - self.last >= self.every:
            self.last = time.monotonic()
            print(f"skelfuse batch: {self.text()}", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 120:
        return f"{seconds} s"
    if seconds < 7200:
        return f"{seconds // 60} min"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def _take_job(take: Take) -> dict[str, Any]:
    return {"key": take.key, "rig": take.rig, "name": take.name, "cameras": dict(take.cameras)}


def run_batch(plan: Plan, out_dir: str, settings: dict[str, Any], *, engine: str = "dask",
              workers: int | None = None, scheduler: str | None = None,
              dashboard: str | None = DASHBOARD, redo: bool = False,
              report: Callable[[str], None] | None = None,
              progress: Progress | None = None) -> BatchResult:
    """Calibrate every rig of ``plan`` and fuse every take not done yet into ``out_dir``.

    ``engine`` is ``dask`` or ``serial``; ``workers`` the local cluster's processes
    (default: one per core), ``scheduler`` a running cluster's address instead,
    ``dashboard`` the local dashboard's address (None: none). ``redo`` fuses every take
    again. ``report(line)`` hears of each rig's calibration and the dashboard's link.
    ``summary.csv`` holds a row for every take of the plan when this returns, also after
    Ctrl-C (then with the takes done so far).
    """
    if engine not in ENGINES:
        raise InputError(f"unknown engine {engine!r} (expected {' or '.join(ENGINES)})")
    report = report if report is not None else (lambda line: None)
    started = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    with BatchLock(out_dir):
        rigs = list(plan.rigs)
        cleaned = remove_temporary(out_dir, rigs)
        done = {} if redo else done_rows(plan, out_dir, settings)
        rows = dict(done)
        for key, message in plan.problems:
            rig, name = key.split("/", 1)
            rows[key] = failed_row(Take(rig, name, {}), message)
        todo = [take for take in plan.takes if take.key not in done]
        if done:
            report(f"{len(done):,} takes done before, {len(todo):,} to fuse")
        result = BatchResult(rows, len(done), cleaned=cleaned)
        _write_manifest(plan, out_dir, settings)
        summary = os.path.join(out_dir, "summary.csv")
        progress = progress if progress is not None else Progress(len(todo), len(done))
        last = time.monotonic()
        try:
            events = (iter(()) if not todo else
                      _serial(plan, todo, out_dir, settings) if engine == "serial" else
                      _dask(plan, todo, out_dir, settings, workers, scheduler, dashboard,
                            result, report))
            for kind, payload in events:
                if kind == "rig":
                    result.rigs[payload["rig"]] = payload
                    report(_rig_line(payload))
                    continue
                key = f"{payload['rig']}/{payload['take']}"
                rows[key] = payload
                ok = payload["status"] == "ok"
                result.fused += ok
                result.failed += not ok
                progress.update(ok)
                if time.monotonic() - last >= SUMMARY_EVERY:
                    write_summary(summary, rows)
                    last = time.monotonic()
        finally:
            progress.close()
            write_summary(summary, rows)
            result.cleaned += remove_temporary(out_dir, rigs)
    result.failed += len(plan.problems)
    result.seconds = time.perf_counter() - started
    return result


def _rig_line(rig: dict[str, Any]) -> str:
    status = rig["status"]
    if status == "calibrated":
        return (f"rig {rig['rig']}: calibrated {', '.join(rig['cameras'])} from "
                f"{rig['takes']} takes in {rig['seconds']:.1f} s (verdict {rig['verdict']})")
    if status == "reused":
        return f"rig {rig['rig']}: its calibration from before is used"
    if status == "given":
        return f"rig {rig['rig']}: fused with {rig['path']}"
    if status == "none":
        return f"rig {rig['rig']}: no take has two cameras; each is fused in its own frame"
    return f"rig {rig['rig']}: calibration failed: {rig['error']}"


def _write_manifest(plan: Plan, out_dir: str, settings: dict[str, Any]) -> None:
    """``batch.json``: what the folder holds was made from what, with which settings."""
    from ..io.atomic import atomic_write_text

    manifest = {"input": plan.root, "scheme": plan.scheme, "rigs": len(plan.rigs),
                "takes": len(plan.takes), "settings": settings,
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    atomic_write_text(os.path.join(out_dir, "batch.json"), json.dumps(manifest, indent=1) + "\n")


def _rig_jobs(plan: Plan, todo: list[Take]
              ) -> list[tuple[str, list[dict[str, Any]], list[Take]]]:
    """``(rig, all its takes, its takes to do)`` for each rig with a take to do (a rig
    calibrates from every take it has)."""
    left: dict[str, list[Take]] = {}
    for take in todo:
        left.setdefault(take.rig, []).append(take)
    return [(rig, [_take_job(t) for t in plan.rigs[rig].takes], left[rig]) for rig in plan.rigs
            if rig in left]


def _serial(plan: Plan, todo: list[Take], out_dir: str, settings: dict[str, Any]
            ) -> Iterator[tuple[str, dict[str, Any]]]:
    _warm(settings["config"])
    for rig, takes, left in _rig_jobs(plan, todo):
        calibrated = calibrate_rig(rig, takes, out_dir, settings)
        yield "rig", calibrated
        for take in left:
            yield "take", fuse_take(_take_job(take), calibrated, out_dir, settings)


def _warm(config_text: str, note=None) -> bool:
    """Compile (or load) the fusion kernels before the first take: on a worker, so no
    take's time holds them."""
    from ..fusion.config_file import config_from_toml
    from ..fusion.warmup import warm_up

    return warm_up(config_from_toml(config_text), note=note).compiled


def _client(workers: int | None, scheduler: str | None, dashboard: str | None):
    """A Dask client: of the cluster at ``scheduler``, else of a new local one."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise InputError("skelfuse batch runs on Dask, which is not installed: pip install "
                         "'skelfuse[batch]' (or use --engine serial)") from None
    for name in ("distributed", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as error:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {error}") \
                from None
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, host="127.0.0.1", dashboard_address=dashboard,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _dask(plan: Plan, todo: list[Take], out_dir: str, settings: dict[str, Any],
          workers: int | None, scheduler: str | None, dashboard: str | None,
          result: BatchResult, report: Callable[[str], None]
          ) -> Iterator[tuple[str, dict[str, Any]]]:
    import importlib.util

    from dask.distributed import as_completed

    client, cluster = _client(workers, scheduler, dashboard)
    try:
        link = client.dashboard_link if (dashboard or scheduler) else None
        if link and importlib.util.find_spec("bokeh") is not None:
            result.dashboard = link
            report(f"dashboard: {link}")
        try:
            client.run(_warm, settings["config"])  # every worker loads the kernels once
        except Exception as error:
            raise InputError(f"the Dask workers cannot run skelfuse ({type(error).__name__}: "
                             f"{error}): install the same skelfuse on every worker") from None
        # each rig's calibration, then its takes: Dask runs tasks in the order given when
        # it can, so the first takes finish while later rigs still calibrate
        futures, meta = [], {}
        for rig, takes, left in _rig_jobs(plan, todo):
            calibrated = client.submit(calibrate_rig, rig, takes, out_dir, settings,
                                       key=f"calibrate-{rig}", pure=False)
            meta[calibrated.key] = ("rig", rig)
            futures.append(calibrated)
            for take in left:
                future = client.submit(fuse_take, _take_job(take), calibrated, out_dir,
                                       settings, key=f"fuse-{take.key}", pure=False)
                meta[future.key] = ("take", take)
                futures.append(future)
        for future in as_completed(futures):
            kind, what = meta[future.key]
            if future.status == "finished":
                yield kind, future.result()
            else:
                error = _lost(future.exception(), future.key)
                yield kind, (rig_result(what, status="failed", error=error)
                             if kind == "rig" else failed_row(what, error))
            future.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _lost(error: BaseException | None, key: str) -> str:
    """A task's failure as the summary says it (tasks report bad data themselves: this is
    a lost worker, or the task of the rig a take depends on)."""
    name = type(error).__name__
    task = getattr(error, "task", None)
    where = "it" if task in (None, key) else f"the rig's calibration ({task})"
    if name == "KilledWorker":
        return (f"every worker that ran {where} died (out of memory, or a crash), "
                "3 times")
    return f"{name}: {error}" + ("" if where == "it" else f" (in {where})")
