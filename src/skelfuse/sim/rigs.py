"""Camera rigs: where the cameras stand and where they look.

A rig is a mapping from camera name to ``world_from_camera`` (4×4): the camera frame is the
Kinect v2 convention (+z out of the lens, +y up, +x to the sensor's left), the world frame is
y up with the floor at y = 0, and the actor starts at the origin facing +z. Presets:

=================  ==========================================================================
``front-1``        one camera in front of the actor
``thesis-90``      two cameras about 90° apart, both seeing the actor's front (thesis fig. 3.2)
``thesis-facing``  two cameras facing each other, the actor between them (thesis fig. 3.3)
``front-3``        three cameras 60° apart in front
``around-4``       four cameras at 90° steps all around
``azure-pair``     two cameras 38° apart at 1.8 m, like the shared Azure Kinect recordings
``random:SEED``    2–4 cameras at random places around the actor, from a seed
``ring:N``         N cameras (1–16) at equal steps all around, the first in front
=================  ==========================================================================
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.geometry import transform

__all__ = ["PRESETS", "look_at", "make_rig"]

#: Camera azimuths in degrees (0 = in front of the actor, +90 = on the actor's left).
PRESETS: dict[str, tuple[float, ...]] = {
    "front-1": (0.0,),
    "thesis-90": (-45.0, 45.0),
    "thesis-facing": (0.0, 180.0),
    "front-3": (-60.0, 0.0, 60.0),
    "around-4": (0.0, 90.0, 180.0, 270.0),
    "azure-pair": (-19.0, 19.0),
}

CAMERA_HEIGHT = 1.0
TARGET_HEIGHT = 0.9


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``world_from_camera`` of a level-rolled camera at ``position`` aimed at
    ``target`` (both ``(3,)`` metres, world frame)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross((0.0, 1.0, 0.0), z)  # +x is the sensor's left: up × forward
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return transform(np.stack((x, y, z), axis=1), position)


def _ring(azimuths_deg, distance: float, centre: np.ndarray, heights=None) -> dict:
    rig = {}
    for k, azimuth in enumerate(azimuths_deg):
        a = np.radians(azimuth)
        height = CAMERA_HEIGHT if heights is None else heights[k]
        position = centre + np.array([distance * np.sin(a), 0.0, distance * np.cos(a)])
        position[1] = height
        target = centre.copy()
        target[1] = TARGET_HEIGHT
        rig[f"cam{k + 1}"] = look_at(position, target)
    return rig


def make_rig(
    name: str, *, centre: np.ndarray | None = None, distance: float = 2.8
) -> dict[str, np.ndarray]:
    """The cameras of rig ``name``: camera name -> ``world_from_camera`` ``(4, 4)``.

    Parameters
    ----------
    centre:
        ``(3,)`` world point the rig surrounds (the middle of the actor's path); floor level.
    distance:
        Horizontal distance of each camera from ``centre``, metres (the ``azure-pair`` and
        random rigs choose their own).
    """
    centre = np.zeros(3) if centre is None else np.asarray(centre, dtype=np.float64)
    if name == "azure-pair":
        return _ring(PRESETS[name], 1.8, centre, heights=(1.1, 1.1))
    if name in PRESETS:
        return _ring(PRESETS[name], distance, centre)
    if name.startswith("random:"):
        try:
            seed = int(name.split(":", 1)[1])
        except ValueError:
            seed = -1
        if not 0 <= seed < 2**63:
            raise InputError(f"random rigs are named random:SEED with a whole-number seed, "
                             f"0 or more, got {name!r}")
        rng = np.random.default_rng(seed)
        count = int(rng.integers(2, 5))
        # spread azimuths so that every camera has a neighbour within 150°: overlap for
        # calibration, yet views from many sides
        start = rng.uniform(-180, 180)
        gaps = rng.dirichlet(np.ones(count)) * 360.0
        gaps = np.clip(gaps, 40.0, 150.0)
        azimuths = start + np.concatenate(([0.0], np.cumsum(gaps[:-1])))
        rig = {}
        for k, azimuth in enumerate(azimuths):
            d = rng.uniform(2.0, 3.4)
            h = rng.uniform(0.6, 1.8)
            rig.update({f"cam{k + 1}": _ring((azimuth,), d, centre, heights=(h,))["cam1"]})
        return rig
    if name.startswith("ring:"):
        try:
            count = int(name.split(":", 1)[1])
        except ValueError:
            count = 0
        if not 1 <= count <= 16:
            raise InputError(f"ring rigs are named ring:N with 1 to 16 cameras, got {name!r}")
        return _ring(tuple(360.0 * k / count for k in range(count)), distance, centre)
    raise InputError(
        f"unknown rig {name!r} (expected one of {', '.join(PRESETS)}, random:SEED or ring:N)"
    )
