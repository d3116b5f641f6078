"""``skelfuse simulate``: real motion capture seen by a rig of simulated depth cameras.

:func:`simulate` turns a motion clip (a BVH file or a shipped clip) into a
:class:`~skelfuse.model.recording.Recording` with one stream per camera, the true extrinsics as its
calibration and the true joints as its ground truth; :func:`simulate_to_folder` writes what
``skelfuse simulate`` promises (INTERFACES.md). Runs are deterministic for a seed: the same
arguments give byte-identical files.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..io.calibration import write_calibration
from ..model.calibration import Calibration, CameraCalibration
from ..model.recording import CameraStream, PoseSequence, Recording
from .camera import simulate_camera
from .rigs import make_rig
from .sensors import ErrorModel, get_sensor

__all__ = ["MAX_PEOPLE", "SimulationResult", "build_folder", "check_folder", "exported",
           "place_motion", "simulate", "simulate_to_folder"]

#: Second and later people stand this far to the first one's side (metres, world x) ...
PERSON_SPACING = 1.3
#: Where each person stands relative to the first (world x, z, metres): beside, then in a
#: second row, within a few metres of the middle, where every camera of a rig sees them.
PERSON_OFFSETS = ((0.0, 0.0), (PERSON_SPACING, -0.4), (-PERSON_SPACING, -0.4),
                  (0.65, 0.8), (-0.65, 0.8), (0.0, -1.2))
#: The most people a scene holds (what Kinect v2 and Azure Kinect track at once).
MAX_PEOPLE = len(PERSON_OFFSETS)


@dataclass
class SimulationResult:
    """A simulated recording and the frames each camera dropped.

    Attributes
    ----------
    recording:
        Cameras (dropped frames removed), calibration (true extrinsics and clock offsets) and
        ground truth ``(T, P, J, 3)`` in the world frame.
    full_streams:
        Each camera's stream with a frame for every truth frame (dropped ones empty): what a
        format without timestamps, such as NTU ``.skeleton``, must hold to stay in step.
    """

    recording: Recording
    full_streams: dict[str, CameraStream]


def place_motion(positions: np.ndarray, facing: np.ndarray, root: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Move a clip so its path is centred on the origin and it starts facing +z.

    ``positions`` ``(T, J, 3)`` and ``facing`` ``(T, 3)`` in a y-up world frame; returns both
    moved. The floor stays at y = 0.
    """
    start = facing[: max(1, min(15, len(facing)))].mean(axis=0)
    angle = np.arctan2(start[0], start[2])  # rotate the start heading onto +z
    c, s = np.cos(-angle), np.sin(-angle)
    rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    positions = positions @ rotation.T
    facing = facing @ rotation.T
    path = positions[:, root, :]
    middle = (np.nanmin(path, axis=0) + np.nanmax(path, axis=0)) / 2
    middle[1] = 0.0
    return positions - middle, facing


def simulate(
    motion: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    rig: str,
    sensor: str = "kinect2",
    seed: int = 0,
    *,
    people: int = 1,
    errors: ErrorModel | None = None,
) -> SimulationResult:
    """Simulate ``rig`` of ``sensor`` cameras watching ``motion``.

    Parameters
    ----------
    motion:
        A BVH path, shipped clip name or loaded :class:`~skelfuse.sim.retarget.MotionClip`
        (e.g. from :func:`~skelfuse.sim.chain.chain_motion`), or one per person.
    rig:
        A rig preset or ``random:SEED`` (see :mod:`skelfuse.sim.rigs`).
    people:
        How many people, 1 to :data:`MAX_PEOPLE`; with one clip for several people, each
        later person performs it a third of the clip later (standing still until then),
        placed as :data:`PERSON_OFFSETS` says.
    errors:
        Error model to use instead of the sensor preset's (e.g. ``without_errors()``).
    """
    from .retarget import MotionClip, load_motion

    model = get_sensor(sensor)
    if not isinstance(seed, int) or seed < 0:
        raise InputError(f"the seed must be a whole number, 0 or more, got {seed!r}")
    clips = [motion] if isinstance(motion, str | os.PathLike | MotionClip) else list(motion)
    if not isinstance(people, int) or not 1 <= people <= MAX_PEOPLE:
        raise InputError(f"people must be from 1 to {MAX_PEOPLE} (what a depth camera tracks "
                         f"at once), got {people!r}")
    clips = (clips * people)[:people]
    loaded = [clip if isinstance(clip, MotionClip) else
              load_motion(clip, skeleton=model.skeleton.name, rate=model.rate) for clip in clips]
    for clip in loaded:
        if clip.skeleton.name != model.skeleton.name or abs(clip.rate - model.rate) > 1e-6:
            raise InputError(f"motion {clip.name!r} is {clip.skeleton.title} at {clip.rate:g} "
                             f"Hz; the {model.title} needs {model.skeleton.title} at "
                             f"{model.rate:g} Hz")
    frames = min(len(c.timestamps) for c in loaded)
    root = model.skeleton.root
    truth = np.full((frames, people, model.skeleton.n_joints, 3), np.nan)
    facing = np.zeros((frames, people, 3))
    for p, clip in enumerate(loaded):
        positions, heading = place_motion(clip.positions, clip.facing, root)
        # a later person performing the same clip starts a third of it later, standing in
        # their first pose until then (no wrap-around, which would be a teleport)
        shift = (p * len(positions)) // 3 if p and clips[p] == clips[0] else 0
        positions = np.concatenate([np.repeat(positions[:1], shift, axis=0),
                                    positions])[:frames]
        heading = np.concatenate([np.repeat(heading[:1], shift, axis=0), heading])[:frames]
        dx, dz = PERSON_OFFSETS[p]
        positions = positions + np.array([dx, 0.0, dz])
        truth[:, p] = positions
        facing[:, p] = heading
    times = np.arange(frames) / model.rate

    path = truth[:, :, root, :].reshape(-1, 3)
    centre = (np.nanmin(path, axis=0) + np.nanmax(path, axis=0)) / 2
    centre[1] = 0.0
    reach = float(np.nanmax(np.linalg.norm((path - centre)[:, [0, 2]], axis=1)))
    # a long walk passes through the capture volume rather than stretching the rig
    cameras = make_rig(rig, centre=centre, distance=float(np.clip(reach + 1.2, 2.8, 3.5)))

    streams, full, calibration = [], {}, {}
    for k, (name, world_from_camera) in enumerate(cameras.items()):
        rng = np.random.default_rng([seed, k])
        stream, delivered, offset = simulate_camera(
            name, world_from_camera, truth, facing, times, model, rng, errors)
        full[name] = _emptied(stream, delivered)
        streams.append(_kept(stream, delivered))
        calibration[name] = CameraCalibration(world_from_camera, offset)
    metadata = {
        "simulation": {
            "motion": [str(c.source) for c in loaded],
            "rig": rig,
            "sensor": model.name,
            "seed": seed,
            "people": people,
        }
    }
    recording = Recording.from_streams(
        streams,
        calibration=Calibration(calibration, floor_normal=np.array([0.0, 1.0, 0.0]),
                                floor_d=0.0, extra={"source": "simulation (true extrinsics)"}),
        truth=PoseSequence(times, truth, np.arange(people), model.skeleton),
        metadata=metadata,
    )
    return SimulationResult(recording, full)


def _kept(stream: CameraStream, delivered: np.ndarray) -> CameraStream:
    return CameraStream(
        name=stream.name, skeleton=stream.skeleton, timestamps=stream.timestamps[delivered],
        positions=stream.positions[delivered], states=stream.states[delivered],
        body_ids=stream.body_ids[delivered], source_format=stream.source_format,
        metadata=stream.metadata,
    )


def _emptied(stream: CameraStream, delivered: np.ndarray) -> CameraStream:
    positions = stream.positions.copy()
    states = stream.states.copy()
    body_ids = stream.body_ids.copy()
    positions[~delivered] = np.nan
    states[~delivered] = 0
    body_ids[~delivered] = -1
    return CameraStream(
        name=stream.name, skeleton=stream.skeleton, timestamps=stream.timestamps,
        positions=positions, states=states, body_ids=body_ids,
        source_format=stream.source_format, metadata=stream.metadata,
    )


def simulate_to_folder(
    motion: str,
    rig: str,
    output: str | os.PathLike[str],
    sensor: str = "kinect2",
    seed: int = 0,
    *,
    export: str | None = None,
    people: int = 1,
    overwrite: bool = False,
) -> list[str]:
    """Simulate and write into folder ``output``; returns the paths written.

    Writes ``recording.skf`` (cameras, true calibration, ground truth), ``calibration.json``,
    ``truth.csv`` (the output CSV layout, world frame) and, with ``export``, one file per
    camera: ``<camera>.skeleton`` (NTU layout, Kinect v2 only; dropped frames are frames
    without bodies so that frame k of every file is one instant) or ``<camera>.csv``.

    ``output`` must be new or empty, unless ``overwrite`` (then it is replaced, whatever it
    held); its parent folder must exist. The folder is built beside it and renamed into
    place, so it never holds a mix of two runs, nor half of one after Ctrl-C.
    """
    output = os.fspath(output)
    if export not in (None, "skeleton", "csv"):
        raise InputError(f"unknown export {export!r} (expected skeleton or csv)")
    if export == "skeleton" and get_sensor(sensor).skeleton.name != "kinect_v2":
        raise InputError(f"--export skeleton writes NTU RGB+D files, which hold Kinect v2 "
                         f"joints; sensor {sensor!r} is not a Kinect v2")
    parent = check_folder(output, motion, overwrite)
    result = simulate(motion, rig, sensor, seed, people=people)
    return build_folder(output, parent, overwrite,
                        lambda folder: _write_simulation(result, folder, export))


def build_folder(output: str, parent: str, overwrite: bool, build) -> list[str]:
    """Run ``build(folder) -> names`` on a new folder beside ``output`` (in ``parent``),
    then move it into place (replacing ``output`` with ``overwrite``), so ``output`` never
    holds a mix of two runs, nor half of one after Ctrl-C; returns the paths written."""
    building = tempfile.mkdtemp(prefix=f".{os.path.basename(os.path.abspath(output))}.",
                                suffix=".tmp", dir=parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(building, 0o777 & ~umask)
        names = build(building)
        if os.path.isdir(output):
            if overwrite:
                old = tempfile.mkdtemp(prefix=f".{os.path.basename(output)}.", suffix=".old",
                                       dir=parent)
                os.rename(output, os.path.join(old, "folder"))
                os.rename(building, output)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rmdir(output)  # empty, as checked
                os.rename(building, output)
        else:
            os.rename(building, output)
    except BaseException:
        shutil.rmtree(building, ignore_errors=True)
        raise
    return [os.path.join(output, name) for name in names]


def check_folder(output: str, motion, overwrite: bool) -> str:
    """The parent folder of ``output``, once ``output`` may be written (see
    :func:`simulate_to_folder`)."""
    from ..io.atomic import output_folder

    parent = output_folder(output, "simulate")
    if os.path.isdir(output):
        held = sorted(os.listdir(output))
        if held and not overwrite:
            raise InputError(f"is not empty (it holds {len(held)} entries, such as "
                             f"{held[0]!r}): give a new or empty folder, or --overwrite to "
                             "replace it and everything in it", output)
        if held and isinstance(motion, str | os.PathLike) and os.path.exists(motion):
            inside = os.path.commonpath([os.path.realpath(output),
                                         os.path.realpath(motion)])
            if inside == os.path.realpath(output):
                raise InputError("holds the motion clip, which --overwrite would delete",
                                 output)
    return parent


def exported(result: SimulationResult, export: str | None
             ) -> tuple[dict[str, CameraStream], Calibration]:
    """What an export of ``result`` writes: each camera's stream and the calibration that
    goes with the files. A format without timestamps (``.skeleton``) keeps every frame
    (dropped ones empty) to stay in step with the other cameras, and its frame k is world
    frame k, so its calibration has no clock offsets (``recording.skf`` keeps them)."""
    recording = result.recording
    calibration = recording.calibration
    if export != "skeleton":
        return dict(recording.cameras), calibration
    calibration = Calibration(
        {name: CameraCalibration(cam.world_from_camera, 0.0, cam.extra)
         for name, cam in calibration.cameras.items()},
        calibration.floor_normal, calibration.floor_d,
        {**calibration.extra, "time_offsets": "zero: for the exported .skeleton files"})
    return {name: result.full_streams[name] for name in recording.cameras}, calibration


def _write_simulation(result: SimulationResult, folder: str, export: str | None) -> list[str]:
    """Write a simulation's files into ``folder``; returns their names."""
    from ..io.fused_csv import write_fused_csv
    from ..io.registry import FORMATS, get_format

    recording = result.recording
    written = []

    def out(name: str) -> str:
        written.append(name)
        return os.path.join(folder, name)

    get_format("native").write(recording, out("recording.skf"), created=None)
    streams, calibration = exported(result, export)
    write_calibration(calibration, out("calibration.json"))
    truth = recording.truth
    write_fused_csv(out("truth.csv"), truth.timestamps, truth.positions, truth.person_ids,
                    truth.skeleton.joint_names)
    if export is not None:
        writer = FORMATS.writer(export)
        for name, stream in streams.items():
            writer.write(Recording.from_streams([stream]), out(f"{name}.{export}"))
    return written
