"""The report's figures: error per joint, and the trajectory of one joint over time.

Two PNGs in the spirit of the thesis's figures 4.14–4.15 (chapter 4.2.5, a hand's loop under
different filters), written by ``skelfuse demo`` and ``skelfuse fuse --report``:

- :func:`plot_error_per_joint`: grouped bars of the MPJPE of every joint (mm), one bar per
  row (the estimate and each baseline), joints in the skeleton's order;
- :func:`plot_trajectory`: x, y and z (metres, world frame) of one joint against time
  (seconds), the truth as a thick line and each estimate as a thinner one on top.

Matplotlib is imported inside the functions, so ``skelfuse --help`` and every stage that draws
nothing never pay for it. No pyplot: each call builds its own :class:`matplotlib.figure.Figure`
on a :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, touches no global state (no
``rcParams``, no backend switch), needs no display and is safe to run from several threads.
Every file is written atomically (:func:`skelfuse.io.atomic.atomic_open`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from os import PathLike, fspath
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_open
from ..model.recording import PoseSequence
from ..sync.match import median_period
from .metrics import Evaluation, align_to_truth, check_pose_sequence

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "ERROR_PER_JOINT_FILE",
    "PALETTE",
    "error_per_joint_figure",
    "new_figure",
    "plot_error_per_joint",
    "plot_trajectory",
    "png_bytes",
    "readable_joint_name",
    "trajectory_figure",
    "trajectory_file",
    "write_report",
]

#: Okabe & Ito's colour-blind-safe palette (Color Universal Design), yellow last: it is the
#: one that fades on white. Rows past the seventh reuse the colours with another hatch or dash.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442")
_HATCHES = ("", "//", "..", "xx")
_DASHES = ("-", "--", "-.", ":")

#: 1200 × 700 px at 100 dpi.
FIGURE_SIZE_IN = (12.0, 7.0)
DPI = 100

# font sizes in points (at 100 dpi one point is 1.39 px)
_TITLE_PT = 15
_LABEL_PT = 13
_TICK_PT = 11
_LEGEND_PT = 11

#: File name of the error-per-joint figure in a report folder.
ERROR_PER_JOINT_FILE = "error_per_joint.png"

#: A trajectory line bridges gaps of up to this many truth frames; a longer dropout shows as a
#: break. Without bridging, an estimate at half the truth's rate would match every other truth
#: frame only, and a line through isolated points draws nothing.
_BRIDGE_FRAMES = 3.0


# --------------------------------------------------------------------------------------
# Helpers


def readable_joint_name(name: str) -> str:
    """``"HandTipRight"`` → ``"Hand tip right"``, ``"SPINE_NAVEL"`` → ``"Spine navel"``."""
    words = re.sub(r"(?<=[a-z0-9])(?=[A-Z])", " ", name.replace("_", " ")).split()
    return " ".join(words).capitalize()


def trajectory_file(joint: str) -> str:
    """File name of a joint's trajectory figure in a report folder: ``trajectory_<joint>.png``."""
    return f"trajectory_{joint}.png"


def new_figure(size: tuple[float, float] = FIGURE_SIZE_IN) -> Figure:
    """A figure of ``size`` inches at :data:`DPI`, constrained layout, on its own canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: str | PathLike[str]) -> None:
    """Write ``figure`` as a PNG of exactly its pixel size, atomically."""
    # no bbox_inches="tight": it would change the pixel size; constrained layout fits instead
    with atomic_open(path, "wb") as f:
        figure.savefig(f, format="png", dpi=DPI)


def png_bytes(figure: Figure) -> bytes:
    """``figure`` as PNG bytes, as :func:`_save` would write it."""
    import io

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def _style(ax) -> None:
    ax.grid(True, color="#cccccc", linewidth=0.8)
    ax.set_axisbelow(True)
    ax.tick_params(labelsize=_TICK_PT)


def _legend(ax, n_entries: int) -> None:
    """One legend above the plots, under the title, so it never hides data."""
    # an axes legend, not a figure one: constrained layout stacks it under the suptitle;
    # long labels (over 30 characters) go two to a row so the legend fits the figure
    labels = ax.get_legend_handles_labels()[1]
    widest = max((len(label) for label in labels), default=0)
    most = 2 if widest > 30 else 3
    ncols = n_entries if n_entries <= most else min(most, (n_entries + 1) // 2)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.01), ncols=ncols,
              fontsize=_LEGEND_PT, frameon=False, borderaxespad=0.0)


def _check_person(truth: PoseSequence, person: int) -> None:
    n_persons = truth.person_ids.shape[0]
    if not (isinstance(person, int | np.integer) and 0 <= person < n_persons):
        ids = ", ".join(str(int(i)) for i in truth.person_ids) or "none"
        raise InputError(
            f"person {person!r} is not a person index of the truth: expected 0..{n_persons - 1} "
            f"(the truth has {n_persons} person(s), ids {ids})"
        )


def _bridge_gaps(
    times: np.ndarray, values: np.ndarray, max_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Drop non-finite points of ``(T,)`` times / ``(T, 3)`` values, breaking longer gaps.

    Consecutive finite points further apart than ``max_gap`` seconds get a NaN between them,
    so the plotted line stops there instead of drawing a straight bridge across a dropout.
    """
    finite = np.isfinite(values).all(axis=-1)
    times, values = times[finite], values[finite]
    if times.size < 2:
        return times, values
    breaks = np.flatnonzero(np.diff(times) > max_gap) + 1
    return (np.insert(times, breaks, np.nan),
            np.insert(values, breaks, np.full(3, np.nan), axis=0))


# --------------------------------------------------------------------------------------
# Error per joint


def plot_error_per_joint(rows: Mapping[str, Evaluation], path: str | PathLike[str]) -> None:
    """Draw :func:`error_per_joint_figure` of ``rows`` and write it to ``path``, a PNG."""
    _save(error_per_joint_figure(rows), path)


def error_per_joint_figure(rows: Mapping[str, Evaluation]) -> Figure:
    """The MPJPE of every joint (mm) as grouped vertical bars.

    Parameters
    ----------
    rows:
        Evaluations by name, in legend order: the estimate first, then the baselines (as
        :func:`skelfuse.evaluation.report.format_table` takes them). All must be of the same
        truth, so share ``joint_names``; a joint a row never estimated (NaN) has no bar there.

    Returns the 1200 × 700 px figure.

    Raises
    ------
    InputError
        No rows, or rows evaluated on different skeletons.
    """
    if not rows:
        raise InputError("no evaluations to plot: the error-per-joint figure needs a row")
    names = list(rows)
    joint_names = rows[names[0]].joint_names
    for name in names[1:]:
        if rows[name].joint_names != joint_names:
            raise InputError(
                f"row {name!r} was evaluated on other joints than row {names[0]!r}: "
                "every row of the figure must be judged against the same truth"
            )
    values = np.array([rows[n].mpjpe_per_joint_mm for n in names], dtype=np.float64)

    figure = new_figure()
    ax = figure.add_subplot()
    n_rows, n_joints = values.shape
    group = 0.82  # share of a joint's slot the bars fill; the rest separates the joints
    width = group / n_rows
    centres = np.arange(n_joints, dtype=np.float64)
    for k, name in enumerate(names):
        shown = np.isfinite(values[k])
        offset = (k - (n_rows - 1) / 2) * width
        overall = rows[name].mpjpe_mm
        label = f"{name} (MPJPE {overall:.1f} mm)" if np.isfinite(overall) else f"{name} (n/a)"
        ax.bar(
            centres[shown] + offset, values[k, shown], width=width,
            color=PALETTE[k % len(PALETTE)],
            hatch=_HATCHES[(k // len(PALETTE)) % len(_HATCHES)],
            edgecolor="white", linewidth=0.4, label=label,
        )
    ax.set_xticks(centres, [readable_joint_name(j) for j in joint_names],
                  rotation=45, ha="right", rotation_mode="anchor")
    ax.set_xlim(-0.6, n_joints - 0.4)
    ax.set_xlabel("joint", fontsize=_LABEL_PT)
    ax.set_ylabel("MPJPE (mm)", fontsize=_LABEL_PT)
    figure.suptitle("Mean per-joint position error against the ground truth",
                    fontsize=_TITLE_PT)
    _style(ax)
    ax.grid(False, axis="x")  # vertical lines would cut through the groups
    ax.set_ylim(bottom=0)
    _legend(ax, n_rows)
    return figure


# --------------------------------------------------------------------------------------
# Trajectory of one joint


def plot_trajectory(
    truth: PoseSequence,
    estimates: Mapping[str, PoseSequence],
    joint: str,
    path: str | PathLike[str],
    person: int = 0,
) -> None:
    """Draw :func:`trajectory_figure` and write it to ``path``, a PNG replaced atomically."""
    _save(trajectory_figure(truth, estimates, joint, person), path)


def trajectory_figure(
    truth: PoseSequence,
    estimates: Mapping[str, PoseSequence],
    joint: str,
    person: int = 0,
) -> Figure:
    """x, y, z (m, world frame) of one joint against time (s): a 1200 × 700 px figure.

    Three stacked panels share the time axis, in seconds since the truth's first frame. The
    truth is a thick translucent black line; each estimate a thinner coloured one on top,
    labelled with its mean error on this joint.

    Parameters
    ----------
    truth:
        Ground truth, world frame, metres, seconds on the world clock.
    estimates:
        Pose sequences by name, in legend order. Each is brought onto the truth as
        :func:`skelfuse.evaluation.metrics.evaluate` does it
        (:func:`skelfuse.evaluation.metrics.align_to_truth`):
        every truth frame takes the estimate frame nearest in time within half the truth's
        median period (:func:`skelfuse.sync.match_frames`), persons go by least distance, and
        joints by name. Gaps of up to three truth frames are bridged, so an estimate at a lower
        rate still draws a line; a longer dropout shows as a break.
    joint:
        Joint name on the truth's skeleton (``"HandRight"``; case and ``_`` do not matter).
    person:
        Index of the person in the truth (into ``truth.person_ids``), not the person id.

    Raises
    ------
    InputError
        An unknown joint name (the message lists the valid ones), a person index out of range,
        unusable timestamps, or an estimate whose joints the truth's skeleton lacks.
    """
    j = truth.skeleton.index(joint)
    _check_person(truth, person)
    check_pose_sequence(truth, "truth")
    t0 = truth.timestamps[0]
    times = truth.timestamps - t0
    max_gap = (_BRIDGE_FRAMES + 0.5) * median_period(truth.timestamps)
    reference = truth.positions[:, person, j]  # (T, 3) metres
    lines = []
    for name, estimate in estimates.items():
        aligned = align_to_truth(estimate, truth).positions[:, person, j]  # (T, 3)
        distance = np.linalg.norm(aligned - reference, axis=-1)
        distance = distance[np.isfinite(distance)]
        label = (f"{name} (mean error {distance.mean() * 1000.0:.1f} mm)" if distance.size
                 else f"{name} (no estimate of this joint)")
        lines.append((label, *_bridge_gaps(times, aligned, max_gap)))

    figure = new_figure()
    axes = figure.subplots(3, 1, sharex=True)
    truth_times, truth_values = _bridge_gaps(times, reference, max_gap)
    for axis, ax in enumerate(axes):
        ax.plot(truth_times, truth_values[:, axis], color="black", linewidth=4.0, alpha=0.4,
                solid_capstyle="round", label="ground truth", zorder=2)
        for k, (label, line_times, values) in enumerate(lines):
            ax.plot(line_times, values[:, axis], color=PALETTE[k % len(PALETTE)],
                    linestyle=_DASHES[(k // len(PALETTE)) % len(_DASHES)], linewidth=1.5,
                    label=label, zorder=3)
        ax.set_ylabel(f"{'xyz'[axis]} (m)", fontsize=_LABEL_PT)
        _style(ax)
    axes[-1].set_xlabel("time since the first truth frame (s)", fontsize=_LABEL_PT)
    axes[-1].set_xlim(times[0], times[-1] if times[-1] > times[0] else times[0] + 1.0)
    pid = int(truth.person_ids[person])
    figure.suptitle(
        f"{readable_joint_name(truth.skeleton.joint_names[j])} trajectory (person {pid}), "
        "world frame", fontsize=_TITLE_PT,
    )
    _legend(axes[0], 1 + len(lines))
    return figure


# --------------------------------------------------------------------------------------
# The report


def write_report(
    folder: str | PathLike[str],
    truth: PoseSequence,
    estimates: Mapping[str, PoseSequence],
    rows: Mapping[str, Evaluation],
    joint: str = "HandRight",
) -> list[str]:
    """Write ``error_per_joint.png`` and ``trajectory_<joint>.png`` into ``folder``.

    ``folder`` is created if needed. ``rows`` go to :func:`plot_error_per_joint`, ``truth``
    and ``estimates`` to :func:`plot_trajectory` of ``joint`` for the truth's first person;
    the file takes the skeleton's own spelling of the joint (``trajectory_HandRight.png``).
    The joint is checked before anything is written.

    Returns
    -------
    list of str
        The paths written, in that order.
    """
    canonical = truth.skeleton.joint_names[truth.skeleton.index(joint)]
    folder = fspath(folder)
    os.makedirs(folder, exist_ok=True)
    paths = [os.path.join(folder, ERROR_PER_JOINT_FILE),
             os.path.join(folder, trajectory_file(canonical))]
    plot_error_per_joint(rows, paths[0])
    plot_trajectory(truth, estimates, canonical, paths[1])
    return paths
