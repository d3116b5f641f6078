"""The named containers the compiled tick loop takes: parameters, topology, observations,
state and outputs (named tuples, which numba unboxes as cheaply as loose arguments).

Shapes: ``K`` ticks, ``C`` cameras, ``B`` body slots, ``P`` person slots, ``J`` joints of the
fused skeleton, ``N`` bones (``J - 1``), ``M`` left/right pairs. Positions are metres in the
world frame; a joint's state is ``(x, y, z, vx, vy, vz)`` with a 6×6 covariance.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "FILTER_KALMAN",
    "FILTER_NONE",
    "FILTER_PARTICLE",
    "RULE_AVERAGE",
    "RULE_BEST",
    "RULE_COVARIANCE",
    "RULE_EXTENDED_BEST",
    "RULE_SEQUENTIAL",
    "RULE_WEIGHTED",
    "SIDE_CENTRE",
    "SIDE_LEFT",
    "SIDE_RIGHT",
    "STATE_INFERRED",
    "STATE_NONE",
    "STATE_TRACKED",
    "Bones",
    "CloudWork",
    "Clouds",
    "Labels",
    "Lag",
    "Linear",
    "Observed",
    "Outputs",
    "Params",
    "People",
    "Reports",
    "TickWork",
    "Topology",
    "Tracks",
    "Work",
    "work_arrays",
]

# ----- codes (module-level integers: numba folds them) --------------------------------------
#: Update rules, in the order of :data:`skelfuse.fusion.config.RULES`.
RULE_COVARIANCE, RULE_SEQUENTIAL, RULE_AVERAGE, RULE_WEIGHTED, RULE_BEST, RULE_EXTENDED_BEST = (
    range(6))
#: What estimates a joint: a Kalman filter, a particle cloud, or nothing (the fused
#: measurement is the estimate).
FILTER_KALMAN, FILTER_PARTICLE, FILTER_NONE = range(3)
#: The side of a joint (the extended best-camera rule picks a camera per side).
SIDE_CENTRE, SIDE_LEFT, SIDE_RIGHT = range(3)
#: Tracking states, as the Kinect SDK reports them.
STATE_NONE, STATE_INFERRED, STATE_TRACKED = range(3)
#: Landmarks of the skeleton the labels stage reads, in :attr:`Topology.landmarks`.
LANDMARKS = ("HipLeft", "HipRight", "ShoulderLeft", "ShoulderRight", "AnkleLeft", "FootLeft",
             "AnkleRight", "FootRight", "KneeLeft", "KneeRight")


class Params(NamedTuple):
    """Every tuning parameter of a tick, by name (built from a
    :class:`~skelfuse.fusion.config.FusionConfig` by :mod:`skelfuse.fusion.state`)."""

    # association: which body is whom
    association_gate: float  # m: a body further than this from everyone starts a person
    timeout: float  # s: a person nobody has seen for this long is dropped
    # labels: left/right of each camera, and of the estimate as a whole
    auto_labels: bool
    label_margin: float  # share by which a swap must win
    label_frames: int  # frames a swap must win running
    flip_after: int  # evidence count that mirrors the whole estimate
    walk_smoothing: float  # share of each tick's pelvis velocity in the walking velocity
    walk_speed: float  # m/s: slower than this, the walk says nothing about facing
    walk_cosine: float  # facing against (or with) the walk beyond this cosine counts
    young_frames: int  # a person this young turns on 2 pieces of evidence
    settling_frames: int  # ... this young, on a third of flip_after
    # the noise model
    angle_gain: float  # σ grows by this share for a camera behind the person
    ray_factor: float  # σ along the viewing ray / σ across it
    offset_time: float  # s: time constant of each camera's offset (0: off)
    offset_limit: float  # m: the most a single report moves an offset
    # the update rule
    rule: int  # RULE_*
    best_weight: float  # weighted average: the best camera's weight
    other_weight: float  # ... and every other's
    soft_inferred: bool  # covariance rule: inferred reports count beside tracked ones
    # gating and re-acquisition
    gating: bool
    soft_gate: float  # squared Mahalanobis distance beyond which a report is trusted less
    relative_gate: bool  # the soft gate counts from the best-agreeing report
    force_after: int  # frames of rejection after which a joint restarts
    reacquire_frames: int  # frames over which a re-acquired joint moves to its reports
    # the filter
    filter: int  # FILTER_*
    zero_velocity: bool
    velocity_variance: float  # (m/s)²: a new joint's velocity variance
    max_prediction: float  # s: a joint unobserved this long is dropped
    max_variance: float  # m²: a joint whose position variance (trace) passes this is dropped
    # bone constraints
    constrain: bool
    tolerance: float  # share of a learned length a bone may stretch
    stiffness: float
    sweeps: int
    min_samples: int  # frames with both ends tracked before a length is learned
    update_every: int  # frames between updates of a learned length
    # glitches
    body_radius: float  # m: a joint further than this from the torso is impossible


class Topology(NamedTuple):
    """The fused skeleton, as arrays, and the per-joint noise."""

    sides: np.ndarray  # (J,) int64 SIDE_*
    pairs: np.ndarray  # (M, 2) int64 left, right joint of each mirror pair
    pair_index: np.ndarray  # (J,) int64 the pair a joint belongs to, -1 for none
    mirror: np.ndarray  # (J,) int64 each joint's mirror image (itself on the centre line)
    bones: np.ndarray  # (N, 2) int64 parent, child
    bone_bound: np.ndarray  # (N,) m, the longest a bone may be before its length is learned
    landmarks: np.ndarray  # (10,) int64 the joints of LANDMARKS
    root: int  # the pelvis
    process_noise: np.ndarray  # (J,) acceleration density per joint, m²/s³
    gate: np.ndarray  # (J,) squared Mahalanobis distance of the hard gate per joint
    core: np.ndarray  # (J,) bool torso joints (what "far from the body" is measured from)


class Observed(NamedTuple):
    """The prepared reports of ``K`` ticks (:class:`~skelfuse.fusion.observe.Observations`)."""

    tick_times: np.ndarray  # (K,) s, world clock
    positions: np.ndarray  # (K, C, B, J, 3) m, world frame, fused skeleton; NaN absent
    states: np.ndarray  # (K, C, B, J) uint8
    body_ids: np.ndarray  # (K, C, B) int64, -1 for an empty slot
    scores: np.ndarray  # (K, C, B) share of the body's joints tracked
    sigmas: np.ndarray  # (K, C, B, J) m, σ across the viewing ray
    camera_positions: np.ndarray  # (C, 3) m, world frame


class Tracks(NamedTuple):
    """Each person slot's joints."""

    x: np.ndarray  # (P, J, 6) state
    pc: np.ndarray  # (P, J, 6, 6) covariance
    init: np.ndarray  # (P, J) bool: estimated
    last_obs: np.ndarray  # (P, J) s: last measured
    reject: np.ndarray  # (P, J) int64 frames all reports failed the gate
    ramp: np.ndarray  # (P, J) int64 re-acquisition frames left
    untracked: np.ndarray  # (P, J) int64 frames since a tracked report was taken
    offset: np.ndarray  # (P, C, J, 3) m: each camera's slowly varying error per joint


class People(NamedTuple):
    """Who each person slot is, and where it was last."""

    alive: np.ndarray  # (P,) bool
    person_ids: np.ndarray  # (P,) int64
    next_id: np.ndarray  # (1,) int64: the id the next new person gets
    last_time: np.ndarray  # (P,) s: the tick the state was last predicted to
    last_seen: np.ndarray  # (P,) s: last tick any camera reported the person
    assoc: np.ndarray  # (P, C) int64: each camera's body id for the person, -1 none
    root_seen: np.ndarray  # (P, 2) m: pelvis x, z when last estimated
    root_seen_time: np.ndarray  # (P,) s: when (-1e300: never)
    frames: np.ndarray  # (P,) int64: ticks the person has been fused


class Labels(NamedTuple):
    """Left/right labels of each camera, and the evidence that an estimate is mirrored."""

    flags: np.ndarray  # (P, C, M) bool: the camera's pair is swapped
    pending: np.ndarray  # (P, C, M) int64: frames a swap has been winning
    against: np.ndarray  # (P,) int64: leaky count of evidence that the estimate is mirrored
    walk_velocity: np.ndarray  # (P, 2) m/s: smoothed pelvis velocity on the floor (x, z)
    walk_from: np.ndarray  # (P, 2) m: the pelvis at the previous tick (x, z)
    walk_started: np.ndarray  # (P,) bool: walk_from holds a position


class Bones(NamedTuple):
    """Each person's bone-length histograms and learned lengths."""

    hist: np.ndarray  # (P, N, BINS)
    count: np.ndarray  # (P, N) int64 samples
    learned: np.ndarray  # (P, N) m, 0 where not learned
    median_bin: np.ndarray  # (P, N) int64
    below_median: np.ndarray  # (P, N) samples below the learned length's bin


class Lag(NamedTuple):
    """The previous tick, kept for the one-frame fixed-lag smoother."""

    x: np.ndarray  # (P, J, 6)
    pc: np.ndarray  # (P, J, 6, 6)
    ok: np.ndarray  # (P, J) bool
    person_ids: np.ndarray  # (P,) int64, -1 none


class Clouds(NamedTuple):
    """The particle filter: each joint's cloud, per-thread scratch and its parameters
    (:mod:`skelfuse.fusion.particles`)."""

    parts: np.ndarray  # (P, J, D, S) float32 particles (D 3 or 6 dimensions, S particles)
    logw: np.ndarray  # (P, J, S) float32 log weights
    states: np.ndarray  # (P, J, 2) uint64 generator states
    shift: np.ndarray  # (P, J, 6) moves the kernel made, applied with the next motion
    uniform: np.ndarray  # (P, J) bool: the weights are all equal
    tally: np.ndarray  # (P, J, 2) int64 updates, rescues
    params_f: np.ndarray  # float parameters (particles.P_*)
    params_i: np.ndarray  # int parameters
    noises: np.ndarray  # (threads, D, S) float32 scratch
    counts: np.ndarray  # (threads, S) int32
    dead: np.ndarray  # (threads, S) int32
    weights: np.ndarray  # (threads, S) float32
    hist: np.ndarray  # (threads, cells) float32


class Outputs(NamedTuple):
    """What ``K`` ticks produce; the ``stored_*`` arrays are empty unless the offline
    smoother asked for them."""

    positions: np.ndarray  # (K, P, J, 3) m, filtered estimate; NaN none
    person_ids: np.ndarray  # (K, P) int64, -1 none
    lagged: np.ndarray  # (K, P, J, 3) the previous tick, smoothed with this one
    lagged_ids: np.ndarray  # (K, P) int64
    spreads: np.ndarray  # (K, P, J) m, each estimate's RMS per-axis σ; NaN none
    lagged_spreads: np.ndarray  # (K, P, J) m, the lagged estimates' (before smoothing)
    store: bool
    filtered_x: np.ndarray  # (K, P, J, 6) the filter's own states, before constraints
    filtered_pc: np.ndarray  # (K, P, J, 6, 6)
    predicted_x: np.ndarray  # (K, P, J, 6)
    predicted_pc: np.ndarray  # (K, P, J, 6, 6)
    dts: np.ndarray  # (K, P) s
    flipped: np.ndarray  # (K, P) int64: the estimate was found mirrored and swapped as a
    #                     whole at this tick (so it was mirrored at the ticks before): the
    #                     person's age then, in ticks fused (1 or more); 0 where not


class TickWork(NamedTuple):
    """Scratch of one tick, over every person slot."""

    body_of: np.ndarray  # (P, C) int64: each camera's body slot of the person, -1 none
    taken: np.ndarray  # (P,) bool: matched to a body of the camera at hand
    anchor: np.ndarray  # (P, 2) m: where the person is looked for (x, z)
    anchored: np.ndarray  # (P,) bool
    dt: np.ndarray  # (P,) s since the person's previous tick
    predicted_x: np.ndarray  # (P, J, 3) this tick's predicted positions
    predicted_pc: np.ndarray  # (P, J, 3, 3)
    measured: np.ndarray  # (P, J, 3) the fused measurement (what bones learn from)
    tracked_now: np.ndarray  # (P, J) bool: a tracked report was taken this tick


class Reports(NamedTuple):
    """Every camera's report of the joint at hand."""

    z_cam: np.ndarray  # (C, 3) m, the report, its camera's offset taken out
    z_raw: np.ndarray  # (C, 3) m, as reported
    r_cam: np.ndarray  # (C, 3, 3) its covariance
    d2: np.ndarray  # (C,) squared Mahalanobis distance to the prediction
    used: np.ndarray  # (C,) bool: the rule counts the report
    keep: np.ndarray  # (C,) bool: ... and it passed the gate
    tracked: np.ndarray  # (C,) bool: the report is tracked, not inferred
    teach: np.ndarray  # (C,) bool: the report teaches the camera's offset
    source: np.ndarray  # (C,) int64: the camera's joint that stands for this one


class Linear(NamedTuple):
    """The joint at hand's fused measurement, and linear-algebra scratch."""

    z: np.ndarray  # (3,) m, the fused measurement
    raw_z: np.ndarray  # (3,) m, ... of the raw reports (the offsets' consensus)
    r: np.ndarray  # (3, 3) its covariance
    info: np.ndarray  # (3, 3)
    info_z: np.ndarray  # (3,)
    work3: np.ndarray  # (3, 3)
    inv3: np.ndarray  # (3, 3)
    gain: np.ndarray  # (6, 3)
    cross: np.ndarray  # (3, 3)
    gain3: np.ndarray  # (3, 3)
    x_old: np.ndarray  # (6,) the joint's state before this tick's update


class CloudWork(NamedTuple):
    """One person's joints at this tick, for the particle clouds and the constraints."""

    mode: np.ndarray  # (J,) int64: what each joint's cloud does (particles.advance_person)
    z: np.ndarray  # (J, 3) the fused measurement for the cloud
    info: np.ndarray  # (J, 3, 3) its information
    share: np.ndarray  # (J,) re-acquisition: the share of the move taken this tick
    old: np.ndarray  # (J, 6) re-acquisition: the state before the move
    far: np.ndarray  # (1, J) bool: joints no body reaches
    seen: np.ndarray  # (1, J) bool: joints with an estimate
    moved: np.ndarray  # (J, 3) how far the bone constraints moved each joint


class Work(NamedTuple):
    """Scratch of the tick loop, allocated once per fuser (nothing in it survives a tick)."""

    tick: TickWork
    reports: Reports
    linear: Linear
    cloud: CloudWork


def work_arrays(people: int, cameras: int, joints: int) -> Work:
    """Fresh scratch for a fuser of this size."""
    return Work(
        tick=TickWork(
            body_of=np.full((people, cameras), -1, np.int64), taken=np.zeros(people, np.bool_),
            anchor=np.zeros((people, 2)), anchored=np.zeros(people, np.bool_),
            dt=np.zeros(people), predicted_x=np.zeros((people, joints, 3)),
            predicted_pc=np.zeros((people, joints, 3, 3)),
            measured=np.zeros((people, joints, 3)),
            tracked_now=np.zeros((people, joints), np.bool_)),
        reports=Reports(
            z_cam=np.zeros((cameras, 3)), z_raw=np.zeros((cameras, 3)),
            r_cam=np.zeros((cameras, 3, 3)), d2=np.zeros(cameras),
            used=np.zeros(cameras, np.bool_), keep=np.zeros(cameras, np.bool_),
            tracked=np.zeros(cameras, np.bool_), teach=np.zeros(cameras, np.bool_),
            source=np.zeros(cameras, np.int64)),
        linear=Linear(
            z=np.zeros(3), raw_z=np.zeros(3), r=np.zeros((3, 3)), info=np.zeros((3, 3)),
            info_z=np.zeros(3), work3=np.zeros((3, 3)), inv3=np.zeros((3, 3)),
            gain=np.zeros((6, 3)), cross=np.zeros((3, 3)), gain3=np.zeros((3, 3)),
            x_old=np.zeros(6)),
        cloud=CloudWork(
            mode=np.zeros(joints, np.int64), z=np.zeros((joints, 3)),
            info=np.zeros((joints, 3, 3)), share=np.ones(joints), old=np.zeros((joints, 6)),
            far=np.zeros((1, joints), np.bool_),
            seen=np.zeros((1, joints), np.bool_), moved=np.zeros((joints, 3))),
    )
