"""What the viewer's tuning panel changes: a control's key and value in, a new
:class:`~skelfuse.fusion.config.FusionConfig` out.

The controls (thesis §3.2.6: the variances and the particle count changed "online as the
program is running"):

==================  =============================================  ========================
key                 configuration                                  value
==================  =============================================  ========================
``rule``            ``rule.rule``                                  one of ``RULES``
``filter``          ``filter.kind``                                one of ``FILTERS``
``motion``          ``filter.motion``                              one of ``MOTION_MODELS``
``process_noise``   ``filter.process_noise`` (every group's        0.01–10
                    factor)
``noise.GROUP``     ``filter.group_process_noise[GROUP]``          0.01–300
``gate``            ``outliers.gate`` (χ², 3 degrees of freedom)   8–1e6
``outliers``        ``outliers.enabled``                           bool
``particles``       ``particles.count``                            16–1,000,000
``estimator``       ``particles.estimator``                        ``mean`` or ``mode``
``constraints``     ``constraints.enabled``                        bool
``mirror.CAMERA``   ``CAMERA`` in ``labels.mirror``                bool
==================  =============================================  ========================

A value out of range raises :class:`~skelfuse.errors.InputError` naming it (the
configuration's own checks), so a panel can say so and keep the old value.
"""

from __future__ import annotations

from types import MappingProxyType

from ..fusion.config import FusionConfig
from ..model.skeletons import JOINT_GROUPS

__all__ = ["KEYS", "changed", "value_of"]

#: Every key but the per-group and per-camera ones (``noise.GROUP``, ``mirror.CAMERA``).
KEYS = ("rule", "filter", "motion", "process_noise", "gate", "outliers", "particles",
        "estimator", "constraints")

#: key -> (table, field)
_FIELDS = {"rule": ("rule", "rule"), "filter": ("filter", "kind"),
           "motion": ("filter", "motion"), "process_noise": ("filter", "process_noise"),
           "gate": ("outliers", "gate"), "outliers": ("outliers", "enabled"),
           "particles": ("particles", "count"), "estimator": ("particles", "estimator"),
           "constraints": ("constraints", "enabled")}


def value_of(config: FusionConfig, key: str):
    """The value control ``key`` shows for ``config``."""
    table, _, rest = key.partition(".")
    if table == "noise":
        return float(config.filter.group_process_noise[_group(rest)])
    if table == "mirror":
        return rest in config.labels.mirror
    table, name = _field(key)
    return getattr(getattr(config, table), name)


def changed(config: FusionConfig, key: str, value) -> FusionConfig:
    """``config`` with control ``key`` set to ``value`` (the configuration's own checks
    apply: :class:`~skelfuse.errors.InputError` for a value it refuses)."""
    table, _, rest = key.partition(".")
    if table == "noise":
        groups = dict(config.filter.group_process_noise)
        groups[_group(rest)] = float(value)
        return config.with_changes(filter={"group_process_noise": MappingProxyType(groups)})
    if table == "mirror":
        mirror = [name for name in config.labels.mirror if name != rest]
        if value:
            mirror.append(rest)
        return config.with_changes(labels={"mirror": tuple(mirror)})
    table, name = _field(key)
    if name == "count":
        value = int(value)
    elif isinstance(getattr(getattr(config, table), name), float):
        value = float(value)
    return config.with_changes(**{table: {name: value}})


def _field(key: str) -> tuple[str, str]:
    try:
        return _FIELDS[key]
    except KeyError:
        raise KeyError(f"no tuning control {key!r}; known: {', '.join(KEYS)}, "
                       "noise.GROUP, mirror.CAMERA") from None


def _group(name: str) -> str:
    if name not in JOINT_GROUPS:
        raise KeyError(f"no joint group {name!r}; known: {', '.join(JOINT_GROUPS)}")
    return name
