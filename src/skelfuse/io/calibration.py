"""The calibration file: read and write the JSON of :mod:`skelfuse.model.calibration`
(INTERFACES.md schema), atomically."""

from __future__ import annotations

import json
from os import PathLike, fspath

from ..errors import InputError
from ..model.calibration import Calibration
from .atomic import atomic_write_text

__all__ = ["read_calibration", "write_calibration"]


def read_calibration(path: str | PathLike[str]) -> Calibration:
    """Read a calibration JSON file (INTERFACES.md schema)."""
    path = fspath(path)
    try:
        with open(path, encoding="utf-8-sig") as f:  # a byte-order mark is dropped
            data = json.load(f)
    except IsADirectoryError:
        raise InputError("is a folder, not a calibration file", path) from None
    except OSError as error:
        raise InputError(f"cannot read: {error.strerror}", path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file", path) from None
    except json.JSONDecodeError as error:
        raise InputError(f"not valid JSON: {error.msg}", path, line=error.lineno) from None
    except (RecursionError, ValueError) as error:  # nested too deeply, an endless integer
        raise InputError(f"not usable JSON: {type(error).__name__}", path) from None
    return Calibration.from_json(data, path)


def write_calibration(calibration: Calibration, path: str | PathLike[str]) -> None:
    """Write ``calibration`` as JSON, atomically."""
    atomic_write_text(path, json.dumps(calibration.to_json(), indent=2) + "\n")
