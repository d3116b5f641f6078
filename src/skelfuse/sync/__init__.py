"""Sync: which frame of each camera belongs to which output tick.

:mod:`~skelfuse.sync.match` holds the rule (nearest frame within a tolerance, ties to the
earlier), :mod:`~skelfuse.sync.grid` where the ticks lie, :mod:`~skelfuse.sync.framesets` the
offline stage over whole streams and :mod:`~skelfuse.sync.synchroniser` the live one, frames
pushed one at a time; both of the last two use the first two, so they choose alike.
"""

from .framesets import RawFrames, frames_for_ticks, frames_from_frameset, frames_from_recording
from .grid import grid_period, grid_ticks, tick_count, tick_grid
from .match import NO_FRAME, default_tolerance, match_frames, median_period, take_frames
from .synchroniser import CameraCounts, Frameset, SyncCounts, Synchroniser

__all__ = [
    "NO_FRAME",
    "CameraCounts",
    "Frameset",
    "RawFrames",
    "SyncCounts",
    "Synchroniser",
    "default_tolerance",
    "frames_for_ticks",
    "frames_from_frameset",
    "frames_from_recording",
    "grid_period",
    "grid_ticks",
    "match_frames",
    "median_period",
    "take_frames",
    "tick_count",
    "tick_grid",
]
