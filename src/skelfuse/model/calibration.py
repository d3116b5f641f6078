"""A rig's calibration: each camera's ``world_from_camera`` extrinsic, clock offset and the floor.

Schema (INTERFACES.md)::

    {"cameras": {"NAME": {"world_from_camera": [[...4x4, row-major...]], "time_offset": 0.0}},
     "floor": {"normal": [0, 1, 0], "d": 0.0}}

``world_from_camera`` maps a point in the camera frame (metres) to the world frame;
``time_offset`` is seconds to add to that camera's timestamps to put them on the world clock.
Keys beyond these (residuals, the reference camera, the date) are kept in ``extra``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from .geometry import apply

__all__ = ["Calibration", "CameraCalibration"]


@dataclass(eq=False)
class CameraCalibration:
    """One camera's extrinsic and clock offset.

    Attributes
    ----------
    world_from_camera:
        ``(4, 4)`` float64 rigid transform, camera frame (metres) -> world frame (metres).
    time_offset:
        Seconds added to the camera's timestamps to put them on the world clock.
    """

    world_from_camera: np.ndarray
    time_offset: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_world(self, positions_camera: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` camera-frame points to ``(..., 3)`` world-frame points (NaN stays)."""
        return apply(self.world_from_camera, positions_camera)


@dataclass(eq=False)
class Calibration:
    """Extrinsics of every camera of a rig, and optionally the floor plane in the world frame.

    ``floor_normal`` (unit, world frame) and ``floor_d`` describe the plane
    ``normal · p + d = 0``.
    """

    cameras: dict[str, CameraCalibration]
    floor_normal: np.ndarray | None = None
    floor_d: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def camera(self, name: str, path: str | None = None) -> CameraCalibration:
        """The calibration of camera ``name``; a clear error when it is missing."""
        try:
            return self.cameras[name]
        except KeyError:
            raise InputError(
                f"camera {name!r} is missing from the calibration "
                f"(it has {', '.join(self.cameras) or 'no cameras'})",
                path if path is not None else self.extra.get("path"),
            ) from None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.extra)
        out.pop("path", None)
        out["cameras"] = {
            name: {
                **cam.extra,
                "world_from_camera": cam.world_from_camera.tolist(),
                "time_offset": float(cam.time_offset),
            }
            for name, cam in self.cameras.items()
        }
        if self.floor_normal is not None:
            out["floor"] = {"normal": self.floor_normal.tolist(), "d": float(self.floor_d or 0.0)}
        return out

    @classmethod
    def from_json(cls, data: Any, path: str | None = None) -> Calibration:
        """Parse the JSON object of a calibration file, raising :class:`InputError` on bad data."""
        if not isinstance(data, dict) or not isinstance(data.get("cameras"), dict):
            raise InputError('not a calibration: expected an object with a "cameras" object', path)
        cameras = {}
        for name, entry in data["cameras"].items():
            if not isinstance(entry, dict) or "world_from_camera" not in entry:
                raise InputError(f'camera {name!r}: missing "world_from_camera"', path)
            matrix = _matrix(entry["world_from_camera"], f"camera {name!r}", path)
            offset = _finite(entry.get("time_offset", 0.0))
            if offset is None:
                raise InputError(f"camera {name!r}: time_offset must be a finite number", path)
            extra = {k: v for k, v in entry.items()
                     if k not in ("world_from_camera", "time_offset")}
            cameras[name] = CameraCalibration(matrix, float(offset), extra)
        normal = d = None
        if "floor" in data:
            floor = data["floor"]
            try:
                normal = np.asarray(floor["normal"], dtype=np.float64)
                d = float(floor.get("d", 0.0))
            except (TypeError, KeyError, ValueError, OverflowError, AttributeError):
                raise InputError('floor: expected {"normal": [x, y, z], "d": number}',
                                 path) from None
            if normal.shape != (3,) or not np.isfinite(normal).all() or not math.isfinite(d):
                raise InputError("floor: normal must be 3 finite numbers and d finite", path)
            length = np.linalg.norm(normal)
            if length == 0:
                raise InputError("floor: normal is zero", path)
            normal = normal / length
        extra = {k: v for k, v in data.items() if k not in ("cameras", "floor")}
        if path is not None:
            extra["path"] = path
        return cls(cameras, normal, d, extra)


def _finite(value: Any) -> float | None:
    """``value`` as a finite float, or None when it is not a finite JSON number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _matrix(value: Any, what: str, path: str | None) -> np.ndarray:
    rows_ok = isinstance(value, list) and all(
        isinstance(row, list) and all(_finite(v) is not None for v in row) for row in value)
    if not rows_ok:
        raise InputError(f"{what}: world_from_camera must be a 4x4 array of finite numbers",
                         path)
    try:
        matrix = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{what}: world_from_camera must be a 4x4 array of numbers",
                         path) from None
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise InputError(
            f"{what}: world_from_camera must be 4x4 finite numbers, got shape {matrix.shape}", path
        )
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4) or np.linalg.det(rotation) < 0:
        raise InputError(f"{what}: world_from_camera is not a rigid transform", path)
    if not np.allclose(matrix[3], [0, 0, 0, 1]):
        raise InputError(f"{what}: the last row of world_from_camera must be 0 0 0 1", path)
    return matrix
