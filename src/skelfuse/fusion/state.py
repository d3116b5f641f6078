"""The fusion kernel's state and inputs: what ``Fuser`` allocates, hands to the compiled
tick loop (:mod:`skelfuse.fusion.kernel`) and carries from tick to tick.

The state of every person slot lives in numpy arrays (positions and covariances of each
joint, ids, associations, label flags, bone histograms, particle clouds); the static inputs
are the skeleton's topology and the parameters of a :class:`FusionConfig`.
"""

from __future__ import annotations

import numba
import numpy as np

from ..errors import InputError
from ..model.skeletons import SkeletonDefinition
from . import particles
from .config import FusionConfig
from .kernel import ticks as kernel
from .kernel.bones import BINS
from .observe import Observations, drop_impossible

__all__ = ["advance", "allocate", "learned_bone_lengths", "needed_bytes", "rescued_share",
           "static_inputs"]


def needed_bytes(config: FusionConfig, skeleton: SkeletonDefinition, n_cameras: int
                 ) -> tuple[int, str]:
    """(bytes, what needs them) of the state ``allocate`` would make: checked against the
    machine's memory before anything is allocated."""

    people = config.association.max_people
    joints = skeleton.n_joints
    dims, count = particle_shape(config)
    per_person = joints * (1200 + 24 * n_cameras) + len(skeleton.bones) * (
        BINS * 8 + 64)
    clouds = joints * (dims + 1) * count * 4
    scratch = numba.config.NUMBA_NUM_THREADS * (dims + 4) * count * 4
    needed = people * (per_person + clouds) + scratch
    what = f"--max-people {people}"
    if count:
        what += f" with --particles {count:,} for {joints} joints"
    return needed, what


def allocate(config: FusionConfig, skeleton: SkeletonDefinition, n_cameras: int) -> dict:
    """A fresh state: nobody tracked yet."""
    people = config.association.max_people
    joints = skeleton.n_joints
    cams = n_cameras
    pairs = len(skeleton.mirror_pairs)
    bones = len(skeleton.bones)
    return {
        "x": np.zeros((people, joints, 6)),
        "pc": np.zeros((people, joints, 6, 6)),
        "alive": np.zeros(people, np.bool_),
        "init": np.zeros((people, joints), np.bool_),
        "last_obs": np.zeros((people, joints)),
        "last_time": np.zeros(people),
        "reject": np.zeros((people, joints), np.int64),
        "person_ids": np.full(people, -1, np.int64),
        "counters": np.zeros(1, np.int64),  # the next person id
        "assoc": np.full((people, cams), -1, np.int64),
        "last_seen": np.zeros(people),
        "flags": np.zeros((people, cams, pairs), np.bool_),
        "pending": np.zeros((people, cams, pairs), np.int64),
        "against_feet": np.zeros(people, np.int64),
        "walk": np.zeros((people, 5)),
        # last estimated pelvis x, z and its time; the person's frame count
        "seen": np.tile(np.array([0.0, 0.0, -1e300, 0.0]), (people, 1)),
        "hist": np.zeros((people, bones, BINS)),
        "hist_count": np.zeros((people, bones), np.int64),
        "learned": np.zeros((people, bones)),
        # the learned length's histogram bin, and how many samples lie below it
        "median_bin": np.zeros((people, bones), np.int64),
        "below_median": np.zeros((people, bones)),
        "offset": np.zeros((people, cams, joints, 3)),
        "ramp": np.zeros((people, joints), np.int64),
        "untracked": np.zeros((people, joints), np.int64),
        "prev_x": np.zeros((people, joints, 6)),
        "prev_pc": np.zeros((people, joints, 6, 6)),
        "prev_ok": np.zeros((people, joints), np.bool_),
        "prev_id": np.full(people, -1, np.int64),
        **particle_state(config, people, joints),
    }


def learned_bone_lengths(state: dict) -> dict[int, np.ndarray]:
    """Person id -> ``(J-1,)`` learned bone lengths in metres (0 where not yet learned)."""
    return {int(state["person_ids"][p]): state["learned"][p].copy()
            for p in np.flatnonzero(state["alive"])}


def rescued_share(state: dict) -> float:
    """Particle filter: the share of measured joint updates whose cloud was redrawn from the
    Gaussian posterior; NaN for other filters or before any update."""
    tally = state["ptally"].sum(axis=(0, 1))
    return float(tally[1] / tally[0]) if tally[0] else float("nan")


def advance(static: dict, state: dict, prepared: Observations, config: FusionConfig,
            skeleton: SkeletonDefinition, store: bool):
    """Run the tick loop over the ``K`` ticks of ``prepared``, updating ``state`` in place.

    Returns ``(out, out_ids, lagged, lagged_ids, stored)``: ``out`` ``(K, P, J, 3)`` metres,
    world frame, each tick's filtered estimate (NaN where none), ``out_ids`` ``(K, P)`` the
    person in each slot (-1 where none), ``lagged``/``lagged_ids`` the previous tick smoothed
    with this one's measurements, and ``stored`` the filter's states for the RTS smoother
    (empty unless ``store``).
    """
    ticks = prepared.tick_times.shape[0]
    people = config.association.max_people
    joints = skeleton.n_joints
    out = np.full((ticks, people, joints, 3), np.nan)
    out_ids = np.full((ticks, people), -1, np.int64)
    lagged = np.full((ticks, people, joints, 3), np.nan)
    lagged_ids = np.full((ticks, people), -1, np.int64)
    shape = (ticks, people, joints) if store else (0, people, joints)
    stored = {
        "xs_f": np.zeros((*shape, 6)), "ps_f": np.zeros((*shape, 6, 6)),
        "xs_p": np.zeros((*shape, 6)), "ps_p": np.zeros((*shape, 6, 6)),
        "dts": np.zeros(shape[:2]),
    }
    if config.filter.kind == "particle":
        threads = config.particles.threads or numba.config.NUMBA_NUM_THREADS
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    kernel.fuse_ticks(
        prepared.tick_times, prepared.positions, prepared.states,
        prepared.body_ids, prepared.scores, prepared.sigmas,
        prepared.camera_positions,
        *static["arrays"],
        **state, **static["particles"],
        out=out, out_ids=out_ids, lagged=lagged, lagged_ids=lagged_ids, store=store,
        **stored,
    )
    for estimate in (out, lagged):
        drop_impossible(estimate, config.observation.body_radius, skeleton)
    return out, out_ids, lagged, lagged_ids, stored


def static_inputs(skeleton: SkeletonDefinition, config: FusionConfig) -> dict:
    """Skeleton topology and parameters as the arrays the kernel takes."""
    joints = skeleton.n_joints
    sides = np.array([{"centre": 0, "left": 1, "right": 2}[s] for s in skeleton.sides], np.int64)
    pairs = skeleton.mirror_pairs.astype(np.int64).reshape(-1, 2)
    pair_index = np.full(joints, -1, np.int64)
    for i, (left, right) in enumerate(pairs):
        pair_index[left] = pair_index[right] = i
    try:
        pairs4 = np.array([skeleton.index(n) for n in
                           ("HipLeft", "HipRight", "ShoulderLeft", "ShoulderRight",
                            "AnkleLeft", "FootLeft", "AnkleRight", "FootRight", "KneeLeft",
                            "KneeRight")], np.int64)
    except InputError:
        raise InputError(f"the {skeleton.title} skeleton lacks hips, shoulders, knees or feet; "
                         "it cannot be fused") from None
    filt = config.filter
    groups = skeleton.groups
    q_joint = np.array([filt.group_process_noise[g] for g in groups]) * filt.process_noise
    if filt.motion == "zero-velocity":
        q_joint *= filt.zero_velocity_noise
    gate_joint = np.array([config.outliers.group_gate[g] for g in groups]) * config.outliers.gate
    unfiltered = filt.kind in ("none", "holt", "one-euro")
    if unfiltered:
        q_joint = np.full(joints, 1e8)
    fpar = np.zeros(kernel.N_FLOAT)
    fpar[kernel.F_MARGIN] = config.labels.margin
    fpar[kernel.F_GATE_ON] = float(config.outliers.enabled and not unfiltered)
    fpar[kernel.F_MAX_PRED] = 1e-9 if unfiltered else filt.max_prediction
    fpar[kernel.F_ASSOC_GATE] = config.association.gate
    fpar[kernel.F_TIMEOUT] = config.association.timeout
    fpar[kernel.F_ANGLE_GAIN] = config.observation.angle_gain
    fpar[kernel.F_RAY] = config.observation.ray_factor
    fpar[kernel.F_BEST_W] = config.rule.best_weight
    fpar[kernel.F_OTHER_W] = config.rule.other_weight
    fpar[kernel.F_TOL] = config.constraints.tolerance
    fpar[kernel.F_CONSTRAIN] = float(config.constraints.enabled)
    fpar[kernel.F_ZERO_VEL] = float(filt.motion == "zero-velocity")
    fpar[kernel.F_AUTO_LABEL] = float(config.labels.auto)
    fpar[kernel.F_VEL_VAR] = 1.0
    fpar[kernel.F_STIFFNESS] = config.constraints.stiffness
    fpar[kernel.F_MAX_VAR] = 3.0 * filt.max_uncertainty**2
    fpar[kernel.F_SOFT] = float(config.rule.soft_inferred)
    fpar[kernel.F_ROBUST] = config.outliers.soft_gate if config.outliers.enabled else 1e300
    fpar[kernel.F_OFFSET_TIME] = 0.0 if unfiltered else config.observation.offset_time
    fpar[kernel.F_OFFSET_LIMIT] = config.observation.offset_limit
    fpar[kernel.F_RELATIVE] = float(config.outliers.relative)
    fpar[kernel.F_BODY_RADIUS] = config.observation.body_radius
    ipar = np.zeros(kernel.N_INT, np.int64)
    ipar[kernel.I_RULE] = kernel.RULE_CODES[config.rule.rule]
    ipar[kernel.I_HYST] = config.labels.frames
    ipar[kernel.I_FORCE] = config.outliers.force_after
    ipar[kernel.I_MIN_SAMPLES] = config.constraints.min_samples
    ipar[kernel.I_UPDATE_EVERY] = config.constraints.update_every
    ipar[kernel.I_SWEEPS] = config.constraints.sweeps
    ipar[kernel.I_FLIP_AFTER] = config.labels.flip_after
    ipar[kernel.I_RAMP] = config.outliers.reacquire_frames
    ipar[kernel.I_PARTICLE] = int(filt.kind == "particle")
    core = np.array([group == "torso" for group in groups])
    arrays = (sides, pairs, pair_index, skeleton.mirror.astype(np.int64),
              skeleton.bones.astype(np.int64), pairs4, int(skeleton.root), q_joint, gate_joint,
              core, fpar, ipar)
    return {"arrays": arrays, "particles": particle_scratch(config)}


def particle_shape(config: FusionConfig) -> tuple[int, int]:
    """(state size, particles per joint) of the particle filter: (1, 0) when it is off."""
    if config.filter.kind != "particle":
        return 1, 0
    return (3 if config.filter.motion == "zero-velocity" else 6), config.particles.count


def particle_state(config: FusionConfig, people: int, joints: int) -> dict:
    """The particle clouds of every person slot, seeded afresh (empty when the filter is
    not the particle filter). ``np.zeros`` leaves the pages of slots never used untouched."""
    dims, count = particle_shape(config)
    rng = np.random.default_rng(config.particles.seed)
    return {
        "parts": np.zeros((people, joints, dims, count), np.float32),
        "logw": np.zeros((people, joints, count), np.float32),
        "pstates": particles.seed_states(rng, (people, joints)),
        "pshift": np.zeros((people, joints, 6)),
        "puniform": np.ones((people, joints), np.bool_),
        "ptally": np.zeros((people, joints, 2), np.int64),
    }


def particle_scratch(config: FusionConfig) -> dict:
    """Per-thread scratch and the parameters of the particle filter."""
    dims, count = particle_shape(config)
    threads = numba.config.NUMBA_NUM_THREADS if count else 1
    part = config.particles
    ppar_f = np.zeros(particles.N_PFLOAT)
    ppar_f[particles.P_ESS] = part.ess_threshold
    ppar_f[particles.P_GRID] = part.grid
    ppar_f[particles.P_BIN] = part.histogram_bin
    ppar_f[particles.P_GATE] = part.outlier_gate
    ppar_f[particles.P_RESCUE] = part.rescue_ess
    ppar_i = np.zeros(particles.N_PINT, np.int64)
    ppar_i[particles.P_RESAMPLER] = particles.RESAMPLERS.index(part.resampler)
    ppar_i[particles.P_ESTIMATOR] = particles.ESTIMATORS.index(part.estimator)
    return {
        "ppar_f": ppar_f, "ppar_i": ppar_i,
        "noises": np.zeros((threads, dims, count), np.float32),
        "counts": np.zeros((threads, count), np.int32),
        "dead": np.zeros((threads, count), np.int32),
        "wbuf": np.zeros((threads, count), np.float32),
        "phist": np.zeros((threads, particles.HIST_CELLS if count else 0), np.float32),
    }
