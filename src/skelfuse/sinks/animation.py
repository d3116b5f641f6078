"""Animation and marker files as sinks: BVH (``.bvh``), C3D (``.c3d``) and TRC (``.trc``),
one person per file (:mod:`skelfuse.animation`).

The whole take is gathered, then each person is written on :meth:`ExportSink.close`: a BVH's
rest skeleton is the person's median over their frames, so it cannot be written as the
frames come. A person's file runs from their first frame to their last, at the fused rate;
frames in between where they are missing keep their last pose (BVH) or mark the markers
missing (C3D, TRC). Fused here (a recording exported), each joint's uncertainty comes along
and becomes its C3D residual.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from os import PathLike, fspath

import numpy as np

from ..errors import InputError
from ..model.frames import FusedChunk, PoseCollector
from ..model.recording import PoseSequence
from ..model.skeletons import SkeletonDefinition
from .base import BaseSink

__all__ = ["EXPORT_FORMATS", "ExportSink", "person_paths"]

#: Extension → (title, default units).
EXPORT_FORMATS = {".bvh": ("BVH animation", "m"), ".c3d": ("C3D markers", "mm"),
                  ".trc": ("TRC markers (OpenSim)", "mm")}
#: People seen for less than this are not written unless asked for by id: a track that
#: lasts a few frames is a tracker's ghost, not a take.
MIN_SECONDS = 1.0


def person_paths(path: str, people: list[int]) -> dict[int, str]:
    """Where each person goes: ``path`` itself for one person, ``STEM_person<ID>EXT``
    beside it for several."""
    if len(people) == 1:
        return {people[0]: path}
    stem, ext = os.path.splitext(path)
    return {p: f"{stem}_person{p}{ext}" for p in people}


class ExportSink(BaseSink):
    """Writes each person's motion to ``path`` (BVH, C3D or TRC by its extension).

    Parameters
    ----------
    path:
        The output file; with several people, one file per person beside it
        (:func:`person_paths`).
    person:
        Write only this person id (to ``path`` itself).
    units:
        ``m``, ``cm`` or ``mm`` (default: metres for BVH, millimetres for C3D and TRC).
    prepare:
        Called once, after the input is checked and before the first file is written (the
        command compiles the rotation kernels there, saying so).

    Attributes
    ----------
    written:
        ``{person id: path}`` of the files written, once closed.
    skipped:
        ``{person id: frames}`` of the people too briefly seen to write.
    """

    def __init__(self, path: str | PathLike[str], person: int | None = None,
                 units: str | None = None, prepare: Callable[[], None] | None = None) -> None:
        self.path = fspath(path)
        self.ext = os.path.splitext(self.path)[1].lower()
        if self.ext not in EXPORT_FORMATS:
            raise InputError(f"no export writes {self.ext or 'a name without an extension'} "
                             f"(expected {', '.join(EXPORT_FORMATS)})", self.path)
        allowed = ("m", "cm") if self.ext == ".bvh" else ("mm", "cm", "m")
        self.units = units or EXPORT_FORMATS[self.ext][1]
        if self.units not in allowed:
            raise InputError(f"--units {self.units}: a {self.ext} file is written in "
                             f"{' or '.join(allowed)}", self.path)
        self.person = person
        self.prepare = prepare
        self.written: dict[int, str] = {}
        self.skipped: dict[int, int] = {}
        self._collector: PoseCollector | None = None
        self._rate: float | None = None

    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        self._collector = PoseCollector(skeleton)
        self._rate = rate

    def write_chunk(self, chunk: FusedChunk) -> None:
        self._collector.add(chunk)

    def close(self, error: BaseException | None = None) -> None:
        collector, self._collector = self._collector, None
        if collector is None or error is not None:
            return
        self.write_sequence(collector.sequence(), self._rate, collector.spreads())

    def write_sequence(self, sequence: PoseSequence, rate: float | None = None,
                       spreads: np.ndarray | None = None) -> None:
        """Write the people of ``sequence`` (what :meth:`close` does with the frames
        gathered); ``spreads`` ``(T, P, J)`` metres, the joints' uncertainties where known
        (a C3D's residuals)."""
        from ..animation.rig import rig_for

        if not len(sequence.timestamps):
            raise InputError("nothing to export: the fused output has no frames", self.path)
        rate = rate or _rate_of(sequence.timestamps, self.path)
        rig = rig_for(sequence.skeleton)
        grid = _on_grid(sequence.timestamps, sequence.positions, rate)
        spread_grid = None if spreads is None else _on_grid(sequence.timestamps, spreads, rate)
        present = np.isfinite(grid).all(axis=-1).any(axis=-1)  # (T, P)
        ids = sequence.person_ids.tolist()
        if self.person is not None:
            if self.person not in ids or not present[:, ids.index(self.person)].any():
                raise InputError(f"--person {self.person}: no such person in the fused "
                                 f"output (people: {', '.join(map(str, ids)) or 'none'})",
                                 self.path)
            chosen = [self.person]
        else:
            counts = present.sum(axis=0)
            chosen = [p for p, n in zip(ids, counts.tolist(), strict=True)
                      if n >= MIN_SECONDS * rate]
            self.skipped = {p: n for p, n in zip(ids, counts.tolist(), strict=True)
                            if 0 < n < MIN_SECONDS * rate}
            if not chosen:
                raise InputError("nobody to export: no person has an estimate for "
                                 f"{MIN_SECONDS:g} s", self.path)
        paths = person_paths(self.path, chosen) if self.person is None else {
            self.person: self.path}
        if self.prepare is not None:
            self.prepare()
        for person, path in paths.items():
            column = ids.index(person)
            frames = np.flatnonzero(present[:, column])
            span = slice(frames[0], frames[-1] + 1)
            spread = None if spread_grid is None else spread_grid[span, column]
            self._write_one(path, grid[span, column], rate, rig, spread)
            self.written[person] = path

    def _write_one(self, path: str, positions: np.ndarray, rate: float, rig,
                   spreads: np.ndarray | None) -> None:
        if self.ext == ".bvh":
            from ..animation.bvh import write_bvh
            from ..animation.rest import learn_rest

            write_bvh(path, positions, rate, rig, learn_rest(positions, rig), self.units)
        elif self.ext == ".c3d":
            from ..animation.markers import write_c3d

            write_c3d(path, positions, rate, rig.skeleton.joint_names, self.units, spreads)
        else:
            from ..animation.markers import write_trc

            write_trc(path, positions, rate, rig.skeleton.joint_names, self.units)


def _on_grid(times: np.ndarray, positions: np.ndarray, rate: float) -> np.ndarray:
    """``positions`` ``(T, ...)`` on a regular grid of ``rate`` frames a second from the
    first time: a fused CSV leaves out the ticks where nobody has an estimate, and those
    must stay missing frames, not vanish from the timing."""
    index = np.round((times - times[0]) * rate).astype(np.int64)
    out = np.full((int(index[-1]) + 1,) + positions.shape[1:], np.nan)
    out[index] = positions
    return out


def _rate_of(times: np.ndarray, path: str) -> float:
    """Frames per second of a fused output's ticks: over the whole span, in steps of the
    median step (a CSV keeps times to the microsecond, so one step says little), and a
    whole number of hertz when within a thousandth of one."""
    steps = np.diff(times)
    steps = steps[steps > 0]
    if not len(steps):
        raise InputError("cannot tell the frame rate: fewer than two frames", path)
    span = float(times[-1] - times[0])
    rate = round(span / float(np.median(steps))) / span
    return float(round(rate)) if abs(rate - round(rate)) < 1e-3 else rate
