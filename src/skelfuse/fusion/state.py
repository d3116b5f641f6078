"""The fusion kernel's inputs and state: what ``Fuser`` builds from a configuration, hands to
the compiled tick loop (:mod:`skelfuse.fusion.kernel`) and carries from tick to tick.

:func:`kernel_inputs` turns a :class:`FusionConfig` and the fused skeleton into the kernel's
named parameters and topology; :func:`allocate` makes a fresh :class:`KernelState` (every
person slot's joints, ids, associations, labels, bone histograms, the fixed lag's memory, the
particle clouds when that filter runs, and scratch); :func:`advance` runs the loop over a
chunk of ticks; :func:`retune` carries a running state over to a new configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..errors import InputError
from ..model.skeletons import SkeletonDefinition
from . import particles
from .config import RULES, FusionConfig
from .kernel import ticks
from .kernel.bones import BINS
from .kernel.types import (
    FILTER_KALMAN,
    FILTER_NONE,
    FILTER_PARTICLE,
    LANDMARKS,
    SIDE_CENTRE,
    SIDE_LEFT,
    SIDE_RIGHT,
    Bones,
    Clouds,
    Labels,
    Lag,
    Observed,
    Outputs,
    Params,
    People,
    Topology,
    Tracks,
    Work,
    work_arrays,
)
from .lengths import unlearned_bounds
from .observe import Observations

__all__ = ["KernelState", "advance", "allocate", "copy_state", "kernel_inputs",
           "learned_bone_lengths", "mirrored_shares", "needed_bytes", "people_seen",
           "rescued_share", "retune"]

#: The filter kinds that estimate nothing themselves: the kernel fuses each tick's reports
#: and (for Holt and One Euro) the baselines smooth them afterwards.
UNFILTERED = ("none", "holt", "one-euro")
_SIDES = {"centre": SIDE_CENTRE, "left": SIDE_LEFT, "right": SIDE_RIGHT}


@dataclass
class KernelState:
    """Everything the tick loop carries between calls (arrays updated in place)."""

    tracks: Tracks
    people: People
    labels: Labels
    bones: Bones
    lag: Lag
    clouds: Clouds | None  # the particle filter only
    work: Work
    #: The compiled loop's entry point for these argument types, once found (calling it
    #: directly skips numba's dispatch, which types every array of every tuple each call:
    #: about 30 µs, a tenth of an online step)
    entry: object = None
    #: Output buffers of one-tick calls (online steps), reused: every cell is written
    one_tick: Outputs | None = None


def filter_code(config: FusionConfig) -> int:
    """The kernel's code for ``config.filter.kind``."""
    if config.filter.kind == "particle":
        return FILTER_PARTICLE
    return FILTER_NONE if config.filter.kind in UNFILTERED else FILTER_KALMAN


def kernel_inputs(skeleton: SkeletonDefinition, config: FusionConfig
                  ) -> tuple[Topology, Params]:
    """The fused skeleton as the kernel's :class:`Topology`, and ``config`` as its
    :class:`Params`."""
    joints = skeleton.n_joints
    pairs = skeleton.mirror_pairs.astype(np.int64).reshape(-1, 2)
    pair_index = np.full(joints, -1, np.int64)
    for i, (left, right) in enumerate(pairs):
        pair_index[left] = pair_index[right] = i
    try:
        landmarks = np.array([skeleton.index(n) for n in LANDMARKS], np.int64)
    except InputError:
        raise InputError(f"the {skeleton.title} skeleton lacks hips, shoulders, knees or feet; "
                         "it cannot be fused") from None
    filt, groups = config.filter, skeleton.groups
    process_noise = np.array([filt.group_process_noise[g] for g in groups]) * filt.process_noise
    if filt.motion == "zero-velocity":
        process_noise *= filt.zero_velocity_noise
    gate = np.array([config.outliers.group_gate[g] for g in groups]) * config.outliers.gate
    topology = Topology(
        sides=np.array([_SIDES[s] for s in skeleton.sides], np.int64), pairs=pairs,
        pair_index=pair_index, mirror=skeleton.mirror.astype(np.int64),
        bones=skeleton.bones.astype(np.int64),
        bone_bound=unlearned_bounds(skeleton, config.constraints), landmarks=landmarks,
        root=int(skeleton.root),
        process_noise=process_noise, gate=gate,
        core=np.array([group == "torso" for group in groups]))
    return topology, kernel_params(config)


def kernel_params(config: FusionConfig) -> Params:
    """``config`` as the kernel's named :class:`Params`."""
    filt, labels, obs, out = config.filter, config.labels, config.observation, config.outliers
    unfiltered = filt.kind in UNFILTERED
    cons = config.constraints
    return Params(
        association_gate=float(config.association.gate),
        timeout=float(config.association.timeout),
        auto_labels=bool(labels.auto), label_margin=float(labels.margin),
        label_frames=int(labels.frames), flip_after=int(labels.flip_after),
        walk_smoothing=float(labels.walk_smoothing), walk_speed=float(labels.walk_speed),
        walk_cosine=float(labels.walk_cosine), young_frames=int(labels.young_frames),
        settling_frames=int(labels.settling_frames),
        angle_gain=float(obs.angle_gain), ray_factor=float(obs.ray_factor),
        offset_time=0.0 if unfiltered else float(obs.offset_time),
        offset_limit=float(obs.offset_limit),
        rule=RULES.index(config.rule.rule), best_weight=float(config.rule.best_weight),
        other_weight=float(config.rule.other_weight),
        soft_inferred=bool(config.rule.soft_inferred),
        gating=bool(out.enabled and not unfiltered),
        soft_gate=float(out.soft_gate) if out.enabled else 1e300,
        relative_gate=bool(out.relative), force_after=int(out.force_after),
        reacquire_frames=int(out.reacquire_frames),
        filter=filter_code(config), zero_velocity=filt.motion == "zero-velocity",
        velocity_variance=float(filt.start_velocity_sd) ** 2,
        # with no filter a joint is only what this tick's reports say
        max_prediction=1e-9 if unfiltered else float(filt.max_prediction),
        max_variance=3.0 * float(filt.max_uncertainty) ** 2,
        constrain=bool(cons.enabled), tolerance=float(cons.tolerance),
        stiffness=float(cons.stiffness), sweeps=int(cons.sweeps),
        min_samples=int(cons.min_samples), update_every=int(cons.update_every),
        body_radius=float(obs.body_radius),
    )


def needed_bytes(config: FusionConfig, skeleton: SkeletonDefinition, n_cameras: int
                 ) -> tuple[int, str]:
    """(bytes, what needs them) of the state ``allocate`` would make: checked against the
    machine's memory before anything is allocated."""
    people = config.association.max_people
    joints = skeleton.n_joints
    dims, count = particle_shape(config)
    per_person = joints * (1200 + 24 * n_cameras) + len(skeleton.bones) * (BINS * 8 + 64)
    clouds = joints * (dims + 1) * count * 4
    scratch = numba.config.NUMBA_NUM_THREADS * (dims + 4) * count * 4
    needed = people * (per_person + clouds) + scratch
    what = f"--max-people {people}"
    if count:
        what += f" with --particles {count:,} for {joints} joints"
    return needed, what


def allocate(config: FusionConfig, skeleton: SkeletonDefinition, n_cameras: int
             ) -> KernelState:
    """A fresh state: nobody tracked yet."""
    people = config.association.max_people
    joints = skeleton.n_joints
    pairs = len(skeleton.mirror_pairs)
    bones = len(skeleton.bones)
    return KernelState(
        tracks=Tracks(
            x=np.zeros((people, joints, 6)), pc=np.zeros((people, joints, 6, 6)),
            init=np.zeros((people, joints), np.bool_), last_obs=np.zeros((people, joints)),
            reject=np.zeros((people, joints), np.int64),
            ramp=np.zeros((people, joints), np.int64),
            untracked=np.zeros((people, joints), np.int64),
            offset=np.zeros((people, n_cameras, joints, 3))),
        people=People(
            alive=np.zeros(people, np.bool_), person_ids=np.full(people, -1, np.int64),
            next_id=np.zeros(1, np.int64), last_time=np.zeros(people),
            last_seen=np.zeros(people), assoc=np.full((people, n_cameras), -1, np.int64),
            root_seen=np.zeros((people, 2)), root_seen_time=np.full(people, -1e300),
            frames=np.zeros(people, np.int64)),
        labels=Labels(
            flags=np.zeros((people, n_cameras, pairs), np.bool_),
            pending=np.zeros((people, n_cameras, pairs), np.int64),
            against=np.zeros(people, np.int64), walk_velocity=np.zeros((people, 2)),
            walk_from=np.zeros((people, 2)), walk_started=np.zeros(people, np.bool_)),
        bones=Bones(
            hist=np.zeros((people, bones, BINS)), count=np.zeros((people, bones), np.int64),
            learned=np.zeros((people, bones)), median_bin=np.zeros((people, bones), np.int64),
            below_median=np.zeros((people, bones))),
        lag=Lag(x=np.zeros((people, joints, 6)), pc=np.zeros((people, joints, 6, 6)),
                ok=np.zeros((people, joints), np.bool_),
                person_ids=np.full(people, -1, np.int64)),
        clouds=allocate_clouds(config, people, joints) if config.filter.kind == "particle"
        else None,
        work=work_arrays(people, n_cameras, joints),
    )


def retune(old_state: KernelState, old: FusionConfig, new: FusionConfig,
           skeleton: SkeletonDefinition, n_cameras: int) -> KernelState:
    """The running state carried over to configuration ``new``: every person, id, label
    and filter state is kept wherever the change allows.

    A change of ``max_people`` keeps the first slots (the people beyond are dropped); a
    change of motion model starts only the velocities afresh; a switch to the particle
    filter, or to another particle count, draws each joint's cloud from its current
    Gaussian estimate. Everything else (noise, gates, rule, constraints, labels) lives in the
    parameters alone."""
    state = old_state
    state.entry = None  # the argument types may change (particle clouds)
    state.one_tick = None
    if new.association.max_people != old.association.max_people:
        state = allocate(new, skeleton, n_cameras)
        keep = min(new.association.max_people, old.association.max_people)
        for name in ("tracks", "people", "labels", "bones", "lag"):
            target, source = getattr(state, name), getattr(old_state, name)
            for field in target._fields:
                into, out = getattr(target, field), getattr(source, field)
                if field == "next_id":  # ids go on from where they were
                    into[:] = out
                else:
                    into[:keep] = out[:keep]
    if new.filter.motion != old.filter.motion:
        _restart_velocities(state, new)
    clouds_changed = (particle_shape(new) != particle_shape(old)
                      or new.particles.seed != old.particles.seed)
    if new.filter.kind != "particle":
        state.clouds = None
    elif state.clouds is None or clouds_changed or state is not old_state:
        people, joints = new.association.max_people, skeleton.n_joints
        state.clouds = allocate_clouds(new, people, joints)
        c, t = state.clouds, state.tracks
        particles.draw_clouds(c.parts, c.logw, c.states, c.shift, c.uniform, t.x, t.pc, t.init)
    else:  # the same clouds, other parameters
        state.clouds = state.clouds._replace(**_cloud_params(new))
    return state


def copy_state(state: KernelState) -> KernelState:
    """An independent copy of ``state`` (every array copied; the compiled entry point
    shared, the one-tick output buffers not): the state to go back to, for a viewer that
    re-fuses a recording from a frame on."""

    def copied(value):
        if isinstance(value, np.ndarray):
            return value.copy()
        if isinstance(value, tuple) and hasattr(value, "_fields"):  # a NamedTuple of arrays
            return type(value)(*(copied(v) for v in value))
        return value

    return KernelState(copied(state.tracks), copied(state.people), copied(state.labels),
                       copied(state.bones), copied(state.lag), copied(state.clouds),
                       copied(state.work), entry=state.entry, one_tick=None)


def _restart_velocities(state: KernelState, config: FusionConfig) -> None:
    """A new motion model: every velocity starts at rest, uncorrelated with its position,
    with the starting velocity spread (none under the zero-velocity model)."""
    variance = 0.0 if config.filter.motion == "zero-velocity" else \
        float(config.filter.start_velocity_sd) ** 2
    for x, pc, ok in ((state.tracks.x, state.tracks.pc, state.tracks.init),
                      (state.lag.x, state.lag.pc, state.lag.ok)):
        x[..., 3:] = 0.0
        pc[..., 3:, :] = 0.0
        pc[..., :, 3:] = 0.0
        for a in range(3, 6):
            pc[..., a, a] = np.where(ok, variance, 0.0)


def learned_bone_lengths(state: KernelState) -> dict[int, np.ndarray]:
    """Person id -> ``(J-1,)`` learned bone lengths in metres (0 where not yet learned)."""
    people = state.people
    return {int(people.person_ids[p]): state.bones.learned[p].copy()
            for p in np.flatnonzero(people.alive)}


def people_seen(state: KernelState, since: float) -> int:
    """How many people a camera has reported at or after world time ``since`` (seconds):
    the people being tracked, not those coasting on a prediction since they were last
    seen."""
    people = state.people
    return int((people.alive & (people.last_seen >= since)).sum())


def mirrored_shares(state: KernelState, n_cameras: int) -> list[float | None]:
    """Per camera, the share of the people it reports now whose left and right it has
    swapped (most of their mirror pairs relabelled: it sees their back); None for a camera
    that reports nobody."""
    people, flags = state.people, state.labels.flags
    shares: list[float | None] = []
    for c in range(n_cameras):
        seen = people.alive & (people.assoc[:, c] >= 0)
        if not seen.any() or flags.shape[2] == 0:
            shares.append(None)
            continue
        shares.append(float((flags[seen, c].mean(axis=1) > 0.5).mean()))
    return shares


def rescued_share(state: KernelState) -> float:
    """Particle filter: the share of measured joint updates whose cloud was redrawn from the
    Gaussian posterior; NaN for other filters or before any update."""
    if state.clouds is None:
        return float("nan")
    tally = state.clouds.tally.sum(axis=(0, 1))
    return float(tally[1] / tally[0]) if tally[0] else float("nan")


def advance(topology: Topology, params: Params, state: KernelState, prepared: Observations,
            config: FusionConfig, skeleton: SkeletonDefinition, store: bool) -> Outputs:
    """Run the tick loop over the ``K`` ticks of ``prepared``, updating ``state`` in place.

    Returns the :class:`~.kernel.types.Outputs`: ``positions`` ``(K, P, J, 3)`` metres,
    world frame, each tick's filtered estimate (NaN where none), ``person_ids`` ``(K, P)``
    (-1 where none), ``lagged``/``lagged_ids`` the previous tick smoothed with this one's
    measurements, and the filter's states for the RTS smoother (empty unless ``store``).
    """
    ticks_n = prepared.tick_times.shape[0]
    if ticks_n == 1 and not store and state.one_tick is not None:
        outputs = state.one_tick
    else:
        outputs = _outputs(ticks_n, config.association.max_people, skeleton.n_joints, store)
        if ticks_n == 1 and not store:
            state.one_tick = outputs
    if state.clouds is not None:
        threads = config.particles.threads or numba.config.NUMBA_NUM_THREADS
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    observed = Observed(prepared.tick_times, prepared.positions, prepared.states,
                        prepared.body_ids, prepared.scores, prepared.sigmas,
                        prepared.camera_positions)
    args = (observed, topology, params, state.tracks, state.people, state.labels,
            state.bones, state.lag, outputs, state.clouds, state.work)
    if state.entry is not None and all(a.flags.c_contiguous for a in observed):
        state.entry(*args)
    else:
        ticks.fuse_ticks(*args)
        state.entry = ticks.fuse_ticks.overloads.get(tuple(numba.typeof(a) for a in args))
        state.entry = getattr(state.entry, "entry_point", None)
    return outputs


def _outputs(ticks_n: int, people: int, joints: int, store: bool) -> Outputs:
    """Output arrays of a call over ``ticks_n`` ticks (the loop writes every cell of the
    first four; the smoother's are empty unless ``store``)."""
    shape = (ticks_n, people, joints) if store else (0, people, joints)
    return Outputs(
        positions=np.empty((ticks_n, people, joints, 3)),
        person_ids=np.empty((ticks_n, people), np.int64),
        lagged=np.empty((ticks_n, people, joints, 3)),
        lagged_ids=np.empty((ticks_n, people), np.int64),
        spreads=np.empty((ticks_n, people, joints)),
        lagged_spreads=np.empty((ticks_n, people, joints)), store=store,
        filtered_x=np.zeros((*shape, 6)), filtered_pc=np.zeros((*shape, 6, 6)),
        predicted_x=np.zeros((*shape, 6)), predicted_pc=np.zeros((*shape, 6, 6)),
        dts=np.zeros(shape[:2]), flipped=np.zeros((ticks_n, people), np.int64))


def particle_shape(config: FusionConfig) -> tuple[int, int]:
    """(state size, particles per joint) of the particle filter: (1, 0) when it is off."""
    if config.filter.kind != "particle":
        return 1, 0
    return (3 if config.filter.motion == "zero-velocity" else 6), config.particles.count


def allocate_clouds(config: FusionConfig, people: int, joints: int) -> Clouds:
    """The particle clouds of every person slot, seeded afresh, with per-thread scratch and
    the filter's parameters. ``np.zeros`` leaves the pages of slots never used untouched."""
    dims, count = particle_shape(config)
    rng = np.random.default_rng(config.particles.seed)
    threads = numba.config.NUMBA_NUM_THREADS
    return Clouds(
        parts=np.zeros((people, joints, dims, count), np.float32),
        logw=np.zeros((people, joints, count), np.float32),
        states=particles.seed_states(rng, (people, joints)),
        shift=np.zeros((people, joints, 6)), uniform=np.ones((people, joints), np.bool_),
        tally=np.zeros((people, joints, 2), np.int64),
        **_cloud_params(config),
        noises=np.zeros((threads, dims, count), np.float32),
        counts=np.zeros((threads, count), np.int32),
        dead=np.zeros((threads, count), np.int32),
        weights=np.zeros((threads, count), np.float32),
        hist=np.zeros((threads, particles.HIST_CELLS), np.float32))


def _cloud_params(config: FusionConfig) -> dict[str, np.ndarray]:
    """The particle filter's parameters, as :class:`Clouds` carries them."""
    part = config.particles
    params_f = np.zeros(particles.N_PFLOAT)
    params_f[particles.P_ESS] = part.ess_threshold
    params_f[particles.P_GRID] = part.grid
    params_f[particles.P_BIN] = part.histogram_bin
    params_f[particles.P_GATE] = part.outlier_gate
    params_f[particles.P_RESCUE] = part.rescue_ess
    params_i = np.zeros(particles.N_PINT, np.int64)
    params_i[particles.P_RESAMPLER] = particles.RESAMPLERS.index(part.resampler)
    params_i[particles.P_ESTIMATOR] = particles.ESTIMATORS.index(part.estimator)
    return {"params_f": params_f, "params_i": params_i}

