"""One person's joints as marker files for biomechanics: C3D (Vicon Nexus, Visual3D,
OpenSim) through ``ezc3d``, and TRC, OpenSim's marker text format.

Each joint is one marker labelled with its joint name; positions are the fused joints in
skelfuse's world frame (right-handed, y up: OpenSim's convention; Nexus, which is z up,
turns it on import), in millimetres by default as both formats are usually read.

A C3D point's residual is the joint's uncertainty, the RMS per-axis standard deviation of
the fused position (the filter's covariance), when the export fused the recording itself; a
fused CSV carries no uncertainty, so from one the residual is 0 where the joint has an
estimate. Where it has none the residual is -1, the C3D mark of a missing point; a TRC
leaves a missing marker's fields empty.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from os import PathLike, fspath

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_open, atomic_path

__all__ = ["MARKER_UNITS", "trc_text", "write_c3d", "write_trc"]

#: Units a marker file may be written in, metres per unit.
MARKER_UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def _scale(units: str) -> float:
    if units not in MARKER_UNITS:
        raise ValueError(f"marker units {units!r}: expected one of {', '.join(MARKER_UNITS)}")
    return MARKER_UNITS[units]


def write_c3d(path: str | PathLike[str], positions: np.ndarray, rate: float,
              labels: Sequence[str], units: str = "mm",
              spreads: np.ndarray | None = None) -> None:
    """Write a C3D file of ``positions`` ``(T, J, 3)`` metres, world frame, one frame every
    ``1 / rate`` s, NaN where missing; points labelled ``labels``; ``spreads`` ``(T, J)``
    metres, each point's uncertainty, are its residuals (in ``units``; 0 where unknown, -1
    where the point is missing). Atomic (:func:`~skelfuse.io.atomic.atomic_path`).
    Needs ``ezc3d`` (``pip install 'skelfuse[export]'``)."""
    try:
        import ezc3d
    except ImportError:
        raise InputError("writing C3D needs ezc3d: pip install 'skelfuse[export]'") from None
    scale = _scale(units)
    points = np.ones((4, positions.shape[1], positions.shape[0]))
    points[:3] = np.transpose(positions, (2, 1, 0)) / scale
    missing = ~np.isfinite(positions).all(axis=2).T  # (J, T)
    points[:3, missing] = np.nan
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["data"]["points"] = points
    residuals = np.zeros(missing.shape)
    if spreads is not None:
        residuals = np.nan_to_num(np.asarray(spreads, np.float64).T / scale, nan=0.0)
    c3d["data"]["meta_points"] = {"residuals": np.where(missing, -1.0, residuals)[None]}
    with atomic_path(path, suffix=".c3d") as temporary:
        c3d.write(temporary)


def trc_text(name: str, positions: np.ndarray, rate: float, labels: Sequence[str],
             units: str = "mm") -> str:
    """A TRC file's text: OpenSim's header (``PathFileType 4``, the rates, frame and marker
    counts, the units), the marker names, then ``Frame# Time X1 Y1 Z1 ...`` rows, one per
    frame from 1; ``positions`` ``(T, J, 3)`` metres."""
    scale = _scale(units)
    n_frames, n_markers = positions.shape[:2]
    head = [
        f"PathFileType\t4\t(X/Y/Z)\t{name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{n_frames}\t{n_markers}\t{units}\t{rate:g}\t1\t{n_frames}",
        "Frame#\tTime\t" + "\t\t\t".join(labels) + "\t\t",
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, n_markers + 1)),
        "",
    ]
    values = positions / scale
    rows = []
    for f in range(n_frames):
        cells = [str(f + 1), f"{f / rate:.6f}"]
        for xyz in values[f].tolist():
            cells += ["", "", ""] if not np.isfinite(xyz).all() else [f"{v:.5f}" for v in xyz]
        rows.append("\t".join(cells))
    return "\n".join(head + rows) + "\n"


def write_trc(path: str | PathLike[str], positions: np.ndarray, rate: float,
              labels: Sequence[str], units: str = "mm") -> None:
    """Write :func:`trc_text` to ``path``, atomically."""
    text = trc_text(os.path.basename(fspath(path)), positions, rate, labels, units)
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as file:
        file.write(text)
