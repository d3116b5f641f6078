"""``skelfuse live``: the hub. Camera streams in, fused people out, on a deadline.

One thread finds streams (:class:`_Discovery`: it may wait on the network); the hub's own
loop (:meth:`Hub.run`) never does. Every few milliseconds the loop

1. admits the cameras discovery opened (refusing a second stream of one device, a stream
   skelfuse cannot read, a camera the calibration lacks: one warning line each);
2. reads every camera's new samples, puts them on the hub's clock with the transport's
   clock offset (clock synchronisation only), drops those more than a second off, and pushes
   them into the :class:`~skelfuse.sync.synchroniser.Synchroniser` (or, while the hub
   calibrates, into the calibration's frames);
3. marks a camera lost after :data:`~skelfuse.live.cameras.STALL` seconds of silence (a
   dead or frozen node says nothing; the synchroniser then stops waiting for it);
4. fuses every tick that is due (every live camera delivered, or the deadline passed)
   with ``Fuser.step``, the offline code path, and hands the fused frame to each sink;
5. once a second, reports the status.

The recorder, when there is one, gets every frame as received and the tick table, so
``skelfuse fuse`` on the recording gives exactly what the hub published.
"""

from __future__ import annotations

import itertools
import math
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..fusion.config import FusionConfig
from ..model.calibration import Calibration
from ..model.frames import CameraFrame, FusedFrame
from ..model.skeletons import get_skeleton, joint_mapping
from ..sinks.base import Sink
from ..sync.synchroniser import MAX_FRAMES, Synchroniser
from .cameras import STALL, HubCamera
from .layout import StreamLayout, parse_layout
from .transport import Found, Transport

__all__ = ["Hub", "HubOptions"]

#: Seconds between the loop's passes: a frame waits at most this long to be read.
POLL = 0.010
#: Seconds between deadline checks while no frame arrives.
DUE_EVERY = 0.005
#: Body slots of a camera the calibration names but the hub has not seen when it starts.
UNSEEN_SLOTS = 6
#: The name of the hub's fused stream, never taken for a camera unless named.
FUSED_NAME = "skelfuse"
#: Seconds between discovery passes.
DISCOVER_EVERY = 0.25


@dataclass
class HubOptions:
    """What the hub does (the ``skelfuse live`` flags).

    Attributes
    ----------
    calibration:
        The cameras' extrinsics (and clock offsets of replayed recordings); None: calibrate
        live first, for ``calibrate_for`` seconds.
    cameras:
        Stream names to use; empty: every MoCap stream (that the calibration knows).
    rate:
        Fused ticks per second.
    deadline:
        Seconds after a tick's time at which it is fused whoever is missing.
    duration:
        Seconds to run (None: until stopped).
    stall:
        Seconds of silence after which a camera is lost.
    wait:
        Seconds the hub waits, after its first camera, for the rest of the calibration's
        before it starts fusing (cameras found later join the running fusion).
    config:
        The fusion parameters.
    """

    calibration: Calibration | None = None
    cameras: Sequence[str] = ()
    rate: float = 30.0
    deadline: float = 0.04
    duration: float | None = None
    stall: float = STALL
    wait: float = 1.0
    calibrate_for: float = 60.0
    config: FusionConfig = field(default_factory=FusionConfig)


class _Discovery(threading.Thread):
    """Finds streams and opens them, off the hub's loop: what is ready goes on ``ready``."""

    def __init__(self, transport: Transport, wanted: Callable[[Found], bool]) -> None:
        super().__init__(name="skelfuse-discovery", daemon=True)
        self.transport, self.wanted = transport, wanted
        self.ready: queue.Queue = queue.Queue()
        self.seen: set[str] = set()
        self.stopping = threading.Event()

    def run(self) -> None:
        while not self.stopping.is_set():
            for found in self.transport.discover():
                if found.uid in self.seen or not self.wanted(found):
                    continue
                self.seen.add(found.uid)
                # opening waits (the description, the first clock estimate): in parallel
                threading.Thread(target=self._open, args=(found,), daemon=True,
                                 name=f"skelfuse-open-{found.name}").start()
            self.stopping.wait(DISCOVER_EVERY)

    def _open(self, found: Found) -> None:
        try:
            inlet = self.transport.open(found)
        except OSError as error:
            self.seen.discard(found.uid)  # gone before it opened: try again later
            self.ready.put((found, None, str(error)))
            return
        if self.stopping.is_set():
            inlet.close()
            return
        self.ready.put((found, inlet, None))


class Hub:
    """The live fusion of every camera stream ``transport`` finds (see the module).

    ``sinks`` get the fused frames (opened when fusion starts, closed at the end);
    ``recorder`` (a :class:`~skelfuse.live.recorder.LiveRecorder` factory: called with the
    camera list, calibration, config and fused skeleton once they are known) records;
    ``say(text)`` reports events (one line each) and ``events(dict)`` gets them as data;
    ``status(snapshot)`` gets the status dict once a second; ``on_calibrated(calibration)``
    is told of a live calibration, ``on_open(sink)`` of each sink once it is open;
    ``on_tick(time, frameset)`` of each tick's camera frames just before they are fused (a
    viewer: it must return at once). :meth:`retune` changes the running fusion's
    configuration from any thread.
    """

    def __init__(self, transport: Transport, options: HubOptions, sinks: Sequence[Sink] = (),
                 *, recorder=None, say: Callable[[str], None] | None = None,
                 status: Callable[[dict], None] | None = None,
                 events: Callable[[dict], None] | None = None,
                 on_calibrated: Callable[[Calibration], None] | None = None,
                 on_open: Callable[[Sink], None] | None = None,
                 on_tick: Callable[[float, dict], None] | None = None) -> None:
        self.transport, self.options, self.sinks = transport, options, list(sinks)
        self._make_recorder, self.recorder = recorder, None
        self.say = say or (lambda text: None)
        self._status, self._events = status, events
        self._on_calibrated, self._on_open, self._on_tick = on_calibrated, on_open, on_tick
        self._retunes: queue.Queue = queue.Queue()
        self.calibration = options.calibration
        self.cameras: dict[str, HubCamera] = {}  # by device key
        self.fuser = None
        self.sync: Synchroniser | None = None
        self._warned: set[str] = set()
        self._index: dict[int, int] = {}  # id(frame) -> its index in the recording
        self._slots: dict[str, int] = {}  # body slots per camera, fixed at the start
        self._first_camera: float | None = None
        self._collecting = None  # a calibrate.Collection while the hub calibrates
        self._stop = threading.Event()
        self.ticks = 0
        self.published = 0
        self.latencies: deque[float] = deque(maxlen=100_000)  # s, publication - tick time
        self.people = 0  # people the cameras report, the median over the last 30 frames
        self._counts: deque[int] = deque(maxlen=30)
        self._cpu = (time.process_time(), time.perf_counter())
        self.cpu_share = 0.0
        self._gap = 0.0  # the longest pass of the loop since the last status, seconds
        self._fusing_since: tuple[float, float] | None = None  # CPU and wall clock then

    # ----- the loop ---------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to finish (from another thread or a signal handler)."""
        self._stop.set()

    def retune(self, config: FusionConfig,
               on_refused: Callable[[str], None] | None = None) -> None:
        """Fuse with ``config`` from the next tick on (any thread: the loop applies it
        between two ticks through ``Fuser.set_config``, every track kept). Before fusion
        starts, it becomes the configuration fusion starts with. A configuration whose
        state would not fit in memory is refused: a warning, and ``on_refused(reason)``."""
        self._retunes.put((config, on_refused))

    def _apply_retunes(self) -> None:
        while True:
            try:
                config, on_refused = self._retunes.get_nowait()
            except queue.Empty:
                return
            if self.fuser is None:
                self.options.config = config
                continue
            try:
                self.fuser.set_config(config)
            except InputError as error:  # settings whose state would not fit in memory
                self._note("warning", f"warning: the new configuration is refused: "
                           f"{error.message}; fusing on with the one before", key="retune")
                if on_refused is not None:
                    on_refused(error.message)
                continue
            self.options.config = config
            if self.recorder is not None:
                self.recorder.retune(self.ticks, config)
            self._note("retuned", "the fusion's configuration changed (from the viewer)",
                       tick=self.ticks)

    def run(self) -> None:
        """Run until :meth:`stop` or the duration ends; then fuse what is held, flush the
        sinks and close them (and the recorder)."""
        clock = self.transport.clock
        discovery = _Discovery(self.transport, self._wanted)
        discovery.start()
        start = clock()
        end = math.inf if self.options.duration is None else start + self.options.duration
        next_status = start + 1.0
        last = due_check = start
        error: BaseException | None = None
        try:
            while not self._stop.is_set():
                now = clock()
                if now >= end:
                    break
                self._gap = max(self._gap, now - last)
                last = now
                self._admit(discovery, now)
                self._apply_retunes()
                pushed = self._read(now)
                self._maybe_start(now)
                if self.sync is not None and (pushed or now >= due_check):
                    # new frames may complete a tick; else only its deadline can pass
                    self._fuse(self.sync.due(now))
                    due_check = max(self.sync.next_deadline, now + DUE_EVERY)
                if now >= next_status:
                    next_status += 1.0
                    self._report(now)
                time.sleep(POLL)
            if self.sync is not None:
                self._fuse(self.sync.flush())
                for final in self.fuser.flush_all():
                    self._publish(final)
        except BaseException as stopped:
            error = stopped
            raise
        finally:
            discovery.stopping.set()
            self._close(error)

    def _close(self, error: BaseException | None) -> None:
        failures = []
        for closable in [*self.sinks, self.recorder] if self.fuser is not None else []:
            if closable is None:
                continue
            try:
                closable.close(error)
            except Exception as failure:  # close the others, then raise
                failures.append(failure)
        for camera in self.cameras.values():
            camera.inlet.close()
        if failures and error is None:
            raise failures[0]

    # ----- cameras ----------------------------------------------------------------------
    def _wanted(self, found: Found) -> bool:
        if self.options.cameras:
            return found.name in self.options.cameras
        return found.name != FUSED_NAME  # a hub's own output is not a camera

    def _note(self, kind: str, text: str, **data) -> None:
        """Report an event: a line for people (``say``), a dict for scripts (``events``:
        ``{"event": kind, "time": hub clock, ...data}``)."""
        self.say(text)
        if self._events is not None:
            self._events({"event": kind, "time": self.transport.clock(), **data})

    def _warn(self, key: str, text: str, **data) -> None:
        """A warning, once per ``key``."""
        if key not in self._warned:
            self._warned.add(key)
            self._note("warning", f"warning: {text}", key=key.split(":", 1)[0], **data)

    def _admit(self, discovery: _Discovery, now: float) -> None:
        while True:
            try:
                found, inlet, problem = discovery.ready.get_nowait()
            except queue.Empty:
                return
            if inlet is None:
                self._warn(f"open:{found.uid}", f"stream {found.name!r}: {problem}",
                           stream=found.name)
                continue
            refused, layout = self._refusal(found, inlet)
            if refused:
                self._warn(f"refused:{found.uid}", refused, stream=found.name)
                inlet.close()
                continue
            old = self.cameras.get(found.key)
            if old is not None:
                old.inlet.close()
                self._note("back", f"camera {found.name!r} is back (a new stream of the same "
                           "device)", camera=found.name)
            camera = HubCamera(found.name, found, inlet, layout)
            camera.mapping = self._mapping(camera)
            if old is not None:
                camera.counts, camera.state = old.counts, "lost"
            self.cameras[found.key] = camera
            if self._first_camera is None:
                self._first_camera = now
            if old is None:
                self._note("found", f"camera {found.name!r}: found "
                           f"({camera.layout.skeleton.title}, {camera.layout.n_slots} bodies, "
                           f"{found.rate:g} Hz, on {found.host})", camera=found.name)

    def _refusal(self, found: Found, inlet) -> tuple[str | None, StreamLayout | None]:
        """Why ``found`` cannot join (None: it can), and its layout when it can."""
        old = self.cameras.get(found.key)
        if old is not None and old.state != "lost":
            return (f"stream {found.name!r} ({found.uid}) has the source id {found.key!r} of "
                    f"camera {old.name!r}, which is live: refused (two streams of one "
                    "device)"), None
        if old is None and any(c.name == found.name for c in self.cameras.values()):
            return f"a second stream named {found.name!r} (another device): refused", None
        try:
            layout = parse_layout(inlet.xml, found.channels, stream=found.name)
        except InputError as error:
            return f"{error.message}: ignored", None
        if self.calibration is not None and found.name not in self.calibration.cameras:
            return (f"camera {found.name!r} is not in the calibration "
                    f"({', '.join(self.calibration.cameras)}): ignored"), None
        return None, layout

    def _mapping(self, camera: HubCamera):
        """A joint mapping when the running fuser expects another skeleton of this camera."""
        if self.fuser is None or camera.name not in self.fuser.cameras:
            return None
        expected = self.fuser.camera_skeletons[self.fuser.cameras.index(camera.name)]
        if expected is camera.layout.skeleton:
            return None
        return joint_mapping(camera.layout.skeleton, expected)

    def _read(self, now: float) -> int:
        """Read every camera; the number of frames taken."""
        taken = 0
        for camera in self.cameras.values():
            frames = camera.read(now)
            change = camera.check(now, self.options.stall)
            if change == "lost":
                self._note("lost", f"camera {camera.name!r}: lost (nothing for "
                           f"{1e3 * self.options.stall:.0f} ms)", camera=camera.name,
                           last_sample=camera.last_sample)
            elif change == "live" and camera.counts.readmitted:
                self._note("live", f"camera {camera.name!r}: live again", camera=camera.name)
            if camera.counts.off_clock and camera.counts.off_clock == camera.counts.received:
                self._warn(f"clock:{camera.name}", f"camera {camera.name!r}: timestamps more "
                           "than 1 s off the hub's clock: its frames are dropped",
                           camera=camera.name)
            if camera.counts.bad_values:
                self._warn(f"values:{camera.name}", f"camera {camera.name!r}: NaN or "
                           "infinite values where numbers were due: those joints are "
                           "left out", camera=camera.name)
            if frames:
                self._take(camera.name, frames)
                taken += len(frames)
        return taken

    def _take(self, name: str, frames: list[CameraFrame]) -> None:
        if self._collecting is not None:
            self._collecting.add(name, frames)
            return
        if self.sync is None or name not in self.sync.cameras:
            return
        slots = self._slots[name]
        for frame in frames:
            if len(frame.body_ids) != slots:
                if len(frame.body_ids) > slots and (frame.body_ids[slots:] >= 0).any():
                    self._warn(f"slots:{name}", f"camera {name!r} reports more bodies than "
                               f"the {slots} slots the session gave it: the others are left "
                               "out", camera=name)
                _fit(frame, slots)
            if self.recorder is not None:
                self._index[id(frame)] = self.recorder.frame(name, frame)
            self.sync.push(name, frame)
        limit = 2 * MAX_FRAMES * len(self.sync.cameras)
        while len(self._index) > limit:  # frames this old left the synchroniser long ago
            del self._index[next(iter(self._index))]

    # ----- starting -------------------------------------------------------------------------
    def _maybe_start(self, now: float) -> None:
        if self.fuser is not None or self._first_camera is None:
            return
        if self.calibration is None:
            self._calibrate(now)
            return
        names = [n for n in self.calibration.cameras
                 if not self.options.cameras or n in self.options.cameras]
        seen = {c.name: c.layout.skeleton for c in self.cameras.values()}
        if not seen or (set(names) - set(seen) and now - self._first_camera < self.options.wait):
            return
        self._start(names, seen)

    def _start(self, names: list[str], seen: dict) -> None:
        from ..fusion.fuser import Fuser
        from .calibrate import on_live_clock

        self.calibration, changed = on_live_clock(self.calibration)
        if changed:
            self._note("clock-offsets", "the calibration's clock offsets are those of the "
                       "recordings it came from; live, LSL maps the clocks: not applied")

        usual = Counter(s.name for s in seen.values()).most_common(1)[0][0]
        skeletons = [seen.get(n, get_skeleton(usual)) for n in names]
        self.fuser = Fuser(names, skeletons, self.calibration, self.options.config)
        # a camera's frames come at least half its nominal period apart: a tick just past
        # its newest frame needs no later one (see Synchroniser's spacing)
        rates = {c.name: c.found.rate for c in self.cameras.values() if c.found.rate > 0}
        spacing = {n: 0.5 / rates.get(n, self.options.rate) for n in names}
        # matching tolerances from the nominal rates (half a period, what the synchroniser
        # would learn from a regular camera, without relearning it at every frame)
        periods = {n: 1.0 / rate for n, rate in rates.items() if n in names}
        self.sync = self.fuser.listen(rate=self.options.rate, deadline=self.options.deadline,
                                      dead_after=max(self.options.stall, self.options.deadline),
                                      spacing=spacing, periods=periods)
        for camera in self.cameras.values():
            camera.mapping = self._mapping(camera)
        missing = [n for n in names if n not in seen]
        if missing:
            self._note("fusing", f"fusing {len(names) - len(missing)} of {len(names)} "
                       f"cameras; waiting for {', '.join(missing)}", cameras=names,
                       missing=missing)
        else:
            self._note("fusing", f"fusing {len(names)} cameras at {self.options.rate:g} Hz "
                       f"(deadline {1e3 * self.options.deadline:.0f} ms)", cameras=names,
                       missing=[])
        # body slots per camera, fixed for the session (a camera not seen yet: up to six,
        # what Kinect v2 and Azure Kinect track); frames are padded or cut to them
        self._fusing_since = (time.process_time(), time.perf_counter())
        found = {c.name: c.layout.n_slots for c in self.cameras.values()}
        self._slots = {n: found.get(n, UNSEEN_SLOTS) for n in names}
        if self._make_recorder is not None:
            self.recorder = self._make_recorder(
                [(n, s, self._slots[n]) for n, s in zip(names, skeletons, strict=True)],
                self.calibration, self.fuser.config, self.fuser.skeleton)
        for sink in self.sinks:
            sink.open(self.fuser.skeleton, rate=self.options.rate)
            if self._on_open is not None:
                self._on_open(sink)

    def _calibrate(self, now: float) -> None:
        """Collect every camera's frames for ``calibrate_for`` seconds (trial calibrations
        meanwhile, for the running verdict), then calibrate."""
        from .calibrate import Collection

        skeletons = {c.name: c.layout.skeleton for c in self.cameras.values()}
        if self._collecting is None:
            self._collecting = Collection(now, self.options.calibrate_for,
                                          max(5.0, self.options.calibrate_for / 4))
            self._note("calibrating", f"calibrating: walk around where every camera sees "
                       f"you for {self.options.calibrate_for:g} s")
            return
        if not self._collecting.done(now):
            self._collecting.maybe_try(now, skeletons)
            return
        collected, self._collecting = self._collecting, None
        try:
            self.calibration = collected.finish(skeletons)
        except InputError as error:
            self._note("calibration-failed", f"calibration failed: {error.message}; "
                       "collecting again", problem=error.message)
            return
        if self._on_calibrated is not None:
            self._on_calibrated(self.calibration)
        self._first_camera = now - self.options.wait

    # ----- fusing ---------------------------------------------------------------------------
    def _fuse(self, ticks) -> None:
        for tick_time, frameset in ticks:
            if self.recorder is not None:
                self.recorder.tick(tick_time, [
                    -1 if (f := frameset.get(n)) is None else self._index.get(id(f), -1)
                    for n in self.fuser.cameras])
            self.ticks += 1
            if self._on_tick is not None:
                self._on_tick(tick_time, frameset)
            fused = self.fuser.step(tick_time, frameset)
            if fused is not None:
                self._publish(fused)

    def _publish(self, fused: FusedFrame) -> None:
        for sink in self.sinks:
            sink.write(fused)
        if self.recorder is not None:
            self.recorder.fused(fused)
        self.latencies.append(self.transport.clock() - fused.time)
        self.published += 1
        # the people cameras report, not those the filter still predicts (for up to
        # filter.max_prediction after a person left every camera's view); over the last
        # second, so a body that flickers in for a few frames (a camera joining, the last
        # ticks of a session) is not counted either
        self._counts.append(self.fuser.people_seen(fused.time - 0.5 / self.options.rate))
        self.people = int(np.median(self._counts))

    # ----- status ---------------------------------------------------------------------------
    def snapshot(self, now: float) -> dict:
        """The status: per camera (see :meth:`HubCamera.summary`, plus the synchroniser's
        late frames) and for the fused output (ticks, rate, people, latency, CPU)."""
        cpu, wall = time.process_time(), time.perf_counter()
        if wall > self._cpu[1]:
            self.cpu_share = (cpu - self._cpu[0]) / (wall - self._cpu[1])
        self._cpu = (cpu, wall)
        late, mirrored = {}, {}
        if self.sync is not None:
            late = dict(self.sync.counts.cameras)
            mirrored = self.fuser.mirrored_shares()
        cameras = []
        for camera in self.cameras.values():
            summary = camera.summary(now)
            counts = late.get(camera.name)  # the synchroniser's: too late, or dropped
            summary["late"] = 0 if counts is None else counts.late
            summary["dropped"] = 0 if counts is None else counts.dropped
            summary["mirrored"] = mirrored.get(camera.name)
            cameras.append(summary)
        recent = list(itertools.islice(reversed(self.latencies), 30))  # the last second
        phase = ("calibrating" if self._collecting is not None else
                 "fusing" if self.fuser is not None else "waiting")
        fused = {"phase": phase, "ticks": self.ticks, "published": self.published,
                 "people": self.people, "rate": self.options.rate,
                 "latency_ms": 1e3 * float(np.median(recent)) if recent else None,
                 "cpu": self.cpu_share, "longest_pass_ms": 1e3 * self._gap,
                 "held": 0 if self.sync is None else self.sync.held, "rss_mb": _rss_mb()}
        self._gap = 0.0
        if self._collecting is not None:
            fused["calibration_progress"] = self._collecting.progress(now)
            fused["calibration_verdict"] = self._collecting.verdict
            fused["calibration_residuals_mm"] = self._collecting.residuals
        return {"time": now, "cameras": cameras, "fused": fused}

    def summary(self) -> dict:
        """The session in figures: ticks fused, frames published, the latency from a tick's
        time to its publication (ms: median, 99th percentile, worst) and the share of one
        core the hub used while fusing."""
        latency = 1e3 * np.asarray(self.latencies)
        cpu = None
        if self._fusing_since is not None:
            spent = time.process_time() - self._fusing_since[0]
            wall = time.perf_counter() - self._fusing_since[1]
            cpu = spent / wall if wall > 0 else None
        figures = {"p50": None, "p99": None, "max": None}
        if latency.size:
            figures = {"p50": float(np.percentile(latency, 50)),
                       "p99": float(np.percentile(latency, 99)), "max": float(latency.max())}
        early = None if self.sync is None else self.sync.counts.early
        return {"event": "summary", "ticks": self.ticks, "published": self.published,
                "early": early,
                "latency_ms": figures, "cpu": cpu,
                "cameras": {c.name: dict(vars(c.counts)) for c in self.cameras.values()}}

    def _report(self, now: float) -> None:
        if self._status is not None:
            self._status(self.snapshot(now))


def _fit(frame: CameraFrame, slots: int) -> None:
    """Pad ``frame`` with empty body slots, or cut it, to ``slots`` (in place)."""
    have = len(frame.body_ids)
    if have > slots:
        frame.positions, frame.states = frame.positions[:slots], frame.states[:slots]
        frame.body_ids = frame.body_ids[:slots]
        return
    extra = slots - have
    joints = frame.positions.shape[1]
    frame.positions = np.concatenate([frame.positions, np.full((extra, joints, 3), np.nan)])
    frame.states = np.concatenate([frame.states, np.zeros((extra, joints), np.uint8)])
    frame.body_ids = np.concatenate([frame.body_ids, np.full(extra, -1, np.int64)])


def _rss_mb() -> float | None:
    """This process's resident memory, MB (None where /proc is not there)."""
    try:
        with open("/proc/self/statm") as file:
            pages = int(file.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
