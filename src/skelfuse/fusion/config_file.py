"""The fusion configuration as a TOML file: :func:`load_config` reads one (unknown tables or
keys are an error naming them; every value is checked against its range), and
:func:`defaults_toml` prints one, every key commented with its unit, range and reason (the
``#:`` comments of :mod:`skelfuse.fusion.config`)."""

from __future__ import annotations

import tomllib
from dataclasses import fields
from os import PathLike, fspath
from types import MappingProxyType
from typing import Any

from ..errors import InputError
from ..model.skeletons import JOINT_GROUPS
from .config import (
    BOUNDS,
    CHOICES,
    AssociationConfig,
    ConstraintConfig,
    FilterConfig,
    FusionConfig,
    LabelConfig,
    ObservationConfig,
    OutlierConfig,
    ParticleConfig,
    RuleConfig,
    shown_bound,
)

__all__ = ["config_from_toml", "defaults_toml", "load_config"]


_TABLES = {
    "filter": FilterConfig,
    "particles": ParticleConfig,
    "observation": ObservationConfig,
    "rule": RuleConfig,
    "outliers": OutlierConfig,
    "labels": LabelConfig,
    "constraints": ConstraintConfig,
    "association": AssociationConfig,
}


#: A configuration file is a few kilobytes; anything over this is not one.
_MAX_CONFIG_BYTES = 2**20


def load_config(path: str | PathLike[str] | None = None) -> FusionConfig:
    """The defaults, or the defaults changed by a TOML file (unknown keys are an error)."""
    if path is None:
        return FusionConfig()
    path = fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(_MAX_CONFIG_BYTES + 1)
    except IsADirectoryError:
        raise InputError("is a folder, not a configuration file", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    if len(raw) > _MAX_CONFIG_BYTES:
        raise InputError("too large for a configuration file (over 1 MB): is it one?", path)
    try:
        text = raw.removeprefix(b"\xef\xbb\xbf").decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("not a TOML file: it is not UTF-8 text", path) from None
    return config_from_toml(text, path)


def config_from_toml(text: str, path: str | None = None) -> FusionConfig:
    """The configuration a TOML text holds (as :func:`defaults_toml` writes it, or any part
    of it), checked as :func:`load_config` checks a file; ``path`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"not valid TOML: {error}", path) from None
    except RecursionError:
        raise InputError("not valid TOML: nested too deeply", path) from None
    try:
        return _from_dict(data)
    except InputError as error:
        raise error.located(path) from None
    except (TypeError, ValueError, RecursionError) as error:
        raise InputError(str(error), path) from None


def _from_dict(data: dict[str, Any]) -> FusionConfig:
    tables: dict[str, Any] = {}
    top = {}
    for key, value in data.items():
        if key in _TABLES:
            if not isinstance(value, dict):
                raise InputError(f"[{key}] must be a table")
            tables[key] = _table(key, _TABLES[key], value)
        elif key == "rate":
            top["rate"] = _typed("rate", value, 0.0)
        else:
            raise InputError(f"unknown table or key {key!r} (expected {', '.join(_TABLES)}, "
                             "rate)")
    return FusionConfig(**tables, **top)


def _table(name: str, cls: type, values: dict[str, Any]):
    known = {f.name: f for f in fields(cls)}
    kwargs = {}
    defaults = cls()
    for key, value in values.items():
        if key not in known:
            raise InputError(f"unknown key {name}.{key} (expected one of {', '.join(known)})")
        default = getattr(defaults, key)
        if isinstance(default, MappingProxyType):
            if not isinstance(value, dict):
                raise InputError(f"{name}.{key} must be a table of joint groups")
            unknown = set(value) - set(JOINT_GROUPS)
            if unknown:
                raise InputError(f"unknown joint group {sorted(unknown)[0]!r} in {name}.{key}")
            value = MappingProxyType({**default, **value})
        elif isinstance(default, tuple):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise InputError(f"{name}.{key} must be a list of names, got {value!r}")
            value = tuple(value)
        else:
            value = _typed(f"{name}.{key}", value, default)
        kwargs[key] = value
    return cls(**kwargs)


def _typed(name: str, value: Any, default: Any) -> Any:
    """``value`` checked against the type of the default: a bool is a bool, an int a whole
    number, a float any number, a str a string."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
        kind = "true or false"
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
        kind = "a whole number"
    elif isinstance(default, float):
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        kind = "a number"
        value = float(value) if ok else value
    else:
        ok = isinstance(value, str)
        kind = "text"
    if not ok:
        raise InputError(f"{name} must be {kind}, got {value!r}")
    return value


def defaults_toml(config: FusionConfig | None = None) -> str:
    """The configuration as a TOML file, every key commented with what it does."""
    import inspect

    config = FusionConfig() if config is None else config
    lines = ["# skelfuse fusion configuration (skelfuse fuse --config FILE)",
             "# Every key is optional; leave out what you do not change.", "",
             "# Output rate in Hz for timestamped inputs; 0 takes the fastest camera's rate.",
             f"rate = {config.rate!r}", ""]
    for name, cls in _TABLES.items():
        table = getattr(config, name)
        lines.append(f"[{name}]")
        source = inspect.getsource(cls)
        for f in fields(cls):
            comment = _field_comment(source, f.name)
            if comment:
                lines.extend(f"# {c}" for c in comment)
            bounds = BOUNDS.get(f"{name}.{f.name}")
            if bounds is not None:
                lines.append(f"# (from {shown_bound(bounds[0])} to {shown_bound(bounds[1])})")
            elif f"{name}.{f.name}" in CHOICES:
                lines.append(f"# (one of {', '.join(CHOICES[f'{name}.{f.name}'])})")
            value = getattr(table, f.name)
            if isinstance(value, MappingProxyType):
                inner = ", ".join(f"{k} = {v!r}" for k, v in value.items())
                lines.append(f"{f.name} = {{ {inner} }}")
            elif isinstance(value, bool):
                lines.append(f"{f.name} = {str(value).lower()}")
            elif isinstance(value, str):
                lines.append(f'{f.name} = "{value}"')
            elif isinstance(value, tuple):
                lines.append(f"{f.name} = [{', '.join(repr(v) for v in value)}]")
            else:
                lines.append(f"{f.name} = {value!r}")
        lines.append("")
    return "\n".join(lines)


def _field_comment(source: str, name: str) -> list[str]:
    """The ``#:`` comment lines right above ``name:`` in a dataclass's source (empty for a
    field that shares the comment of the field before it)."""
    lines = source.splitlines()
    for k, line in enumerate(lines):
        if line.strip().startswith(f"{name}:"):
            comment = []
            j = k - 1
            while j >= 0 and lines[j].strip().startswith("#:"):
                comment.insert(0, lines[j].strip()[2:].strip())
                j -= 1
            return comment
    return []
