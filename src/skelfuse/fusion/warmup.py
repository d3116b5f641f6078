"""Compiling the fusion kernels before the work that needs them, so compile time is said
once and stays out of every speed figure."""

from __future__ import annotations

import numpy as np

from ..model.calibration import Calibration
from ..model.frames import CameraFrame
from ..model.skeletons import get_skeleton
from .config import FusionConfig
from .fuser import Fuser
from .kernel import ticks as kernel

__all__ = ["warm_up"]


def warm_up(config: FusionConfig) -> tuple[float, bool]:
    """Compile the kernels ``config`` runs, or load them from numba's on-disk cache, by
    fusing one tick of a made-up body; returns (seconds taken, whether anything had to be
    compiled). Later calls in the process cost nothing."""
    import time

    from ..model.calibration import CameraCalibration

    misses = sum(kernel.fuse_ticks.stats.cache_misses.values())
    begin = time.perf_counter()
    small = config.with_changes(particles={"count": min(config.particles.count, 64)})
    skeleton = get_skeleton("kinect2")
    fuser = Fuser(["warm-up"], [skeleton], Calibration({"warm-up": CameraCalibration(np.eye(4))}),
                  small)
    body = np.zeros((1, skeleton.n_joints, 3))
    body[0, :, 1] = np.linspace(0.0, 1.7, skeleton.n_joints)
    body[0, :, 2] = 2.5
    frame = CameraFrame(body, np.full((1, skeleton.n_joints), 2, np.uint8), np.zeros(1, np.int64))
    fuser.step(0.0, {"warm-up": frame})
    compiled = sum(kernel.fuse_ticks.stats.cache_misses.values()) > misses
    return time.perf_counter() - begin, compiled
