"""The live hub's recorder (``skelfuse live --record OUT.skf``): every camera frame as
received, the tick table, the fused output, the calibration and the configuration.

The hub calls, in the order things happen:

- :meth:`LiveRecorder.frame` for every camera frame it receives (time on the hub's clock),
  which returns the frame's index in its camera's stream;
- :meth:`LiveRecorder.tick` for every tick it hands to ``Fuser.step``, with the index of the
  frame that stood for it in each camera (-1 for none): the *tick table*, which holds the
  live decisions (which frame stood for which tick, which came too late) that depend on
  arrival times, so that :func:`skelfuse.live.replay.replay` reproduces the output exactly;
- :meth:`LiveRecorder.fused` for every fused frame it published;
- :meth:`LiveRecorder.retune` for every change of the configuration (the viewer's tuning),
  with the index of the first tick it applies to, so a replay changes it there too;
- :meth:`LiveRecorder.close` at the end (the recorder is also a context manager).

A writer thread appends what arrived to the file every ``flush_every`` seconds (wall clock)
and fsyncs it (:class:`skelfuse.io.live_file.JournalWriter`), so the hub's thread never waits
for the disk, memory holds about one flush's worth of frames, and a SIGKILL loses at most
the last ``flush_every`` seconds: the journal reads as a recovered recording up to its last
complete chunk. On close (a normal end, or SIGINT/SIGTERM unwinding through the CLI) the
journal becomes an ordinary native recording in place, atomically
(:func:`skelfuse.io.live_file.finalize`).

Frames of one camera arrive in capture order almost always; one that does not (its hub
time not after the previous one's) is recorded as it came, and the closed file holds each
camera's frames sorted by time, the tick table's indices remapped to match. Of two frames
of one camera with the same time only one can have stood for a tick (the synchroniser
drops the other); that one is kept, else the first to arrive, and the camera's metadata
counts the frames left out (``live.left_out``) and out of order (``live.out_of_order``).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Sequence
from os import PathLike, fspath
from typing import Any

import numpy as np

from ..errors import InputError
from ..fusion.config import FusionConfig
from ..fusion.config_file import defaults_toml
from ..io.atomic import is_stream
from ..io.live_file import JournalWriter, finalize, live_manifest
from ..model.calibration import Calibration
from ..model.frames import CameraFrame, FusedFrame
from ..model.skeletons import SkeletonDefinition, get_skeleton

__all__ = ["LiveRecorder"]

logger = logging.getLogger(__name__)


class LiveRecorder:
    """Records a live session into ``path`` (a native ``.skf`` once closed).

    Parameters
    ----------
    path:
        The recording. While the session runs it is a journal (see the module docstring);
        an existing file of that name is replaced.
    cameras:
        ``(name, skeleton, body slots B)`` per camera, in the fuser's camera order.
    calibration:
        The calibration the hub fuses with (world_from_camera, and the ``time_offset`` that
        puts the hub clock on the world clock).
    config:
        The fusion configuration, stored as TOML (the default of a replay).
    skeleton:
        The fused skeleton.
    metadata:
        Free-form JSON stored in the manifest's ``metadata`` (beside ``live``).
    flush_every:
        Seconds (wall clock) between writes to disk: what a SIGKILL may lose.
    """

    def __init__(
        self,
        path: str | PathLike[str],
        cameras: Sequence[tuple[str, SkeletonDefinition | str, int]],
        calibration: Calibration,
        config: FusionConfig,
        skeleton: SkeletonDefinition | str,
        *,
        metadata: dict[str, Any] | None = None,
        flush_every: float = 1.0,
    ) -> None:
        self.path = fspath(path)
        if is_stream(self.path):
            raise InputError("a live recording must be a regular file (it is rewritten on "
                             "close)", self.path)
        if not (isinstance(flush_every, int | float) and 0 < flush_every < math.inf):
            raise InputError(f"flush_every must be positive seconds, got {flush_every!r}")
        self.names = [str(name) for name, _, _ in cameras]
        if not self.names or len(set(self.names)) != len(self.names):
            raise InputError(f"the recorder needs distinct camera names, got {self.names}")
        self._skeletons = [get_skeleton(s) for _, s, _ in cameras]
        self._slots = [int(b) for _, _, b in cameras]
        if any(b < 0 for b in self._slots):
            raise InputError(f"body slots must be 0 or more, got {self._slots}")
        for name in self.names:
            calibration.camera(name)
        self.skeleton = get_skeleton(skeleton)
        self._camera = {name: c for c, name in enumerate(self.names)}
        self.frames_received = [0] * len(self.names)
        self._reset_pending()
        self._lock = threading.Lock()  # guards the pending lists and counters
        self._error: BaseException | None = None
        self._closed = False
        entries = [{"name": n, "skeleton": s.name, "body_slots": b}
                   for n, s, b in zip(self.names, self._skeletons, self._slots, strict=True)]
        manifest = live_manifest(entries, calibration.to_json(), self.skeleton.name,
                                 dict(metadata or {}))
        self._writer = JournalWriter(self.path, manifest, defaults_toml(config))
        self._flush_every = float(flush_every)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="skelfuse-recorder",
                                        daemon=True)
        self._thread.start()

    # ----- what the hub calls -----------------------------------------------------------
    def frame(self, camera: str, frame: CameraFrame) -> int:
        """Record one camera frame as received; ``frame.time`` in seconds on the hub clock,
        positions ``(B, J, 3)`` metres in the camera frame, states ``(B, J)`` uint8, body
        ids ``(B,)`` int64. Returns its index in the camera's stream (0, 1, ... in arrival
        order), for :meth:`tick`."""
        self._raise_failure()
        c = self._camera.get(camera)
        if c is None:
            raise InputError(f"unknown camera {camera!r} (the recorder has {self.names})")
        time = float(frame.time)
        if not math.isfinite(time):
            raise InputError(f"camera {camera!r}: frame time is {frame.time!r}; expected "
                             "finite seconds on the hub clock")
        slots, joints = self._slots[c], self._skeletons[c].n_joints
        positions = np.array(frame.positions, dtype=np.float64)
        states = np.array(frame.states, dtype=np.uint8)
        body_ids = np.array(frame.body_ids, dtype=np.int64)
        if (positions.shape != (slots, joints, 3) or states.shape != (slots, joints)
                or body_ids.shape != (slots,)):
            raise InputError(f"camera {camera!r}: expected positions ({slots}, {joints}, 3), "
                             f"states ({slots}, {joints}) and body ids ({slots},), got "
                             f"{positions.shape}, {states.shape}, {body_ids.shape}")
        with self._lock:
            self._frames[c].append((time, positions, states, body_ids))
            index = self.frames_received[c]
            self.frames_received[c] += 1
        return index

    def tick(self, time: float, chosen: Sequence[int]) -> None:
        """Record one tick handed to ``Fuser.step`` at world time ``time`` (seconds):
        ``chosen[c]`` is the index (from :meth:`frame`) of camera ``c``'s frame that stood
        for it, -1 for none."""
        self._raise_failure()
        row = np.asarray(chosen, dtype=np.int64)
        if row.shape != (len(self.names),):
            raise InputError(f"a tick names one frame per camera ({len(self.names)}), got "
                             f"{row.shape}")
        if not math.isfinite(time):
            raise InputError(f"tick time is {time!r}; expected finite seconds")
        with self._lock:
            if any(not -1 <= i < n for i, n in zip(row.tolist(), self.frames_received,
                                                  strict=True)):
                raise InputError(f"tick at {time!r} s names frames {row.tolist()}, but the "
                                 f"cameras have recorded {self.frames_received}")
            self._ticks.append((float(time), row))

    def fused(self, frame: FusedFrame) -> None:
        """Record one fused frame the hub published: positions ``(N, J, 3)`` metres, world
        frame, person ids ``(N,)``."""
        self._raise_failure()
        positions = np.array(frame.positions, dtype=np.float64)
        ids = np.array(frame.person_ids, dtype=np.int64)
        joints = self.skeleton.n_joints
        if positions.ndim != 3 or positions.shape[1:] != (joints, 3) or ids.shape != (
                positions.shape[0],):
            raise InputError(f"a fused frame has positions (N, {joints}, 3) and ids (N,), "
                             f"got {positions.shape} and {ids.shape}")
        with self._lock:
            self._fused.append((float(frame.time), positions, ids))

    def retune(self, tick: int, config: FusionConfig) -> None:
        """Record a change of the configuration, in force from tick index ``tick`` (the
        number of ticks recorded before it) on."""
        self._raise_failure()
        with self._lock:
            self._retunes.append((int(tick), defaults_toml(config)))

    def close(self, error: BaseException | None = None) -> None:
        """Write what is left and turn the journal into the finished recording. ``error``
        is what ended the session, if anything: the file is finished all the same (after
        Ctrl-C or SIGTERM it is complete); a failure to finish it then is logged rather
        than raised over ``error``, and the journal stays (it reads as recovered)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join()
        try:
            self._flush()
            self._writer.close()
            self._raise_failure()
            finalize(self.path)
        except Exception as failure:
            if error is None:
                raise
            logger.warning("%s: the live recording was not finished (%s); it reads as "
                           "recovered", self.path, failure)

    def __enter__(self) -> LiveRecorder:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        self.close(value)

    # ----- writing ----------------------------------------------------------------------
    def _reset_pending(self) -> None:
        self._frames: list[list[tuple]] = [[] for _ in self.names]
        self._ticks: list[tuple[float, np.ndarray]] = []
        self._fused: list[tuple[float, np.ndarray, np.ndarray]] = []
        self._retunes: list[tuple[int, str]] = []

    def _raise_failure(self) -> None:
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        while not self._stop.wait(self._flush_every):
            try:
                self._flush()
            except BaseException as failure:  # kept for the hub's next call, not lost
                self._error = failure
                return

    def _flush(self) -> None:
        # only the writer thread flushes, and close() joins it before its own flush
        with self._lock:
            frames, ticks, fused = self._frames, self._ticks, self._fused
            retunes = self._retunes
            self._reset_pending()
        if not (ticks or fused or retunes or any(frames)):
            return
        self._writer.write_chunk([self._camera_arrays(c, f) for c, f in enumerate(frames)],
                                 _tick_arrays(ticks, len(self.names)),
                                 _fused_arrays(fused, self.skeleton.n_joints), retunes)

    def _camera_arrays(self, c: int, frames: list[tuple]) -> dict[str, np.ndarray]:
        slots, joints = self._slots[c], self._skeletons[c].n_joints
        if not frames:
            return {"timestamps": np.zeros(0), "positions": np.zeros((0, slots, joints, 3)),
                    "states": np.zeros((0, slots, joints), np.uint8),
                    "body_ids": np.zeros((0, slots), np.int64)}
        times, positions, states, ids = zip(*frames, strict=True)
        return {"timestamps": np.array(times, np.float64), "positions": np.stack(positions),
                "states": np.stack(states), "body_ids": np.stack(ids)}


def _tick_arrays(ticks: list[tuple[float, np.ndarray]], cameras: int) -> dict[str, np.ndarray]:
    if not ticks:
        return {"times": np.zeros(0), "chosen": np.zeros((0, cameras), np.int64)}
    return {"times": np.array([t for t, _ in ticks], np.float64),
            "chosen": np.stack([row for _, row in ticks])}


def _fused_arrays(fused: list[tuple], joints: int) -> dict[str, np.ndarray]:
    if not fused:
        return {"times": np.zeros(0), "counts": np.zeros(0, np.int64),
                "person_ids": np.zeros(0, np.int64), "positions": np.zeros((0, joints, 3))}
    return {"times": np.array([t for t, _, _ in fused], np.float64),
            "counts": np.array([p.shape[0] for _, p, _ in fused], np.int64),
            "person_ids": np.concatenate([i for _, _, i in fused]),
            "positions": np.concatenate([p for _, p, _ in fused])}
