"""A simulated dataset: many takes of a few fixed rigs, named as NTU RGB+D or
Northwestern-UCLA name theirs, for ``skelfuse batch``'s tests and benchmarks (and for trying
it without a dataset at hand).

Each rig is a camera preset that stays put for all its takes; each take is a different walk
(the shipped clip chained with its own turns, :func:`~skelfuse.sim.chain.chain_motion`) with
its own sensor noise, and, for the Northwestern-UCLA naming, its own camera clocks, as the
real views were cut separately.
"""

from __future__ import annotations

import os

from ..errors import InputError

__all__ = ["RIGS", "simulate_dataset", "simulate_takes", "take_names"]

#: The rig of each setup, in turn: three cameras each (as NTU RGB+D and Northwestern-UCLA).
RIGS = ("front-3", "ring:3", "random:1", "random:6")


def take_names(scheme: str, rig: int, take: int, cameras: int) -> tuple[str, list[str]]:
    """The name of take ``take`` (0-based) of setup or subject ``rig`` (1-based), as
    ``skelfuse batch`` names it, and its files' stems, one per camera."""
    if scheme == "ntu":
        rest = f"P{take // 60 + 1:03d}R001A{take % 60 + 1:03d}"
        return (f"S{rig:03d}{rest}", [f"S{rig:03d}C{c + 1:03d}{rest}" for c in range(cameras)])
    if scheme == "nwucla":
        name = f"a{take % 10 + 1:02d}_s{rig:02d}_e{take // 10:02d}"
        return name, [f"{name}_v{c + 1:02d}" for c in range(cameras)]
    raise InputError(f"unknown scheme {scheme!r} (expected ntu or nwucla)")


def simulate_takes(folder: str | os.PathLike[str], scheme: str = "ntu", rigs: int = 2,
                   takes: int = 3, *, seconds: float = 6.0, seed: int = 0,
                   clip: str = "cmu_131_01", first_rig: int = 1,
                   truth: str | os.PathLike[str] | None = None) -> list[str]:
    """Write ``rigs`` × ``takes`` simulated three-camera takes into ``folder`` (made if
    missing), named by ``scheme``: ``ntu`` as Kinect v2 ``.skeleton`` files (synchronised,
    frame k of each file one instant), ``nwucla`` as Kinect v1 CSV files with timestamps
    (each camera's clock its own). Setups (or subjects) are numbered from ``first_rig``.
    With ``truth``, each take's ground truth goes there as ``TAKE.csv`` (the fused-CSV
    layout, the simulator's world frame and clock) with its true calibration,
    ``TAKE.calibration.json`` (camera names as in the files). Returns the camera files
    written, in order."""
    from ..io.calibration import write_calibration
    from ..io.fused_csv import write_fused_csv
    from ..io.registry import FORMATS
    from ..model.calibration import Calibration
    from ..model.recording import Recording
    from .chain import chain_motion
    from .sensors import get_sensor
    from .simulate import exported, simulate

    if not 1 <= rigs <= len(RIGS):
        raise InputError(f"rigs must be from 1 to {len(RIGS)}, got {rigs!r}")
    sensor, export = {"ntu": ("kinect2", "skeleton"), "nwucla": ("kinect1", "csv")}.get(
        scheme, (None, None))
    if sensor is None:
        raise InputError(f"unknown scheme {scheme!r} (expected ntu or nwucla)")
    model = get_sensor(sensor)
    os.makedirs(folder, exist_ok=True)
    writer = FORMATS.writer(export)
    written = []
    for r in range(rigs):
        for t in range(takes):
            take_seed = seed * 100_003 + r * 1_009 + t
            motion = chain_motion([clip], seconds, skeleton=model.skeleton.name,
                                  rate=model.rate, seed=take_seed)
            result = simulate(motion, RIGS[r], sensor, take_seed)
            name, names = take_names(scheme, first_rig + r, t, len(result.recording.cameras))
            streams, calibration = exported(result, export)
            if truth is not None:
                poses = result.recording.truth
                os.makedirs(truth, exist_ok=True)
                write_fused_csv(os.path.join(os.fspath(truth), f"{name}.csv"), poses.timestamps,
                                poses.positions, poses.person_ids, poses.skeleton.joint_names)
                cameras = dict(zip((_camera(scheme, stem) for stem in names),
                                   calibration.cameras.values(), strict=True))
                write_calibration(Calibration(cameras, calibration.floor_normal,
                                              calibration.floor_d, dict(calibration.extra)),
                                  os.path.join(os.fspath(truth), f"{name}.calibration.json"))
            for stem, stream in zip(names, streams.values(), strict=True):
                path = os.path.join(os.fspath(folder), f"{stem}.{export}")
                writer.write(Recording.from_streams([stream]), path)
                written.append(path)
    return written


def simulate_dataset(output: str | os.PathLike[str], scheme: str = "ntu", rigs: int = 2,
                     takes: int = 3, *, seconds: float = 6.0, seed: int = 0,
                     clip: str = "cmu_131_01", overwrite: bool = False) -> list[str]:
    """``skelfuse simulate --dataset``: :func:`simulate_takes` into ``OUTPUT/takes`` and
    their truth into ``OUTPUT/truth``, the folder built beside ``output`` and moved into
    place (new or empty, or ``overwrite``), as ``skelfuse simulate`` writes. Returns the
    camera files written."""
    from .simulate import build_folder, check_folder

    output = os.fspath(output)
    if not seconds > 0:
        raise InputError(f"--seconds must be positive, got {seconds:g}")
    parent = check_folder(output, clip, overwrite)

    def build(folder: str) -> list[str]:
        files = simulate_takes(os.path.join(folder, "takes"), scheme, rigs, takes,
                               seconds=seconds, seed=seed, clip=clip,
                               truth=os.path.join(folder, "truth"))
        return [os.path.relpath(path, folder) for path in files]

    return build_folder(output, parent, overwrite, build)


def _camera(scheme: str, stem: str) -> str:
    """The camera's name as ``skelfuse batch`` reads it from a file stem."""
    return stem[4:8] if scheme == "ntu" else stem.rsplit("_", 1)[1]
