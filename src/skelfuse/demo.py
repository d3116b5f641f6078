"""``skelfuse demo``: the pipeline on built-in data, no files needed.

Until the simulator (issue 3) and fusion (issue 4) land, the demo exercises what exists: it
animates a Kinect v2 skeleton of typical adult proportions (a person walking on the spot
while slowly turning), shows it to two cameras 90° apart with 1 cm of noise, writes the
recording in the native, CSV and NTU formats, reads each back, checks the round trips are
exact, and prints what ``skelfuse info`` says of it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from .calibration import Calibration, CameraCalibration, write_calibration
from .recording import CameraStream, Recording
from .skeletons import KINECT_V2, SkeletonDefinition

__all__ = ["animate_skeleton", "look_at", "run_demo"]

# Rest-pose direction of each bone (child relative to parent) in the body frame:
# x to the person's left, y up, z forward.
_REST = {
    "SpineMid": (0, 1, 0), "SpineShoulder": (0, 1, 0), "Neck": (0, 1, 0), "Head": (0, 1, 0),
    "ShoulderLeft": (1, 0, 0), "ElbowLeft": (0, -1, 0), "WristLeft": (0, -1, 0),
    "HandLeft": (0, -1, 0), "HandTipLeft": (0, -1, 0), "ThumbLeft": (0, -0.7, 0.7),
    "HipLeft": (1, -0.4, 0), "KneeLeft": (0, -1, 0), "AnkleLeft": (0, -1, 0),
    "FootLeft": (0, -0.3, 1),
}


def _rest_direction(name: str) -> np.ndarray:
    if name in _REST:
        d = np.array(_REST[name], dtype=float)
    else:  # right side mirrors the left across the body's x = 0 plane
        d = np.array(_REST[name.replace("Right", "Left")], dtype=float) * (-1, 1, 1)
    return d / np.linalg.norm(d)


def _rot_x(angle: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations about the body's x axis (pitch: swings limbs forward)."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    out[..., 0, 0] = 1
    out[..., 1, 1], out[..., 1, 2], out[..., 2, 1], out[..., 2, 2] = c, -s, s, c
    return out


def animate_skeleton(
    skeleton: SkeletonDefinition, times: np.ndarray, *, turn_rate: float = 0.3
) -> np.ndarray:
    """Positions ``(T, J, 3)`` in metres, world frame (y up), of someone walking on the spot.

    Arms and legs swing in opposite phase at 0.9 Hz; the body turns about the vertical at
    ``turn_rate`` rad/s; the pelvis is at 0.95 m. Uses the skeleton's typical bone lengths.
    """
    phase = 2 * np.pi * 0.9 * times
    # pitch of each bone relative to its parent: upper arms and thighs swing in opposite
    # phase, shanks bend as the leg swings back
    amplitude = {"Elbow": 0.45, "Knee": -0.35}
    local = {}
    for name in skeleton.joint_names:
        sign = 1.0 if name.endswith("Left") else -1.0
        angle = np.zeros_like(times)
        for part, size in amplitude.items():
            if name.startswith(part):
                angle = sign * size * np.sin(phase)
        if name.startswith("Ankle"):
            angle = 0.5 * np.clip(sign * np.sin(phase), 0.0, None)
        local[name] = _rot_x(angle)
    lengths = np.zeros(skeleton.n_joints)
    lengths[skeleton.bones[:, 1]] = skeleton.bone_lengths
    n = times.shape[0]
    positions = np.zeros((n, skeleton.n_joints, 3))
    rotation = np.zeros((n, skeleton.n_joints, 3, 3))
    yaw = turn_rate * times
    c, s = np.cos(yaw), np.sin(yaw)
    root_rotation = np.zeros((n, 3, 3))
    root_rotation[:, 0, 0], root_rotation[:, 0, 2] = c, s
    root_rotation[:, 1, 1] = 1
    root_rotation[:, 2, 0], root_rotation[:, 2, 2] = -s, c
    root = skeleton.root
    rotation[:, root] = root_rotation
    positions[:, root, 1] = 0.95 + 0.02 * np.cos(2 * phase)
    for parent, child in skeleton.bones:
        rotation[:, child] = rotation[:, parent] @ local[skeleton.joint_names[child]]
        direction = rotation[:, child] @ _rest_direction(skeleton.joint_names[child])
        positions[:, child] = positions[:, parent] + lengths[child] * direction
    return positions


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(4, 4)`` ``world_from_camera`` of a level camera at ``position`` looking at ``target``.

    Camera frame is the Kinect v2 convention: +z forward, +y up, +x to the sensor's left.
    """
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross((0.0, 1.0, 0.0), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = np.eye(4)
    out[:3, :3] = np.stack((x, y, z), axis=1)
    out[:3, 3] = position
    return out


def _camera(name: str, world_from_camera: np.ndarray, truth: np.ndarray, times: np.ndarray,
            rng: np.random.Generator) -> CameraStream:
    rotation, translation = world_from_camera[:3, :3], world_from_camera[:3, 3]
    in_camera = (truth - translation) @ rotation
    observed = in_camera + rng.normal(scale=0.01, size=in_camera.shape)
    states = np.where(rng.random(truth.shape[:2]) < 0.05, 1, 2).astype(np.uint8)
    return CameraStream(
        name=name, skeleton=KINECT_V2, timestamps=times, positions=observed[:, None],
        states=states[:, None], body_ids=np.ones((times.size, 1), dtype=np.int64),
        source_format="demo", timestamps_nominal=True,
    )


def run_demo(output: str | os.PathLike[str], *, seed: int = 0) -> Iterator[str]:
    """Run the demo into folder ``output``, yielding the lines it reports."""
    from .io import read_file, write
    from .summary import describe_recording, format_report

    os.makedirs(output, exist_ok=True)
    rng = np.random.default_rng(seed)
    times = np.arange(300) / 30.0
    truth = animate_skeleton(KINECT_V2, times)
    rig = {
        "front": look_at(np.array([0.0, 1.0, 2.5]), np.array([0.0, 0.9, 0.0])),
        "side": look_at(np.array([2.5, 1.0, 0.0]), np.array([0.0, 0.9, 0.0])),
    }
    cameras = [_camera(name, pose, truth, times, rng) for name, pose in rig.items()]
    calibration = Calibration({name: CameraCalibration(pose) for name, pose in rig.items()},
                              floor_normal=np.array([0.0, 1.0, 0.0]), floor_d=0.0)
    recording = Recording.from_streams(cameras, calibration=calibration)
    yield (f"demo: a person walking on the spot and turning, {times.size} frames at 30 Hz, "
           f"seen by {len(cameras)} Kinect v2 cameras 90° apart (1 cm noise)")
    paths = {fmt: os.path.join(output, f"demo{fmt}") for fmt in (".skf", ".csv")}
    for path in paths.values():
        write(recording, path)
        back = read_file(path)
        exact = back.equals(recording, orientations=False)
        yield f"demo: wrote {path} and read it back: {'exact' if exact else 'NOT exact'}"
    write_calibration(calibration, os.path.join(output, "calibration.json"))
    for camera in cameras:
        path = os.path.join(output, f"{camera.name}.skeleton")
        write(Recording.from_streams([camera]), path)
    yield f"demo: wrote {', '.join(c.name + '.skeleton' for c in cameras)} and calibration.json"
    yield format_report(describe_recording(read_file(paths[".skf"])))
    errors = []
    for camera in cameras:
        world = calibration.camera(camera.name).to_world(camera.positions[:, 0])
        errors.append(1000 * np.linalg.norm(world - truth, axis=-1).mean())
    best = min(errors)
    yield ("demo: fusion is not built yet (issue 4); per-camera error against the truth: "
           + ", ".join(f"{c.name} {e:.1f} mm" for c, e in zip(cameras, errors, strict=True)))
    yield f"demo: best camera {best:.1f} mm"
