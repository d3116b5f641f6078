"""Calibration from the user's own skeleton: each camera's pose from the joints it shares.

:func:`kabsch_calibration` is the plain method: every camera is aligned to a reference camera
by a robust rigid fit (iteratively reweighted Kabsch, :func:`skelfuse.model.geometry.
robust_rigid_fit`) on the joints both cameras track in frames they share. A camera that sees
the user's back reports the skeleton mirrored; both labellings are tried and the one that
fits better is kept. The world frame is the reference camera's. ``skelfuse fuse`` runs it when
no calibration is given.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.calibration import Calibration, CameraCalibration
from ..model.geometry import robust_rigid_fit
from ..model.recording import STATE_TRACKED, CameraStream, Recording
from ..sync.match import match_frames

__all__ = ["kabsch_calibration"]

#: Fewer joint pairs than this cannot calibrate a camera reliably.
MIN_PAIRS = 30


def _main_body(stream: CameraStream) -> np.ndarray:
    """``(T,)`` slot of the body with the most tracked joints in each frame (-1: none)."""
    tracked = (stream.states == STATE_TRACKED).sum(axis=-1)
    tracked = np.where(stream.present, tracked, -1)
    slot = np.argmax(tracked, axis=1)
    return np.where(tracked.max(axis=1) > 0, slot, -1)


def _pairs(reference: CameraStream, other: CameraStream, mirrored: bool):
    """Corresponding points: joints both track, in frames both have (by time or index)."""
    if reference.timestamps_nominal and other.timestamps_nominal:
        count = min(reference.n_frames, other.n_frames)
        index = np.arange(count)
        ref_rows = np.arange(count)
    else:
        index = match_frames(other.timestamps, reference.timestamps)
        ref_rows = np.arange(reference.n_frames)
    skeleton = reference.skeleton
    ref_body, other_body = _main_body(reference), _main_body(other)
    ok = (index >= 0) & (ref_body[ref_rows] >= 0)
    ok[ok] &= other_body[index[ok]] >= 0
    rows, cols = ref_rows[ok], index[ok]
    a = reference.positions[rows, ref_body[rows]]
    b = other.positions[cols, other_body[cols]]
    sa = reference.states[rows, ref_body[rows]]
    sb = other.states[cols, other_body[cols]]
    if mirrored:
        b, sb = b[:, skeleton.mirror], sb[:, skeleton.mirror]
    both = (sa == STATE_TRACKED) & (sb == STATE_TRACKED)
    return a[both], b[both]


def kabsch_calibration(recording: Recording, reference: str | None = None) -> Calibration:
    """Calibrate every camera to ``reference`` (default: the first) from the skeletons.

    Returns a :class:`Calibration` whose world frame is the reference camera's, with each
    camera's median residual (mm) and whether its labels were mirrored in ``extra``.
    Cameras must share a skeleton; a camera without enough shared tracked joints is an error.
    """
    streams = recording.streams()
    if not streams:
        raise InputError("no cameras to calibrate")
    names = recording.camera_names
    reference = names[0] if reference is None else reference
    if reference not in recording.cameras:
        raise InputError(f"reference camera {reference!r} is not an input "
                         f"(cameras: {', '.join(names)})")
    ref = recording.cameras[reference]
    cameras = {reference: CameraCalibration(np.eye(4), 0.0, {"reference": True})}
    for name, stream in recording.cameras.items():
        if name == reference:
            continue
        if stream.skeleton.name != ref.skeleton.name:
            raise InputError(f"camera {name!r} reports {stream.skeleton.title} joints and "
                             f"{reference!r} {ref.skeleton.title} joints: calibrate cameras of "
                             "one kind together")
        best = None
        for mirrored in (False, True):
            a, b = _pairs(ref, stream, mirrored)
            if len(a) < MIN_PAIRS:
                continue
            fit = robust_rigid_fit(b, a)
            if best is None or fit.median_residual < best[0].median_residual:
                best = (fit, mirrored)
        if best is None:
            raise InputError(f"camera {name!r} shares too few tracked joints with "
                             f"{reference!r} to calibrate (walk where both see you)")
        fit, mirrored = best
        cameras[name] = CameraCalibration(
            fit.target_from_source, 0.0,
            {"residual_median_mm": round(1000 * fit.median_residual, 2), "mirrored": mirrored},
        )
    return Calibration(cameras, extra={"method": "robust Kabsch to the reference camera",
                                       "reference": reference})
