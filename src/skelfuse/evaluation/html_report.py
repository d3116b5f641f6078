"""``skelfuse report``: one self-contained HTML page a person reads instead of tables.

Every figure is a PNG drawn by matplotlib (no pyplot, no global state) and embedded in the
page as a ``data:`` URI, with the CSS in the page too, so the file opens anywhere, offline,
and asks for nothing beyond itself. The figures, for one fused person (``--person``; by
default the one estimated in the most frames):

- with ground truth: the error of each joint for the fusion, each camera and the baselines;
  the thesis's update rules compared (its table 4.1); the particle filter's error against
  its particle count (its figure 4.8, on the first :data:`PARTICLE_SECONDS` seconds);
- always: a chosen joint's trajectory (x, y, z against time; with the truth when there is
  one); left/right labels over time (each camera's labels against the fused skeleton's,
  and the fused skeleton's against the truth's); each camera's share of tracked joints and
  its weight in the fusion over time; the limb bones' lengths over time.

A figure that needs ground truth says so in its place when there is none.
"""

from __future__ import annotations

import base64
import html
import time
from collections.abc import Mapping

import numpy as np

from ..io.source import RecordingSource
from ..model.recording import PoseSequence, Recording
from .figures import PALETTE, error_per_joint_figure, new_figure, png_bytes, trajectory_figure
from .metrics import Evaluation, evaluate

__all__ = ["LONGEST_S", "PARTICLE_COUNTS", "PARTICLE_SECONDS", "build_report", "first_seconds"]

#: A longer recording is reported on its first this many seconds (an hour of figures at
#: 30 Hz is unreadable, and its observations alone would take gigabytes).
LONGEST_S = 600.0

#: Particles per joint tried for the particle-count figure, and how much of the recording.
PARTICLE_COUNTS = (100, 300, 1000, 3000, 10000)
PARTICLE_SECONDS = 10.0
#: Window of the running shares and weights, seconds.
WINDOW_S = 1.0
#: The limb bones drawn over time, by their child joints' groups.
_LIMB_GROUPS = ("arm", "leg")


def _running_mean(values: np.ndarray, width: int) -> np.ndarray:
    """``(T, ...)`` averaged over a centred window of ``width`` ticks, NaN ignored."""
    finite = np.isfinite(values)
    filled = np.where(finite, values, 0.0)
    kernel = np.ones(max(width, 1))
    def along(a):
        return np.apply_along_axis(lambda v: np.convolve(v, kernel, "same"), 0, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        return along(filled) / along(finite.astype(float))


class _Inputs:
    """The recording's observations on the fused skeleton, matched to one fused person
    (column ``column``) tick by tick (the nearest body of each camera to the fused pelvis)."""

    def __init__(self, recording: Recording, calibration, fused: PoseSequence, config,
                 column: int) -> None:
        from ..fusion.observe import frames_from_recording, observations

        prepared = observations(frames_from_recording(recording, calibration), calibration,
                                fused.skeleton, config)
        self.cameras = list(recording.camera_names)
        self.times = prepared.tick_times
        self.skeleton = fused.skeleton
        index = np.searchsorted(fused.timestamps, self.times).clip(0, fused.timestamps.size - 1)
        person = fused.positions[index, column]
        period = float(np.median(np.diff(self.times))) if self.times.size > 1 else 1 / 30
        far = np.abs(fused.timestamps[index] - self.times) > period / 2
        person[far] = np.nan
        self.fused = person  # (T, J, 3)
        self.period = period
        root = fused.skeleton.root
        bodies = prepared.positions  # (T, C, B, J, 3)
        distance = np.linalg.norm(bodies[:, :, :, root] - person[:, None, None, root], axis=-1)
        distance = np.where(np.isfinite(distance), distance, np.inf)
        nearest = distance.argmin(axis=2)  # (T, C)
        found = np.take_along_axis(distance, nearest[..., None], 2)[..., 0] < 0.7
        t, c = np.indices(nearest.shape)
        self.positions = bodies[t, c, nearest]  # (T, C, J, 3)
        self.states = prepared.states[t, c, nearest]  # (T, C, J)
        self.sigmas = prepared.sigmas[t, c, nearest]
        self.positions[~found] = np.nan
        self.states[~found] = 0
        self.found = found


def _mirrored(positions: np.ndarray, reference: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``(T,)`` 1 where ``positions`` ``(T, J, 3)`` has left and right swapped against
    ``reference`` (the swapped limbs lie nearer), 0 where not, NaN where either is absent."""
    left, right = pairs[:, 0], pairs[:, 1]
    straight = (np.linalg.norm(positions[:, left] - reference[:, left], axis=-1)
                + np.linalg.norm(positions[:, right] - reference[:, right], axis=-1))
    swapped = (np.linalg.norm(positions[:, left] - reference[:, right], axis=-1)
               + np.linalg.norm(positions[:, right] - reference[:, left], axis=-1))
    known = np.isfinite(straight + swapped)
    count = known.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        votes = np.where(known, swapped < straight, False).sum(axis=1) / count
    votes[count == 0] = np.nan
    return np.where(np.isnan(votes), np.nan, (votes > 0.5).astype(float))


def _labels_figure(inputs: _Inputs, truth_positions: np.ndarray | None) -> bytes:
    pairs = inputs.skeleton.mirror_pairs
    figure = new_figure((12, 4.5))
    ax = figure.add_subplot(1, 1, 1)
    rows = [(name, _mirrored(inputs.positions[:, c], inputs.fused, pairs))
            for c, name in enumerate(inputs.cameras)]
    if truth_positions is not None:
        rows.append(("fused vs truth", _mirrored(inputs.fused, truth_positions, pairs)))
    t = inputs.times - inputs.times[0]
    for row, (_, mirrored) in enumerate(rows):
        seen = np.isfinite(mirrored)
        ax.scatter(t[seen & (mirrored == 0)], np.full((seen & (mirrored == 0)).sum(), row),
                   s=4, color="#BBBBBB", marker="|")
        ax.scatter(t[mirrored == 1], np.full(int((mirrored == 1).sum()), row), s=10,
                   color=PALETTE[3], marker="|")
    ax.set_yticks(range(len(rows)), [name for name, _ in rows])
    ax.set_ylim(-0.7, len(rows) - 0.3)
    ax.set_xlabel("time (s)")
    ax.set_title("Left and right: red where the labels are swapped (a camera against the "
                 "fused skeleton, the fused against the truth)", fontsize=11)
    return png_bytes(figure)


def _cameras_figure(inputs: _Inputs) -> bytes:
    width = max(round(WINDOW_S / inputs.period), 1)
    tracked = (inputs.states == 2).mean(axis=2).astype(float)  # (T, C)
    tracked[~inputs.found] = 0.0
    information = np.where(inputs.states > 0, 1.0 / np.maximum(inputs.sigmas, 1e-4) ** 2, 0.0)
    total = information.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        shares = np.where(total > 0, information / total, np.nan)
    reported = np.isfinite(shares).sum(axis=2)
    weight = np.where(reported > 0, np.nansum(shares, axis=2) / np.maximum(reported, 1),
                      np.nan)
    figure = new_figure((12, 6))
    top, bottom = figure.add_subplot(2, 1, 1), figure.add_subplot(2, 1, 2, sharex=None)
    t = inputs.times - inputs.times[0]
    for c, name in enumerate(inputs.cameras):
        colour = PALETTE[c % len(PALETTE)]
        top.plot(t, 100 * _running_mean(tracked[:, c], width), color=colour, label=name)
        bottom.plot(t, 100 * _running_mean(weight[:, c], width), color=colour, label=name)
    top.set_ylabel("joints tracked (%)")
    top.set_title(f"Each camera: the share of the person's joints it tracks, and its weight in "
                  f"the fusion (inverse noise variance, averaged over joints; {WINDOW_S:g} s "
                  "window)", fontsize=10)
    bottom.set_ylabel("weight (%)")
    bottom.set_xlabel("time (s)")
    top.legend(loc="lower right", fontsize=9)
    return png_bytes(figure)


def _limb_bones(skeleton) -> list[int]:
    return [k for k, (_, child) in enumerate(skeleton.bones)
            if skeleton.groups[child] in _LIMB_GROUPS]


def _bones_figure(inputs: _Inputs) -> bytes:
    skeleton = inputs.skeleton
    bones = skeleton.bones[_limb_bones(skeleton)]
    names = skeleton.joint_names
    figure = new_figure((12, 5.5))
    ax = figure.add_subplot(1, 1, 1)
    t = inputs.times - inputs.times[0]
    fused = np.linalg.norm(inputs.fused[:, bones[:, 1]] - inputs.fused[:, bones[:, 0]], axis=-1)
    cameras = np.linalg.norm(inputs.positions[:, :, bones[:, 1]]
                             - inputs.positions[:, :, bones[:, 0]], axis=-1)
    tracked = (inputs.states[:, :, bones[:, 1]] == 2) & (inputs.states[:, :, bones[:, 0]] == 2)
    cameras = np.where(tracked, cameras, np.nan)
    for k, (parent, child) in enumerate(bones):
        colour = PALETTE[k % len(PALETTE)]
        for c in range(len(inputs.cameras)):
            ax.plot(t, 100 * cameras[:, c, k], color=colour, alpha=0.18, linewidth=0.6)
        ax.plot(t, 100 * fused[:, k], color=colour, linewidth=2,
                label=f"{names[parent]}–{names[child]}")
    ax.set_ylabel("length (cm)")
    ax.set_xlabel("time (s)")
    ax.set_title("Limb bone lengths: fused (thick) and as each camera measures them (faint)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=8, ncols=5,
              frameon=False)
    return png_bytes(figure)


def _truth_column(judged: Evaluation, truth: PoseSequence, person_id: int) -> int:
    """The truth's person (column) that the evaluation ``judged`` of the fusion matched to
    fused person ``person_id`` (0 where it matched none)."""
    for truth_id, estimate_id in judged.person_matches:
        if estimate_id == person_id:
            return int(np.flatnonzero(truth.person_ids == truth_id)[0])
    return 0


def _trajectory_figure(inputs: _Inputs, joint: str, truth: PoseSequence | None,
                       fused: PoseSequence, truth_column: int) -> bytes:
    if truth is not None:
        return png_bytes(trajectory_figure(truth, {"skelfuse": fused}, joint, truth_column))
    j = inputs.skeleton.index(joint)
    figure = new_figure((12, 7))
    t = inputs.times - inputs.times[0]
    axes = [figure.add_subplot(3, 1, a + 1) for a in range(3)]
    for a, ax in enumerate(axes):
        for c, name in enumerate(inputs.cameras):
            ax.plot(t, inputs.positions[:, c, j, a], color=PALETTE[(c + 1) % len(PALETTE)],
                    linewidth=0.8, alpha=0.7, label=name)
        ax.plot(t, inputs.fused[:, j, a], color=PALETTE[0], linewidth=2, label="skelfuse")
        ax.set_ylabel(f"{'xyz'[a]} (m)")
    axes[0].set_title(f"{inputs.skeleton.joint_names[j]}: fused and each camera (world frame)")
    axes[0].legend(loc="upper right", fontsize=9)
    axes[-1].set_xlabel("time (s)")
    return png_bytes(figure)


def _bars(values: Mapping[str, float], title: str, ylabel: str) -> bytes:
    figure = new_figure((12, 4.5))
    ax = figure.add_subplot(1, 1, 1)
    names = list(values)
    ax.bar(range(len(names)), [values[n] for n in names],
           color=[PALETTE[k % len(PALETTE)] for k in range(len(names))])
    ax.set_xticks(range(len(names)), names, fontsize=9)
    for k, name in enumerate(names):
        ax.annotate(f"{values[name]:.1f}", (k, values[name]), ha="center", va="bottom")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return png_bytes(figure)


def first_seconds(source: RecordingSource, calibration, seconds: float) -> Recording:
    """The first ``seconds`` of ``source`` on the world clock, in memory: each camera's
    frames up to then (read from disk only so far, for a source that reads on demand)."""
    offsets = {s.name: calibration.camera(s.name).time_offset for s in source.streams()}
    end = min(s.timestamps[0] + offsets[s.name] for s in source.streams() if s.n_frames)
    end += seconds
    cameras = {name: stream.between(-np.inf, end - offsets[name])
               for name, stream in source.cameras.items()}
    return Recording(cameras, calibration, source.truth, dict(source.metadata))


def _particles_figure(recording: Recording, calibration, truth: PoseSequence, config,
                      progress) -> bytes:
    from ..fusion.fuser import fuse_recording

    short = first_seconds(RecordingSource.from_recording(recording), calibration,
                          PARTICLE_SECONDS)
    errors = []
    for count in PARTICLE_COUNTS:
        progress(f"particle filter, {count:,} particles per joint")
        particle = config.with_changes(filter={"kind": "particle"},
                                       particles={"count": count})
        errors.append(evaluate(fuse_recording(short, calibration, particle), truth).mpjpe_mm)
    kalman = evaluate(fuse_recording(short, calibration, config), truth).mpjpe_mm
    figure = new_figure((12, 4.5))
    ax = figure.add_subplot(1, 1, 1)
    ax.plot(PARTICLE_COUNTS, errors, "o-", color=PALETTE[0], label="particle filter")
    ax.axhline(kalman, color=PALETTE[1], linestyle="--", label="Kalman filter")
    ax.set_xscale("log")
    ax.set_xlabel("particles per joint")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title("Error against the number of particles (the thesis's figure 4.8)")
    ax.legend()
    return png_bytes(figure)


def _section(key: str, title: str, png: bytes | None, caption: str) -> str:
    if png is None:
        body = f'<p class="missing">{html.escape(caption)}</p>'
    else:
        data = base64.b64encode(png).decode("ascii")
        body = (f'<img src="data:image/png;base64,{data}" alt="{html.escape(title)}">'
                f"<figcaption>{html.escape(caption)}</figcaption>")
    return f'<figure id="{key}" class="{"figure" if png else "absent"}"><h2>' \
           f"{html.escape(title)}</h2>{body}</figure>"


_STYLE = """body{font-family:system-ui,sans-serif;max-width:1240px;margin:2em auto;color:#222}
h1{font-size:1.6em}h2{font-size:1.15em;margin:0 0 .4em}figure{margin:2em 0}
img{max-width:100%;border:1px solid #ddd}figcaption{color:#555;font-size:.9em}
.missing{color:#777;font-style:italic}table{border-collapse:collapse;font-size:.9em}
td,th{padding:.2em .6em;border-bottom:1px solid #eee;text-align:right}
td:first-child,th:first-child{text-align:left}"""


def person_column(fused: PoseSequence, person: int | None) -> int:
    """The column of fused person id ``person`` (default: the one estimated in the most
    frames); an id the fusion lacks is an :class:`~skelfuse.errors.InputError`."""
    from ..errors import InputError

    if person is None:
        frames = np.isfinite(fused.positions[..., 0]).any(axis=2).sum(axis=0)
        return int(np.argmax(frames))
    found = np.flatnonzero(fused.person_ids == person)
    if found.size == 0:
        ids = ", ".join(str(int(i)) for i in fused.person_ids)
        raise InputError(f"no fused person {person}: the fusion has person ids {ids}")
    return int(found[0])


def build_report(recording: Recording, calibration, fused: PoseSequence, *,
                 truth: PoseSequence | None = None, config=None, joint: str | None = None,
                 person: int | None = None, title: str = "skelfuse report", progress=None,
                 rows: Mapping[str, Evaluation] | None = None) -> str:
    """The report page for ``recording`` (its cameras, world frame by ``calibration``) and
    its fusion ``fused``; ``truth`` adds the figures that need ground truth. The figures
    are of fused person id ``person`` (default: the one estimated in the most frames);
    ``joint`` (a name of the fused skeleton; default the right hand or wrist) is the one
    whose trajectory is drawn. ``rows`` are evaluations already made (the fusion first),
    else they are made here against the baselines. ``progress(text)`` hears each long
    step. Returns the HTML text."""
    from ..evaluation.baselines import baselines
    from ..fusion.config import RULES, FusionConfig
    from ..fusion.fuser import fuse_recording

    config = FusionConfig() if config is None else config
    progress = progress or (lambda text: None)
    skeleton = fused.skeleton
    if joint is None:
        joint = next(n for n in ("HandRight", "HAND_RIGHT", "WristRight", "WRIST_RIGHT",
                                 skeleton.joint_names[-1]) if n in skeleton.joint_names)
    joint = skeleton.joint_names[skeleton.index(joint)]
    column = person_column(fused, person)
    person_id = int(fused.person_ids[column])
    inputs = _Inputs(recording, calibration, fused, config, column)
    sections = []
    truth_positions, truth_column = None, 0
    if truth is not None:
        if rows is None:
            progress("judging the fusion and the baselines against the truth")
            rows = {"skelfuse": evaluate(fused, truth)}
            rows.update({name: evaluate(seq, truth) for name, seq in
                         baselines(recording).items()})
        sections.append(_section("error-per-joint", "Error of each joint",
                                 png_bytes(error_per_joint_figure(rows)),
                                 "MPJPE of every joint, mm, for the fusion, each camera and "
                                 "the baselines."))
        index = np.searchsorted(truth.timestamps, inputs.times).clip(0,
                                                                     truth.timestamps.size - 1)
        truth_column = _truth_column(next(iter(rows.values())), truth, person_id)
        truth_positions = truth.positions[index, truth_column]
    else:
        sections.append(_section("error-per-joint", "Error of each joint", None,
                                 "Needs ground truth (--truth): the error of each joint."))
    sections.append(_section("trajectory", f"Trajectory of {joint}",
                             _trajectory_figure(inputs, joint, truth, fused, truth_column),
                             "x, y and z in metres, world frame (y up), against time."))
    sections.append(_section("labels", "Left/right labels and mirrored cameras",
                             _labels_figure(inputs, truth_positions),
                             "A camera that sees the person's back reports left as right; "
                             "the fusion relabels it."))
    sections.append(_section("cameras", "Each camera's share and weight",
                             _cameras_figure(inputs),
                             "Tracked joints (inferred ones not counted) and the share of "
                             "the fusion's weight each camera holds."))
    if truth is not None:
        progress("the update rules")
        rules = {rule: evaluate(fuse_recording(recording, calibration, config.with_changes(
            rule={"rule": rule})), truth).mpjpe_mm for rule in RULES}
        sections.append(_section("rules", "The update rules compared",
                                 _bars(rules, "MPJPE of each update rule (the thesis's "
                                       "table 4.1)", "MPJPE (mm)"),
                                 "The same Kalman filter with each of the thesis's update "
                                 "rules and information-weighted fusion (covariance)."))
        sections.append(_section("particles", "Particles against error",
                                 _particles_figure(recording, calibration, truth, config,
                                                   progress),
                                 f"The particle filter on the first {PARTICLE_SECONDS:g} s, "
                                 f"{', '.join(f'{c:,}' for c in PARTICLE_COUNTS)} particles "
                                 "per joint."))
    else:
        for key, what in (("rules", "The update rules compared"),
                          ("particles", "Particles against error")):
            sections.append(_section(key, what, None,
                                     f"Needs ground truth (--truth): {what.lower()}."))
    sections.append(_section("bones", "Bone lengths over time", _bones_figure(inputs),
                             f"Each limb bone of person {person_id}, cm."))
    table = ""
    if rows:
        cells = "".join(f"<tr><td>{html.escape(name)}</td><td>{row.mpjpe_mm:.1f}</td>"
                        f"<td>{row.jitter_m_s2:.2f}</td><td>{row.lag_ms:.1f}</td></tr>"
                        for name, row in rows.items())
        table = ("<table><tr><th></th><th>MPJPE mm</th><th>jitter m/s²</th><th>lag ms</th>"
                 f"</tr>{cells}</table>")
    cameras = ", ".join(html.escape(name) for name in recording.camera_names)
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p>{len(recording.camera_names)} cameras ({cameras})"
            f", {inputs.times.size} ticks, {len(fused.person_ids)} fused people (figures of "
            f"person {person_id}); {'with' if truth is not None else 'without'} ground "
            f"truth; written {time.strftime('%Y-%m-%d %H:%M')}.</p>{table}"
            f"{''.join(sections)}</body></html>")
