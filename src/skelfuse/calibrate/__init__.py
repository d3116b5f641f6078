"""Calibration from the user's own skeleton: each camera's pose, clock offset and the floor.

:func:`calibrate` is the full method (see :mod:`skelfuse.calibrate.rig`);
:func:`kabsch_calibration` the plain baseline it is measured against.
"""

from .baseline import kabsch_calibration
from .rig import calibrate

__all__ = ["calibrate", "kabsch_calibration"]
