"""Whole datasets: ``skelfuse batch`` calibrates each rig once and fuses every take, on Dask
or in this process, resumably.

- :mod:`.naming`: which files make which take of which rig (``ntu``, ``nwucla``, a pattern);
- :mod:`.tasks`: the two tasks, calibrate a rig and fuse a take, plain data in and out;
- :mod:`.state`: what the output folder holds between runs (done takes, ``summary.csv``);
- :mod:`.engine`: :func:`run_batch`, the Dask and serial engines and the progress display.

See ``docs/batch.md``.
"""

from .engine import ENGINES, BatchResult, Progress, batch_settings, run_batch
from .naming import SCHEMES, Plan, Rig, Take, discover

__all__ = ["ENGINES", "SCHEMES", "BatchResult", "Plan", "Progress", "Rig", "Take",
           "batch_settings", "discover", "run_batch"]
