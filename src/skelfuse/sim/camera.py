"""One simulated camera: which joints it sees, how it labels them, how it errs.

Pure functions on arrays. Inputs are the true joints in the world frame, ``(T, P, J, 3)``
metres (T frames, P people), the people's facing directions ``(T, P, 3)``, the camera's
``world_from_camera`` and a :class:`~skelfuse.sim.sensors.SensorModel`; the output is what the
camera's skeleton tracker would report, as a :class:`~skelfuse.model.recording.CameraStream`.

What is modelled, in order: the tracker's skeleton scale; capture phase; projection into the
camera; detection (the pelvis must be in view); field of view and range (joints outside are
inferred, far outside not tracked); self- and mutual occlusion by body capsules (occluded
joints are inferred); the back view (a camera behind the person reports the skeleton
mirrored, since the tracker assumes a person faces it, with more noise and more inferred
joints); extremity flicker; static biases; slow and fast correlated noise growing with depth;
outlier spikes that still claim "tracked"; dropped frames; clock offset and jitter; body ids
that change when a person is lost and found again.
"""

from __future__ import annotations

import numpy as np

from ..model.recording import STATE_INFERRED, STATE_NOT_TRACKED, STATE_TRACKED, CameraStream
from ..model.skeletons import SkeletonDefinition
from .sensors import ErrorModel, SensorModel

__all__ = ["CAPSULE_RADIUS", "ar1_noise", "occluded", "simulate_camera", "smooth_noise"]

#: Radius of the capsule around a bone, by the child joint's group, metres.
CAPSULE_RADIUS = {"torso": 0.12, "head": 0.09, "arm": 0.045, "hand": 0.035, "leg": 0.065,
                  "foot": 0.04}
#: Kinect-style body ids: large 64-bit integers.
BODY_ID_BASE = 72057594037927936


def ar1_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float,
              correlation: float) -> np.ndarray:
    """Stationary first-order autoregressive noise along axis 0, per-element σ ``sigma``.

    ``x[t] = ρ x[t-1] + sqrt(1 - ρ²) σ e[t]``; returns ``shape`` float64.
    """
    out = np.empty(shape)
    if sigma == 0:
        out[:] = 0.0
        return out
    innovations = rng.standard_normal(shape) * (sigma * np.sqrt(1.0 - correlation**2))
    out[0] = rng.standard_normal(shape[1:]) * sigma
    for t in range(1, shape[0]):
        out[t] = correlation * out[t - 1] + innovations[t]
    return out


def smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float,
                 correlation: float) -> np.ndarray:
    """Smooth stationary noise along axis 0: white noise through the AR(1) filter twice.

    A second-order process drifts like the pose-dependent errors of a skeleton tracker: slowly
    and without frame-to-frame steps, so it adds little to jitter. Its autocorrelation at lag
    k is ``ρ^k (1 + k (1 - ρ²) / (1 + ρ²))``; the result is scaled to per-element σ ``sigma``.
    """
    if sigma == 0:
        return np.zeros(shape)
    burn_in = int(np.ceil(6.0 / max(1e-3, 1.0 - correlation)))
    steps = shape[0] + burn_in
    white = rng.standard_normal((steps, *shape[1:]))
    once = np.empty_like(white)
    twice = np.empty_like(white)
    once[0] = white[0]
    twice[0] = once[0]
    for t in range(1, steps):
        once[t] = correlation * once[t - 1] + white[t]
        twice[t] = correlation * twice[t - 1] + once[t]
    variance = (1 + correlation**2) / (1 - correlation**2) ** 3
    return twice[burn_in:] * (sigma / np.sqrt(variance))


def _markov_runs(rng: np.random.Generator, shape: tuple[int, ...], share: float,
                 mean_run: float) -> np.ndarray:
    """Boolean ``shape`` (time first): on in runs of ``mean_run`` frames, ``share`` of the time."""
    if share <= 0:
        return np.zeros(shape, bool)
    leave = 1.0 / max(mean_run, 1.0)
    enter = min(1.0, share * leave / max(1e-9, 1.0 - share))
    state = rng.random(shape[1:]) < share
    uniform = rng.random(shape)
    out = np.empty(shape, bool)
    for t in range(shape[0]):
        state = np.where(state, uniform[t] >= leave, uniform[t] < enter)
        out[t] = state
    return out


def _capsules(skeleton: SkeletonDefinition) -> tuple[np.ndarray, np.ndarray]:
    """Bones as capsules: ``(K, 2)`` joint indices and ``(K,)`` radii, metres."""
    bones = skeleton.bones
    radii = np.array([CAPSULE_RADIUS[skeleton.groups[c]] for _, c in bones])
    return bones, radii


def occluded(
    joints_camera: np.ndarray, skeleton: SkeletonDefinition, margin: float = 0.0
) -> np.ndarray:
    """Which joints a body part hides from the camera at the origin.

    Parameters
    ----------
    joints_camera:
        ``(T, P, J, 3)`` metres in the camera frame (NaN for absent people).
    margin:
        Extra clearance added to every capsule radius, metres.

    Returns
    -------
    ``(T, P, J)`` bool: the ray from the camera to the joint passes through a capsule of any
    person (bones touching the joint excluded) in front of the joint.
    """
    t_count, people, n_joints, _ = joints_camera.shape
    bones, radii = _capsules(skeleton)
    # capsules of every person: (T, P*K, 2, 3)
    ends = joints_camera[:, :, bones, :].reshape(t_count, people * len(bones), 2, 3)
    a, b = ends[:, :, 0], ends[:, :, 1]
    radius = np.tile(radii, people) + margin
    # a bone that holds joint j, or j's parent, cannot hide it (the joint sits in it)
    parents = skeleton.parents
    touching = np.zeros((n_joints, len(bones)), bool)
    for j in range(n_joints):
        near = {j, int(parents[j])} - {-1}
        touching[j] = [(int(a) in near) or (int(b) in near) for a, b in bones]
    q = joints_camera.reshape(t_count, people * n_joints, 1, 3)  # ray ends, origin at 0
    a_ = a[:, None]
    d2 = (b - a)[:, None]
    # closest points between segment [0, q] and segment [a, a + d2] (Ericson's method)
    d1 = q
    r = -a_
    aa = np.einsum("...i,...i", d1, d1)
    ee = np.einsum("...i,...i", d2, d2)
    ff = np.einsum("...i,...i", d2, r)
    cc = np.einsum("...i,...i", d1, r)
    bb = np.einsum("...i,...i", d1, d2)
    denominator = aa * ee - bb * bb
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(denominator > 1e-12, np.clip((bb * ff - cc * ee) / denominator, 0, 1), 0)
        t = (bb * s + ff) / ee
        t = np.clip(t, 0, 1)
        s = np.clip((bb * t - cc) / aa, 0, 1)
    closest_ray = d1 * s[..., None]
    closest_bone = a_ + d2 * t[..., None]
    distance = np.linalg.norm(closest_ray - closest_bone, axis=-1)
    depth_to_joint = np.sqrt(aa)
    in_front = s * depth_to_joint < depth_to_joint - radius
    hits = (distance < radius) & in_front
    exclude = np.zeros((people * n_joints, people * len(bones)), bool)
    for p in range(people):
        exclude[p * n_joints:(p + 1) * n_joints, p * len(bones):(p + 1) * len(bones)] = touching
    hits &= ~exclude
    hits &= np.isfinite(distance)
    return hits.any(axis=-1).reshape(t_count, people, n_joints)


def _angles(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical angle off the optical axis, degrees, of camera-frame points."""
    with np.errstate(invalid="ignore", divide="ignore"):
        horizontal = np.degrees(np.arctan2(points[..., 0], points[..., 2]))
        vertical = np.degrees(np.arctan2(points[..., 1], points[..., 2]))
    return np.abs(horizontal), np.abs(vertical)


def simulate_camera(
    name: str,
    world_from_camera: np.ndarray,
    truth_world: np.ndarray,
    facing_world: np.ndarray,
    truth_times: np.ndarray,
    sensor: SensorModel,
    rng: np.random.Generator,
    errors: ErrorModel | None = None,
) -> tuple[CameraStream, np.ndarray, float]:
    """What one camera reports of people moving as ``truth_world``.

    Parameters
    ----------
    truth_world:
        ``(T, P, J, 3)`` metres, world frame, sampled at ``truth_times`` ``(T,)`` seconds
        (uniform, the sensor's rate); NaN where a person is absent.
    facing_world:
        ``(T, P, 3)`` unit horizontal vectors the people face.
    errors:
        Error model to use instead of the sensor's own.

    Returns
    -------
    stream, delivered, clock_offset:
        The camera's stream with one frame per truth frame (timestamps on the camera clock),
        ``(T,)`` bool of the frames it actually delivered (the rest were dropped), and the
        seconds to add to its timestamps to reach the world clock (the calibration's
        ``time_offset``).
    """
    errors = sensor.errors if errors is None else errors
    skeleton = sensor.skeleton
    t_count, people, n_joints, _ = truth_world.shape
    period = 1.0 / sensor.rate
    rotation, centre = world_from_camera[:3, :3], world_from_camera[:3, 3]
    root = skeleton.root

    # the tracker's idea of the person's size: bone lengths scaled about the pelvis
    scale = 1.0 + errors.bone_scale * rng.standard_normal(people)
    pelvis = truth_world[:, :, root : root + 1]
    world = pelvis + scale[None, :, None, None] * (truth_world - pelvis)
    # capture instants a little off the world ticks: shift along the motion
    phase = errors.capture_phase * rng.standard_normal()
    velocity = np.gradient(world, truth_times, axis=0) if t_count > 1 else np.zeros_like(world)
    world = world + phase * velocity

    camera = (world - centre) @ rotation  # (T, P, J, 3) in the camera frame
    facing = facing_world @ rotation
    horizontal, vertical = _angles(camera)
    depth = camera[..., 2]
    half_h, half_v = sensor.fov_horizontal / 2, sensor.fov_vertical / 2
    in_view = (horizontal <= half_h) & (vertical <= half_v) & (depth >= sensor.min_depth) & (
        depth <= sensor.max_depth)
    far_out = (horizontal > half_h + 12) | (vertical > half_v + 12) | (
        depth > sensor.max_depth + 0.5) | (depth < sensor.min_depth - 0.2) | ~np.isfinite(depth)
    detected = in_view[..., root] & (in_view.mean(axis=-1) >= 0.5)

    # the back view: the tracker assumes the person faces it and mirrors the labels
    to_camera = -camera[:, :, root, :]
    to_camera[..., 1] = 0.0
    facing_flat = facing.copy()
    facing_flat[..., 1] = 0.0
    back = np.einsum("tpi,tpi->tp", facing_flat, to_camera) < 0

    hidden = occluded(camera, skeleton, errors.occlusion_margin)
    extremity = np.array([g in ("hand", "foot") for g in skeleton.groups])
    flicker = _markov_runs(rng, (t_count, people, n_joints), errors.extremity_inferred_share, 5.0)
    flicker &= extremity
    back_extra = _markov_runs(rng, (t_count, people, n_joints), errors.back_inferred_share, 8.0)
    inferred = ~in_view | hidden | flicker | (back[..., None] & back_extra)
    states = np.where(inferred, STATE_INFERRED, STATE_TRACKED).astype(np.uint8)
    states[far_out] = STATE_NOT_TRACKED

    # errors, in the camera frame
    depth_factor = (np.clip(np.nan_to_num(depth, nan=1.0), 0.3, None)
                    / errors.reference_depth) ** errors.depth_exponent
    group = np.array([errors.group_scale[g] for g in skeleton.groups])
    factor = depth_factor * group
    factor = factor * np.where(states == STATE_INFERRED, errors.inferred_noise_factor, 1.0)
    factor = factor * np.where(back[..., None], errors.back_noise_factor, 1.0)
    shape = (t_count, people, n_joints, 3)
    noise = smooth_noise(rng, shape, errors.slow_noise, errors.slow_correlation)
    noise += ar1_noise(rng, shape, errors.fast_noise, errors.fast_correlation)
    noise *= factor[..., None]
    inferred_drift = ar1_noise(rng, shape, errors.inferred_offset, 0.97)
    noise += np.where((states == STATE_INFERRED)[..., None], inferred_drift, 0.0)
    bias = errors.joint_bias * rng.standard_normal((people, n_joints, 3))
    with np.errstate(invalid="ignore"):
        ray = camera / np.linalg.norm(camera, axis=-1, keepdims=True)
    observed = camera + noise + bias - errors.view_ray_bias * ray
    spikes = _markov_runs(rng, (t_count, people, n_joints), errors.outlier_rate
                          * errors.outlier_frames, errors.outlier_frames)
    if spikes.any():
        direction = rng.standard_normal((people, n_joints, 3))
        direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
        observed += np.where(spikes[..., None], errors.outlier_magnitude * direction, 0.0)

    # mirrored labels for the back view: the joint called j is the true mirror(j)
    mirror = skeleton.mirror
    observed = np.where(back[..., None, None], observed[:, :, mirror], observed)
    states = np.where(back[..., None], states[:, :, mirror], states)

    observed[states == STATE_NOT_TRACKED] = np.nan
    observed[~detected] = np.nan
    states[~detected] = STATE_NOT_TRACKED

    # body ids: a person lost and found again gets a new id, as a real tracker does
    body_ids = np.full((t_count, people), -1, dtype=np.int64)
    next_id = BODY_ID_BASE + int(rng.integers(0, 10_000)) * 16
    for p in range(people):
        current = -1
        for t in range(t_count):
            if detected[t, p]:
                if current < 0:
                    current = next_id
                    next_id += 1
                body_ids[t, p] = current
            else:
                current = -1

    keep = rng.random(t_count) >= errors.drop_rate
    offset = rng.uniform(-errors.clock_offset, errors.clock_offset)
    jitter = errors.timestamp_jitter * rng.standard_normal(t_count)
    jitter = np.clip(jitter, -0.2 * period, 0.2 * period)
    timestamps = truth_times + phase + jitter - offset
    stream = CameraStream(
        name=name,
        skeleton=skeleton,
        timestamps=timestamps,
        positions=observed,
        states=states,
        body_ids=body_ids,
        source_format="simulated",
        metadata={"sensor": sensor.name, "back_view_share": float(back[detected].mean())
                  if detected.any() else 0.0},
    )
    return stream, keep, float(offset)
