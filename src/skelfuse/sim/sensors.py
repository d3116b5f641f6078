"""Sensor models: what each depth camera can see, and how its skeleton errs.

:class:`SensorModel` holds the optics (field of view, depth range, rate, skeleton);
:class:`ErrorModel` holds every error magnitude of the simulated skeleton tracker. Each
parameter says what it does and where its value comes from: the Azure Kinect preset is fitted
to the two synchronised Azure Kinects in ``../shared/data`` (their disagreement after a rigid
alignment, its time correlation and its split by joint group), the Kinect v2 preset to the
jitter and inferred share of the NTU RGB+D files, and the Kinect v1 preset scales the Kinect v2
one by the accuracy ratio the literature reports. ``docs/simulator.md`` shows the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from types import MappingProxyType

from ..errors import InputError
from ..model.skeletons import AZURE_KINECT, KINECT_V1, KINECT_V2, SkeletonDefinition
from ..model.skeletons import group_values as _groups

__all__ = ["SENSORS", "ErrorModel", "SensorModel", "get_sensor"]



@dataclass(frozen=True)
class ErrorModel:
    """Error magnitudes of a simulated skeleton tracker. Lengths in metres, per axis (1σ).

    Noise of a tracked joint is the sum of a *slow* smooth second-order process and a *fast*
    first-order autoregressive process per camera, joint and axis, scaled by
    ``(depth / reference_depth) ** depth_exponent`` and by the joint group's factor. Static
    errors are drawn once per camera.
    """

    #: Per-axis σ of the slowly varying error (pose-dependent drift of the fitted skeleton).
    slow_noise: float = 0.011
    #: Per-stage correlation of the slow error at 30 Hz (0.92: correlation 0.8 at 1/3 s).
    slow_correlation: float = 0.92
    #: Per-axis σ of the fast error (depth noise that survives the tracker's smoothing).
    fast_noise: float = 0.004
    #: Frame-to-frame correlation of the fast error at 30 Hz.
    fast_correlation: float = 0.5
    #: Depth at which the noise σ above hold, metres.
    reference_depth: float = 1.8
    #: Noise grows as ``(depth / reference_depth) ** depth_exponent``: raw depth noise grows
    #: with the square of depth; a joint averages many pixels, so it grows more slowly.
    depth_exponent: float = 1.5
    #: Noise factor per joint group (hands and feet err most, the torso least).
    group_scale: MappingProxyType = field(default_factory=lambda: _groups(
        torso=0.62, head=0.85, arm=1.0, hand=2.3, leg=1.0, foot=2.2))
    #: Per-axis σ of each joint's static offset, drawn once per camera.
    joint_bias: float = 0.005
    #: Joints are reported this far nearer the camera along the viewing ray (the tracker
    #: fits the body's visible surface, not the joint centre).
    view_ray_bias: float = 0.009
    #: σ of the camera's skeleton scale about the pelvis (bone lengths 1 ± this).
    bone_scale: float = 0.02
    #: Inferred joints: noise multiplied by this factor ...
    inferred_noise_factor: float = 3.0
    #: ... plus a slowly varying offset of this per-axis σ.
    inferred_offset: float = 0.05
    #: Seen from behind (mirrored labels), noise is multiplied by this factor ...
    back_noise_factor: float = 1.8
    #: ... and this extra share of joints is marked inferred.
    back_inferred_share: float = 0.15
    #: A joint is occluded when the ray from the camera passes within the capsule radius
    #: plus this margin of a body part in front of it, metres: negative means a joint must
    #: be well hidden before the tracker gives up on it.
    occlusion_margin: float = -0.04
    #: Per joint and frame, the chance that a tracked joint's report is an outlier spike ...
    outlier_rate: float = 0.003
    #: ... of this magnitude (metres, random direction) ...
    outlier_magnitude: float = 0.15
    #: ... lasting this many frames on average; the joint still claims "tracked".
    outlier_frames: float = 4.0
    #: Hands, hand tips, thumbs and feet flicker to "inferred" this share of the time even
    #: when visible (the trackers are unsure of extremities).
    extremity_inferred_share: float = 0.05
    #: Chance per frame that the camera drops a frame entirely.
    drop_rate: float = 0.002
    #: Each camera's clock is offset from the world clock by a uniform draw in ± this, s.
    clock_offset: float = 0.5
    #: σ of the timestamp jitter, seconds.
    timestamp_jitter: float = 0.0005
    #: σ of each camera's capture phase against the others (hardware sync is ~1 ms), s.
    capture_phase: float = 0.001

    def scaled(self, factor: float) -> ErrorModel:
        """The same model with every noise, bias and outlier magnitude times ``factor``."""
        return replace(
            self,
            slow_noise=self.slow_noise * factor,
            fast_noise=self.fast_noise * factor,
            joint_bias=self.joint_bias * factor,
            view_ray_bias=self.view_ray_bias * factor,
            inferred_offset=self.inferred_offset * factor,
            outlier_magnitude=self.outlier_magnitude * factor,
        )

    def without_errors(self) -> ErrorModel:
        """A perfect tracker: no noise, bias, outliers, drops, mirroring noise or jitter."""
        return replace(
            self, slow_noise=0.0, fast_noise=0.0, joint_bias=0.0, view_ray_bias=0.0,
            bone_scale=0.0, inferred_offset=0.0, outlier_rate=0.0, drop_rate=0.0,
            clock_offset=0.0, timestamp_jitter=0.0, capture_phase=0.0,
            extremity_inferred_share=0.0, back_inferred_share=0.0,
        )


@dataclass(frozen=True)
class SensorModel:
    """A depth camera with a skeleton tracker.

    Attributes
    ----------
    name, title:
        Registry key (``"kinect2"``) and display name.
    skeleton:
        The skeleton its tracker reports.
    fov_horizontal, fov_vertical:
        Full field of view of the depth camera, degrees.
    min_depth, max_depth:
        Working range of the skeleton tracker along the optical axis, metres.
    rate:
        Frames per second.
    errors:
        The tracker's :class:`ErrorModel`.
    """

    name: str
    title: str
    skeleton: SkeletonDefinition
    fov_horizontal: float
    fov_vertical: float
    min_depth: float
    max_depth: float
    rate: float
    errors: ErrorModel


_AZURE_ERRORS = ErrorModel()
# The NTU RGB+D Kinect v2 skeletons are much smoother frame to frame than the Azure ones
# (median second difference of torso joints 0.5–4 mm against ~10 mm): the SDK smooths.
_KINECT2_ERRORS = replace(
    _AZURE_ERRORS, fast_noise=0.0008, slow_noise=0.011, joint_bias=0.009,
    reference_depth=2.5, outlier_rate=0.004, drop_rate=0.003, timestamp_jitter=0.002,
    extremity_inferred_share=0.1, occlusion_margin=-0.01,
)
# Kinect v1 skeletons err about 1.5 times as much as Kinect v2 ones (Wang et al. 2015).
_KINECT1_ERRORS = replace(_KINECT2_ERRORS.scaled(1.5), fast_noise=0.003,
                          extremity_inferred_share=0.1)

SENSORS: dict[str, SensorModel] = {
    s.name: s
    for s in (
        SensorModel("kinect1", "Kinect v1", KINECT_V1, 57.0, 43.0, 0.8, 4.0, 30.0,
                    _KINECT1_ERRORS),
        SensorModel("kinect2", "Kinect v2", KINECT_V2, 70.6, 60.0, 0.5, 4.5, 30.0,
                    _KINECT2_ERRORS),
        # Azure Kinect depth camera, NFOV unbinned mode (the body tracker's usual mode).
        SensorModel("azure", "Azure Kinect (NFOV)", AZURE_KINECT, 75.0, 65.0, 0.5, 3.86,
                    30.0, _AZURE_ERRORS),
    )
}


def get_sensor(name: str) -> SensorModel:
    """A sensor preset by name: ``kinect1``, ``kinect2`` or ``azure``."""
    try:
        return SENSORS[name.lower().replace("_", "").replace("-", "")]
    except KeyError:
        raise InputError(f"unknown sensor {name!r} (expected one of {', '.join(SENSORS)})") \
            from None
