"""Fusion parameters: one frozen dataclass per pipeline stage, loaded from TOML.

Every field says what it does and its unit, and every number has a range (:data:`BOUNDS`).
:mod:`~skelfuse.fusion.config_file` reads and prints them as TOML (``skelfuse config
--defaults``, ``skelfuse fuse --config FILE``; unknown tables or keys are an error naming
them), and command-line flags override it. Numeric code receives explicit values
taken from these objects, never the TOML dictionary.
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

from ..errors import InputError
from ..model.skeletons import JOINT_GROUPS
from ..model.skeletons import group_values as _groups

__all__ = [
    "BOUNDS",
    "CHOICES",
    "FILTERS",
    "LENGTHS",
    "MOTION_MODELS",
    "RULES",
    "AssociationConfig",
    "ConstraintConfig",
    "FilterConfig",
    "FusionConfig",
    "LabelConfig",
    "ObservationConfig",
    "OutlierConfig",
    "ParticleConfig",
    "RuleConfig",
]

#: Where offline fusion takes bone lengths from (:attr:`ConstraintConfig.lengths`).
LENGTHS = ("recording", "running")
#: Update rules: the thesis's five (§3.2.5, chapter 4) and information-weighted fusion.
RULES = ("covariance", "sequential", "average", "weighted-average", "best-camera",
         "extended-best-camera")
FILTERS = ("kalman", "particle", "none", "holt", "one-euro")
#: Particle resampling schemes and estimators (the kernels take their index as a code).
RESAMPLERS = ("systematic", "stratified", "residual", "multinomial")
ESTIMATORS = ("mean", "mode")
MOTION_MODELS = ("constant-velocity", "zero-velocity")
#: Most people followed at once: eight cameras of six bodies each, and some to spare.
MAX_PEOPLE = 64
#: Fewest and most particles per joint (fewer than 16 is not a cloud; a million already
#: takes about a second a frame here).
MIN_PARTICLES = 16
MAX_PARTICLES = 1_000_000


@dataclass(frozen=True)
class FilterConfig:
    """The state estimator run per joint."""

    #: ``kalman``; ``particle`` (a particle filter per joint, table ``[particles]``, with
    #: the same observation model, rules, gating and constraints); ``none`` (the fused
    #: observations themselves, unfiltered, with labels and bone constraints still
    #: applied); or the baselines ``holt`` (the Kinect SDK's double-exponential smoothing,
    #: default preset) and ``one-euro`` (Casiez et al. 2012), each run on the unfiltered
    #: fused observations.
    kind: str = "kalman"
    #: ``constant-velocity`` (state: position and velocity) or ``zero-velocity`` (position
    #: only, a random walk: the thesis's particle-filter model, §2.4.1).
    motion: str = "constant-velocity"
    #: Multiplies every group's process noise below: larger follows fast motion more closely
    #: (less lag), smaller smooths more.
    process_noise: float = 1.0
    #: Process noise per joint group: spectral density of the random acceleration (constant
    #: velocity, m²/s³) or, times ``zero_velocity_noise``, of the random velocity (zero
    #: velocity, m²/s). Hands and feet move fastest.
    group_process_noise: MappingProxyType = field(default_factory=lambda: _groups(
        torso=2.0, head=4.0, arm=12.0, hand=30.0, leg=12.0, foot=30.0))
    #: The zero-velocity model's densities are of velocity, not acceleration: the group
    #: figures are multiplied by this for it (0.02: a torso 0.04 m²/s, a hand 0.6 m²/s,
    #: steps of 4-14 cm per frame at 30 Hz; at 1, steps of 26-100 cm starve a particle
    #: filter of particles near the measurements).
    zero_velocity_noise: float = 0.02
    #: A joint seen by no camera is predicted for at most this long, seconds, then reported as
    #: not estimated.
    max_prediction: float = 0.5
    #: ... or until its predicted position is this uncertain (σ per axis, metres), whichever
    #: comes first: a hand guessed for half a second is a guess, not an estimate.
    max_uncertainty: float = 0.12
    #: Metres per second: a new joint starts at rest, with this spread in its velocity (an
    #: ordinary limb motion; the first measurements then find the real one).
    start_velocity_sd: float = 1.0
    #: Frames of latency spent on smoothing: 1 (the default) reports each tick one frame
    #: late, smoothed with the next tick's measurements (a one-step Rauch–Tung–Striebel
    #: smoother: much less jitter, within one frame of lag); 0 reports the filter at once;
    #: 2 to 10 report each tick that many frames late, smoothed backwards over them (less
    #: jitter still from trackers that do not smooth, such as the Azure Kinect's; the
    #: Kalman and particle filters; ``skelfuse.fusion.fixed_lag``).
    fixed_lag: int = 1
    #: Offline only: run the Rauch–Tung–Striebel smoother backwards over the filtered states.
    smooth: bool = False

    def __post_init__(self) -> None:
        _check(self, "filter")
        if self.fixed_lag > 1 and self.kind not in ("kalman", "particle"):
            raise InputError(f"filter.fixed_lag above 1 smooths the Kalman or particle "
                             f"filter's states; filter.kind {self.kind} has none")


@dataclass(frozen=True)
class ParticleConfig:
    """The particle filter (``filter.kind = "particle"``, thesis §2.7, §3.2.6). Its motion
    model (``filter.motion``) and process noise are the Kalman filter's."""

    #: Particles per joint. Memory: 4 · (3 or 6) · count bytes per joint and person slot,
    #: touched only for people present.
    count: int = 5000
    #: ``systematic`` (one uniform for all draws, the lowest variance), ``stratified``
    #: (one per stratum), ``residual`` (whole copies first, the rest drawn) or
    #: ``multinomial`` (independent draws, the textbook scheme).
    resampler: str = "systematic"
    #: Resample when the effective sample size falls below this share of the count
    #: (1: every tick).
    ess_threshold: float = 0.5
    #: When a measurement leaves fewer effective particles than this share of the count
    #: (it fell in the cloud's tail: a sudden stop the motion model did not foresee), the
    #: cloud is redrawn from the Gaussian posterior of its prediction and the measurement
    #: instead of collapsing onto those few; 0 never does.
    rescue_ess: float = 0.01
    #: ``mean`` (the weighted mean of the particles) or ``mode`` (the thesis's histogram
    #: estimate: the cell holding the most particle weight).
    estimator: str = "mean"
    #: The thesis's grid, metres: particle positions are rounded to it every tick
    #: (0.01 is its centimetre grid, 0.001 millimetre); 0 leaves them continuous.
    grid: float = 0.0
    #: Cell size of the ``mode`` estimator's histogram where there is no grid, metres.
    histogram_bin: float = 0.01
    #: Particle outlier suppression (thesis §3.2.5): a particle whose squared Mahalanobis
    #: distance from the measurement exceeds this gets no weight; 0 turns it off.
    outlier_gate: float = 0.0
    #: Seed of the random generator: the same seed and input give the same output, whatever
    #: the thread count.
    seed: int = 0
    #: Threads the joints are spread over (0: every core numba may use).
    threads: int = 0

    def __post_init__(self) -> None:
        _check(self, "particles")


@dataclass(frozen=True)
class ObservationConfig:
    """The noise model: how far each camera's report of each joint is trusted.

    Standard deviation of a joint report, per axis across the viewing ray::

        σ = tracked_sigma · group · (depth / reference_depth) ** depth_exponent
              · (inferred_factor if inferred) · (1 + score_gain · (1 - score))
              · (1 + angle_gain · (1 - cos θ) / 2)

    where ``score`` is the share of that body's joints the camera tracks and θ the angle
    between the way the person faces and the direction to the camera. Along the viewing ray
    σ is ``ray_factor`` times larger (depth is what a depth camera measures worst).
    """

    #: σ of a tracked torso-scale joint at the reference depth, metres.
    tracked_sigma: float = 0.025
    #: Depth at which ``tracked_sigma`` holds, metres.
    reference_depth: float = 2.5
    #: Noise grows with depth to this power.
    depth_exponent: float = 1.0
    #: σ along the viewing ray over σ across it.
    ray_factor: float = 1.3
    #: An inferred joint's σ is this many times a tracked one's.
    inferred_factor: float = 4.0
    #: σ grows by this much for a camera tracking none of the body's joints (score 0).
    score_gain: float = 1.0
    #: σ grows by this much for a camera behind the person (θ = 180°), half of it side-on.
    angle_gain: float = 0.8
    #: σ factor per joint group.
    group_scale: MappingProxyType = field(default_factory=lambda: _groups(
        torso=0.8, head=0.9, arm=1.0, hand=1.6, leg=1.0, foot=1.6))
    #: Time constant, seconds, over which each camera's slowly varying error in each joint
    #: (its offset from the other cameras' consensus) is learned and taken out of its
    #: reports, so a camera joining or leaving a joint does not make the estimate jump;
    #: 0 turns it off.
    offset_time: float = 0.3
    #: Largest offset from the consensus one report may teach, metres.
    offset_limit: float = 0.05
    #: A joint reported further than this from the middle of its body (the median of its
    #: torso joints) is a tracker's glitch, not part of that body, and is ignored, metres:
    #: it can neither start a track nor pull one. No joint of a person, however tall and
    #: however posed, lies 2 m from the torso (in the shared recordings and motion capture,
    #: 1.5 m at most).
    body_radius: float = 2.0

    def __post_init__(self) -> None:
        _check(self, "observation")


@dataclass(frozen=True)
class RuleConfig:
    """How the reports of several cameras are combined (thesis §3.2.5)."""

    #: One of :data:`RULES`. ``covariance`` weighs every report by its inverse noise
    #: covariance (the noise model above); ``sequential`` updates the filter once per camera;
    #: ``average`` and ``weighted-average`` update once with the (weighted) mean;
    #: ``best-camera`` uses the camera tracking most joints; ``extended-best-camera`` the best
    #: camera per body side. Inferred reports are used only where no camera tracks the
    #: joint, and then only the best camera's.
    rule: str = "covariance"
    #: ``covariance`` only: keep inferred reports beside tracked ones, weighted by their
    #: (larger) noise, instead of dropping them; the measurement then changes smoothly as
    #: cameras gain and lose a joint.
    soft_inferred: bool = False
    #: ``weighted-average``: weight of the best camera's report (the thesis used 0.8) ...
    best_weight: float = 0.8
    #: ... and of every other camera's (0.2).
    other_weight: float = 0.2

    def __post_init__(self) -> None:
        _check(self, "rule")


@dataclass(frozen=True)
class OutlierConfig:
    """Innovation gating (thesis §3.2.5, "Discarding outliers")."""

    #: Reject a report whose squared Mahalanobis distance from the prediction exceeds the
    #: gate. Chi-square with 3 degrees of freedom would put 99.9 % of good reports under 16.3,
    #: but real trackers' errors have heavy tails and people move suddenly: rejecting at 16.3
    #: starves the filter during fast motion on the real Azure recordings, so only gross
    #: errors (over 40, beyond six sigma) are rejected, and the soft gate below handles the
    #: merely surprising.
    enabled: bool = True
    gate: float = 40.0
    #: Gate multiplier per joint group (extremities are allowed larger surprises).
    group_gate: MappingProxyType = field(default_factory=lambda: _groups(
        torso=1.0, head=1.0, arm=1.5, hand=2.0, leg=1.5, foot=2.0))
    #: Inside the gate, a report whose squared distance exceeds this has its covariance
    #: scaled up by distance / soft_gate: surprising reports count less (a robust weight
    #: with a Cauchy-like tail), so a spike that passes the gate cannot outweigh the other
    #: cameras.
    soft_gate: float = 0.5
    #: Count the soft gate from the report that agrees best with the prediction (when that
    #: one is further than ``soft_gate``): the cameras are weighed against each other, so a
    #: fast move that surprises every camera alike does not make the filter lag.
    relative: bool = True
    #: After this many frames in a row with every report rejected, accept them anyway and
    #: restart the joint there, so a joint that was lost re-acquires.
    force_after: int = 4
    #: A joint tracked again after two frames or more without a tracked report (or
    #: restarted) moves to its new measurements over this many frames rather than in one
    #: jump (1: at once): the correction of a drifted guess is not a real movement.
    reacquire_frames: int = 2

    def __post_init__(self) -> None:
        _check(self, "outliers")


@dataclass(frozen=True)
class LabelConfig:
    """Left/right consistency across cameras (thesis §2.8.3)."""

    #: Relabel automatically: for every left/right pair of every camera, keep or swap the
    #: labels, whichever lies closer to the current estimate (method 2 of §2.8.3).
    auto: bool = True
    #: A swap must win by this much (metres, summed over the pair) ...
    margin: float = 0.03
    #: ... for this many frames in a row before a camera's labels flip (hysteresis).
    frames: int = 2
    #: The toes point where a person faces whatever the labels say: an estimate whose
    #: labels face against its toes in this many more frames than with them is mirrored
    #: as a whole.
    flip_after: int = 15
    #: People walk forwards: labels that face against a walk faster than ``walk_speed``
    #: (m/s, the pelvis's smoothed speed on the floor; slower, a step sideways or back is
    #: common) count as evidence of a mirrored estimate when the cosine between facing and
    #: walk is below ``-walk_cosine`` (about 45°), and as evidence against above it.
    walk_speed: float = 0.6
    walk_cosine: float = 0.7
    #: The walk is the pelvis's velocity averaged over ticks, each tick's velocity
    #: counting this share (0.2 at 30 Hz: about a sixth of a second).
    walk_smoothing: float = 0.2
    #: A young estimate took its labels from one frame's guess: in its first
    #: ``young_frames`` frames two pieces of evidence turn it, until ``settling_frames`` a
    #: third of ``flip_after`` (at least 3). Offline, a swap before ``settling_frames``
    #: reaches back to the person's first frame (:mod:`skelfuse.fusion.flips`).
    young_frames: int = 10
    settling_frames: int = 30
    #: Cameras whose left and right are swapped before anything else (the thesis's manual
    #: mirror flag, e.g. a camera that always sees the user's back).
    mirror: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check(self, "labels")
        object.__setattr__(self, "mirror", tuple(self.mirror))


@dataclass(frozen=True)
class ConstraintConfig:
    """Bone-length constraints on the fused skeleton (thesis §3.2.8, made robust)."""

    #: Learn each person's bone lengths and correct estimates that stray from them.
    enabled: bool = True
    #: Allowed deviation from the learned length before a bone is corrected (the thesis's 5 %).
    tolerance: float = 0.05
    #: Frames with both ends of a bone tracked before its length is trusted; the length is the
    #: median over such frames, re-estimated as evidence grows.
    min_samples: int = 50
    #: Re-estimate the learned lengths with every new sample while they are few (under ten
    #: times ``min_samples``), then every this many frames.
    update_every: int = 15
    #: Within the tolerance, pull each bone this fraction of the way to its learned length
    #: every frame (0: only clip to the tolerance, as the thesis did; 1: rigid bones).
    stiffness: float = 0.8
    #: Passes over the skeleton per frame: correcting one bone nudges its neighbours, so a
    #: few passes let the corrections settle.
    sweeps: int = 3
    #: Before a bone's length is learned (``min_samples``), it may be at most this many
    #: times the skeleton's typical adult length, plus 5 cm; a longer bone is brought to
    #: that bound. Not a prior that pulls towards typical proportions (trackers and people
    #: differ): a bound no body exceeds, for the estimates no body could have, such as a
    #: foot half a metre from its ankle when the one camera that sees it guesses it.
    unlearned_bound: float = 2.0
    #: Where offline fusion (``Fuser.run``, ``skelfuse fuse``) takes each person's bone
    #: lengths from. ``recording``: learned from the whole recording first, then every frame
    #: is held to them from the first, so nobody grows while the trackers settle (a tracker
    #: such as the Azure Kinect's reports bones up to a fifth short for its first seconds).
    #: ``running``: learned as the recording goes, exactly as online. Online (``Fuser.step``)
    #: there is no whole recording: lengths are always learned as they come.
    lengths: str = "recording"

    def __post_init__(self) -> None:
        _check(self, "constraints")


@dataclass(frozen=True)
class AssociationConfig:
    """Which body in each camera is which person."""

    #: At most this many people are followed at once.
    max_people: int = 6
    #: A camera's body joins a person whose predicted pelvis is within this distance, metres;
    #: farther away it starts a new person.
    gate: float = 0.7
    #: A person no camera has seen for this long, seconds, is dropped.
    timeout: float = 1.0

    def __post_init__(self) -> None:
        _check(self, "association")


@dataclass(frozen=True)
class FusionConfig:
    """All fusion parameters, one table per stage."""

    filter: FilterConfig = field(default_factory=FilterConfig)
    particles: ParticleConfig = field(default_factory=ParticleConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    rule: RuleConfig = field(default_factory=RuleConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    constraints: ConstraintConfig = field(default_factory=ConstraintConfig)
    association: AssociationConfig = field(default_factory=AssociationConfig)
    #: Output rate in Hz for timestamped inputs; 0 takes the fastest camera's rate.
    rate: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.rate, int | float) and not isinstance(self.rate, bool)
                and 0 <= self.rate <= 1000):
            raise InputError(f"rate must be 0 (the cameras' own) or a rate in Hz up to 1000, "
                             f"got {self.rate!r}")

    def with_changes(self, **tables: dict[str, Any]) -> FusionConfig:
        """A copy with some fields replaced: ``with_changes(rule={"rule": "average"})``."""
        updates = {}
        for name, values in tables.items():
            if values:
                updates[name] = replace(getattr(self, name), **values)
        return replace(self, **updates)


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise InputError(f"{name} is {value!r}; expected one of {', '.join(choices)}")


#: The range every number of the configuration must lie in (integer bounds: a whole
#: number). Outside it a value makes no sense or breaks the filter: a process noise of
#: 1e200 overflows the covariances and leaves every joint unestimated.
BOUNDS: dict[str, tuple[float, float]] = {
    "filter.process_noise": (0.01, 10.0),
    "filter.group_process_noise": (0.01, 300.0),
    "filter.zero_velocity_noise": (1e-4, 10.0),
    "filter.max_prediction": (0.01, 5.0),
    "filter.max_uncertainty": (0.01, 1.0),
    "filter.fixed_lag": (0, 10),
    "filter.start_velocity_sd": (0.01, 10.0),
    "particles.count": (MIN_PARTICLES, MAX_PARTICLES),
    "particles.ess_threshold": (0.0, 1.0),
    "particles.rescue_ess": (0.0, 1.0),
    "particles.grid": (0.0, 0.05),
    "particles.histogram_bin": (1e-3, 0.1),
    "particles.outlier_gate": (0.0, 1e6),
    "particles.seed": (0, 2**63 - 1),
    "particles.threads": (0, 1024),
    "observation.tracked_sigma": (1e-3, 0.2),
    "observation.reference_depth": (0.5, 10.0),
    "observation.depth_exponent": (0.0, 2.0),
    "observation.ray_factor": (1.0, 10.0),
    "observation.inferred_factor": (1.0, 20.0),
    "observation.score_gain": (0.0, 4.0),
    "observation.angle_gain": (0.0, 4.0),
    "observation.group_scale": (0.1, 10.0),
    "observation.offset_time": (0.0, 60.0),
    "observation.offset_limit": (1e-3, 1.0),
    "observation.body_radius": (0.5, 5.0),
    "rule.best_weight": (1e-3, 1000.0),
    "rule.other_weight": (0.0, 1000.0),
    "outliers.gate": (8.0, 1e6),
    "outliers.group_gate": (0.5, 10.0),
    "outliers.soft_gate": (0.01, 1e6),
    "outliers.force_after": (1, 300),
    "outliers.reacquire_frames": (1, 10),
    "labels.margin": (0.0, 1.0),
    "labels.frames": (1, 300),
    "labels.flip_after": (1, 1000),
    "labels.walk_speed": (0.0, 5.0),
    "labels.walk_cosine": (0.0, 1.0),
    "labels.walk_smoothing": (0.01, 1.0),
    "labels.young_frames": (0, 1000),
    "labels.settling_frames": (0, 10_000),
    "constraints.tolerance": (1e-3, 1.0),
    "constraints.stiffness": (0.0, 1.0),
    "constraints.min_samples": (1, 100_000),
    "constraints.update_every": (1, 100_000),
    "constraints.unlearned_bound": (1.0, 100.0),
    "constraints.sweeps": (0, 20),
    "association.max_people": (1, MAX_PEOPLE),
    "association.gate": (0.05, 5.0),
    "association.timeout": (0.01, 60.0),
}
#: The names a text field may take.
CHOICES: dict[str, tuple[str, ...]] = {
    "filter.kind": FILTERS, "filter.motion": MOTION_MODELS, "particles.resampler": RESAMPLERS,
    "particles.estimator": ESTIMATORS, "rule.rule": RULES, "constraints.lengths": LENGTHS,
}


def _check(table: Any, name: str) -> None:
    """Check every field of a table against :data:`BOUNDS` and :data:`CHOICES` by the type
    of its default: booleans, whole numbers, numbers, names, joint-group tables."""
    for f in fields(table):
        key, value, default = f"{name}.{f.name}", getattr(table, f.name), f.default
        if f.default is MISSING:
            default = f.default_factory()
        if isinstance(default, bool):
            _flag(key, value)
        elif isinstance(default, MappingProxyType):
            _group_values(key, value, *BOUNDS[key])
        elif isinstance(default, int | float):
            low, high = BOUNDS[key]
            _number(key, value, low, high, whole=isinstance(low, int))
        elif isinstance(default, str):
            _choice(key, value, CHOICES[key])


def _number(name: str, value: Any, low: float, high: float, *, whole: bool = False) -> None:
    """Refuse anything but a finite number (a whole one with ``whole``) in [low, high]: a
    value outside it would make the filter overflow, allocate absurdly or do nothing."""
    ok = (isinstance(value, int | float) and not isinstance(value, bool)
          and (isinstance(value, int) or not whole) and math.isfinite(value)
          and low <= value <= high)
    if not ok:
        kind = "a whole number" if whole else "a number"
        raise InputError(f"{name} must be {kind} from {shown_bound(low)} to "
                         f"{shown_bound(high)}, got {value!r}")


def shown_bound(bound: float) -> str:
    """A bound as the messages and the TOML comments print it."""
    return f"{bound:,}" if isinstance(bound, int) else f"{bound:g}"


def _flag(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise InputError(f"{name} must be true or false, got {value!r}")


def _group_values(name: str, values: Any, low: float, high: float) -> None:
    if set(values) != set(JOINT_GROUPS):
        raise InputError(f"{name} must give every joint group {', '.join(JOINT_GROUPS)}")
    for group, value in values.items():
        _number(f"{name}.{group}", value, low, high)
