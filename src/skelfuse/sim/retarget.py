"""Motion capture onto sensor skeletons: a BVH clip as the joints a Kinect would report.

:func:`load_motion` reads a BVH file (or a shipped clip), finds its anatomical landmarks
(:mod:`.roles`), puts it in the world frame — right-handed, y up, metres, the floor at y = 0 —
and places each joint of a Kinect v2, Kinect v1 or Azure Kinect skeleton where that sensor's
SDK puts it. The result is the ground truth the simulator renders into camera views.

Steps, each a pure function on arrays:

1. **Up axis.** The mean pelvis→chest direction over the clip picks the file's up axis
   (y is usual, z-up files exist); a rotation takes it to +y.
2. **Floor.** The lowest foot point (ankles, toes, their End Sites), robustly over the clip
   (1st percentile of the per-frame minimum), becomes y = 0.
3. **Units.** BVH files carry no unit. Each candidate — metres, centimetres, millimetres,
   inches and the cgspeed CMU unit (1/0.45 inch, from the CMU ASF files' ``length 0.45``) —
   gives a stature from the standing hip-joint height (thigh + shank + the ankle's height
   over the floor, which does not depend on the pose) as 0.53 × stature (segment
   proportions of Winter, *Biomechanics and Motor Control of Human Movement*). The unit
   whose stature lies in 1.4–2.1 m wins; if none does, the scale puts the standing hips at
   0.95 m.
4. **Placement** (:mod:`.placement`): joints the figure shares with the sensor are taken as
   they are; the others go where the sensor's SDK puts them, at offsets measured on the
   real recordings, each fixed to one BVH bone so that bone lengths stay constant.
5. **Resampling** to ``rate`` Hz by linear interpolation of joint positions, with each bone
   then set back to its interpolated length (interpolating across a turning bone shortens
   it a little).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from os import PathLike, fspath
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.skeletons import SkeletonDefinition, get_skeleton
from .bvh import BvhMotion, global_transforms, read_bvh
from .placement import Body, horizontal_unit, place_joints
from .roles import SIDES, BvhRoles, find_roles

__all__ = [
    "UNITS",
    "MotionClip",
    "load_motion",
    "retarget",
    "shipped_clip_path",
    "shipped_clips",
]

logger = logging.getLogger(__name__)

#: Candidate BVH units, metres per file unit.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cgspeed": 0.0254 / 0.45,
}
#: Statures (m) that make a unit plausible.
STATURE_RANGE = (1.4, 2.1)
#: Hip joint height / stature (Winter).
HIP_HEIGHT_RATIO = 0.53
#: Standing hip height (m) used when no unit gives a human stature.
FALLBACK_HIP_HEIGHT = 0.95
#: Stature (m) the offsets below and the skeletons' typical bone lengths are for.
REFERENCE_STATURE = 1.72

_SHIPPED_ALIASES = {"sample": "cmu_131_01"}
_DATA_PACKAGE = "skelfuse.data"


@dataclass(eq=False)
class MotionClip:
    """Ground-truth motion of one person on a sensor skeleton.

    Attributes
    ----------
    name:
        The clip's name (the BVH file's stem or the shipped clip's name).
    skeleton:
        The skeleton the joints follow.
    timestamps:
        ``(T,)`` float64 seconds from 0, at the requested rate.
    positions:
        ``(T, J, 3)`` float64 metres in the world frame: right-handed, y up, the floor at
        y = 0 (the lowest foot point over the clip), x and z as the capture had them.
    facing:
        ``(T, 3)`` float64 unit horizontal vector (y = 0) pointing where the chest faces.
    source:
        Path of the BVH file.
    metadata:
        What was detected: ``layout``, ``unit``, ``scale`` (metres per file unit),
        ``stature`` (m), ``up_axis``, ``source_rate`` (Hz), ``source_frames``.
    """

    name: str
    skeleton: SkeletonDefinition
    timestamps: np.ndarray
    positions: np.ndarray
    facing: np.ndarray
    source: str
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def rate(self) -> float:
        """Frames per second."""
        return float(self.metadata.get("rate", 0.0))

    @property
    def duration(self) -> float:
        return float(self.timestamps[-1]) if self.n_frames else 0.0

    def joint(self, name: str) -> np.ndarray:
        """``(T, 3)`` metres: one joint's track, by name."""
        return self.positions[:, self.skeleton.index(name)]


# ----------------------------------------------------------------------------------------
# Shipped clips


def shipped_clips() -> list[str]:
    """Names of the motion clips shipped with skelfuse (``load_motion(name)`` loads one)."""
    folder = resources.files(_DATA_PACKAGE)
    return sorted(p.name[:-4] for p in folder.iterdir() if p.name.endswith(".bvh"))


def _shipped(name: str) -> Traversable | None:
    key = name.lower().removesuffix(".bvh")
    key = _SHIPPED_ALIASES.get(key, key)
    if key not in shipped_clips():
        return None
    return resources.files(_DATA_PACKAGE).joinpath(f"{key}.bvh")


def shipped_clip_path(name: str) -> Path | None:
    """File of a shipped clip by name (``"cmu_131_01"``, ``"sample"``), None if not one.

    For an installed package on disk (the usual case); :func:`load_motion` also reads
    clips from a zipped install.
    """
    shipped = _shipped(name)
    return None if shipped is None else Path(fspath(shipped))


def _resolve(clip: str | PathLike[str]) -> tuple[Traversable, str]:
    """The clip's file (a path, or a shipped clip's resource) and its name."""
    path = Path(fspath(clip))
    if path.exists():
        return path, path.stem
    if isinstance(clip, str):
        shipped = _shipped(clip)
        if shipped is not None:
            return shipped, shipped.name.removesuffix(".bvh")
    raise InputError(
        f"no such BVH file or shipped clip (shipped clips: "
        f"{', '.join(shipped_clips() + list(_SHIPPED_ALIASES))})", fspath(clip))


# ----------------------------------------------------------------------------------------
# Public entry points


def load_motion(
    clip: str | PathLike[str],
    skeleton: str | SkeletonDefinition = "kinect_v2",
    rate: float | None = 30.0,
) -> MotionClip:
    """Load a BVH clip as sensor joints in the world frame.

    Parameters
    ----------
    clip:
        Path of a BVH file, or the name of a shipped clip (:func:`shipped_clips`,
        ``"sample"``).
    skeleton:
        Target skeleton: ``"kinect_v2"`` (default), ``"kinect_v1"``, ``"azure_kinect"`` (any
        spelling :func:`~skelfuse.model.skeletons.get_skeleton` accepts), or a definition that
        Kinect v2 joints map onto.
    rate:
        Output frame rate (Hz); None keeps the file's own.

    Raises
    ------
    InputError
        For a missing or invalid BVH file, a skeleton that cannot be mapped, a bad rate.
    """
    source, name = _resolve(clip)
    started = time.perf_counter()
    with resources.as_file(source) as path:
        motion = read_bvh(path)
    result = retarget(motion, skeleton, rate, name=name)
    logger.info("%s: loaded in %.0f ms", motion.path, 1000 * (time.perf_counter() - started))
    return result


def retarget(
    motion: BvhMotion,
    skeleton: str | SkeletonDefinition = "kinect_v2",
    rate: float | None = 30.0,
    name: str | None = None,
) -> MotionClip:
    """Place the joints of ``skeleton`` on a parsed BVH clip; see :func:`load_motion`."""
    target = get_skeleton(skeleton)
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise InputError(f"rate must be a positive number of Hz, got {rate!r}")
    rotations, positions = global_transforms(motion)
    if not np.isfinite(positions).all():
        frame = int(np.flatnonzero(~np.isfinite(positions).all(axis=(1, 2)))[0])
        raise InputError("joint positions overflow (values too large)", motion.path,
                         frame=frame)
    roles = find_roles(motion, positions)

    up_axis, up = _up_rotation(positions, roles)
    positions = positions @ up.T
    rotations = np.einsum("ij,fkjl->fkil", up, rotations)
    floor = _floor_height(positions, motion, roles)
    unit, scale, stature = _choose_scale(positions, roles, floor, motion.path)
    positions = (positions - np.array([0.0, floor, 0.0])) * scale

    body = Body(positions, rotations, roles, stature / REFERENCE_STATURE)
    joints = place_joints(body, target)
    facing = body.facing()

    source_times = np.arange(motion.n_frames) * motion.frame_time
    out_rate = motion.frame_rate if rate is None else float(rate)
    # a frame time written with few digits (0.033333) must not lose the last frame
    times = np.arange(int(np.floor(motion.duration * out_rate + 0.01)) + 1) / out_rate
    joints = _resample_skeleton(source_times, joints, times, target)
    facing = horizontal_unit(_interpolate(source_times, facing, times))

    metadata = {
        "layout": roles.layout, "unit": unit, "scale": scale, "stature": stature,
        "up_axis": up_axis, "source_rate": motion.frame_rate,
        "source_frames": motion.n_frames, "rate": out_rate,
    }
    logger.info("%s: %s skeleton, unit %s (%.6g m), stature %.2f m, %s up; %d frames at "
                "%.4g Hz -> %d at %.4g Hz", motion.path, roles.layout, unit, scale, stature,
                up_axis, motion.n_frames, motion.frame_rate, len(times), out_rate)
    return MotionClip(
        name=name or (Path(motion.path).stem if motion.path else "motion"),
        skeleton=target, timestamps=times, positions=joints, facing=facing,
        source=motion.path or "", metadata=metadata,
    )


# ----------------------------------------------------------------------------------------
# World frame and units


def _up_rotation(positions: np.ndarray, roles: BvhRoles) -> tuple[str, np.ndarray]:
    """The file's up axis (``"+y"``, ``"+z"``, …) and the rotation taking it to +y."""
    spine = np.mean(positions[:, roles.chest] - positions[:, roles.pelvis], axis=0)
    axis = int(np.argmax(np.abs(spine)))
    sign = 1.0 if spine[axis] >= 0 else -1.0
    name = f"{'+' if sign > 0 else '-'}{'xyz'[axis]}"
    a = np.zeros(3)
    a[axis] = sign
    y = np.array([0.0, 1.0, 0.0])
    if np.allclose(a, y):
        return name, np.eye(3)
    if np.allclose(a, -y):
        return name, np.diag([1.0, -1.0, -1.0])  # half turn about x
    k = np.cross(a, y)  # quarter turn about a × y takes a to y
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return name, np.eye(3) + cross + cross @ cross


def _foot_points(motion: BvhMotion, roles: BvhRoles) -> list[int]:
    points: list[int] = []
    for side in SIDES:
        ankle = roles.side(side).ankle
        points.append(ankle)
        stack = list(motion.children[ankle])
        while stack:
            joint = stack.pop()
            points.append(joint)
            stack.extend(motion.children[joint])
    return points


def _floor_height(positions: np.ndarray, motion: BvhMotion, roles: BvhRoles) -> float:
    """Height (file units, y up) of the floor: the lowest foot point, robustly."""
    lowest = positions[:, _foot_points(motion, roles), 1].min(axis=1)
    return float(np.percentile(lowest, 1.0))


def _standing_hip_height(positions: np.ndarray, roles: BvhRoles, floor: float) -> float:
    """Hip-joint height (file units) of the figure standing: thigh + shank + ankle height.

    Bone lengths do not depend on the pose, so a clip without a standing frame (a crouch, a
    run) still measures its person; the ankle height is that of a foot on the floor.
    """
    def length(a: int, b: int) -> float:
        return float(np.median(np.linalg.norm(positions[:, a] - positions[:, b], axis=-1)))

    legs = [length(limb.hip, limb.knee) + length(limb.knee, limb.ankle)
            for limb in (roles.left, roles.right)]
    ankles = np.minimum(positions[:, roles.left.ankle, 1], positions[:, roles.right.ankle, 1])
    return float(np.mean(legs)) + max(float(np.percentile(ankles, 5.0)) - floor, 0.0)


def _choose_scale(positions: np.ndarray, roles: BvhRoles, floor: float,
                  path: str | None = None) -> tuple[str, float, float]:
    """``(unit, metres per file unit, stature in m)`` from the standing hip height."""
    standing = _standing_hip_height(positions, roles, floor)
    if not standing > 0:
        raise InputError("the legs of this BVH skeleton have no length", path)
    fits = []
    for unit, factor in UNITS.items():
        stature = standing * factor / HIP_HEIGHT_RATIO
        if STATURE_RANGE[0] <= stature <= STATURE_RANGE[1]:
            fits.append((abs(stature - REFERENCE_STATURE), unit, factor, stature))
    if fits:
        _, unit, factor, stature = min(fits)
        return unit, factor, stature
    factor = FALLBACK_HIP_HEIGHT / standing
    logger.warning("%s: no standard unit gives a human stature (standing hips at %.4g file "
                   "units); scaling the hips to %.2f m", path, standing, FALLBACK_HIP_HEIGHT)
    return "fitted", factor, FALLBACK_HIP_HEIGHT / HIP_HEIGHT_RATIO


# ----------------------------------------------------------------------------------------
# Resampling


def _interpolate(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``values`` ``(F, ...)`` sampled at ``times`` onto ``at``."""
    if len(times) == 1:
        return np.repeat(values[:1], len(at), axis=0)
    position = np.clip(at / (times[1] - times[0]), 0.0, len(times) - 1.0)
    lower = np.minimum(np.floor(position).astype(np.intp), len(times) - 2)
    weight = (position - lower).reshape((-1,) + (1,) * (values.ndim - 1))
    return (1.0 - weight) * values[lower] + weight * values[lower + 1]


def _resample_skeleton(times: np.ndarray, positions: np.ndarray, at: np.ndarray,
                       skeleton: SkeletonDefinition) -> np.ndarray:
    """Interpolate ``(F, J, 3)`` joint positions onto ``at``, keeping bone lengths.

    Each bone's direction comes from the interpolated positions and its length from the
    interpolated lengths, so a rigid bone stays exactly rigid.
    """
    if len(at) == len(times) and np.allclose(at, times, rtol=0, atol=1e-9):
        return positions.copy()
    parents, children = skeleton.bones[:, 0], skeleton.bones[:, 1]
    lengths = np.linalg.norm(positions[:, children] - positions[:, parents], axis=-1)
    moved = _interpolate(times, positions, at)
    lengths = _interpolate(times, lengths, at)
    out = moved.copy()
    for k, (parent, child) in enumerate(skeleton.bones):
        direction = moved[:, child] - moved[:, parent]
        norm = np.linalg.norm(direction, axis=-1, keepdims=True)
        ok = norm > 1e-12
        out[:, child] = np.where(
            ok, out[:, parent] + lengths[:, k : k + 1] * direction / np.where(ok, norm, 1.0),
            out[:, parent] + direction)
    return out
