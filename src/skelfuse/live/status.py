"""The hub's once-a-second status: a compact table for a terminal, a JSON line for scripts."""

from __future__ import annotations

import json
import math

__all__ = ["status_json", "status_table"]


def _number(value, spec: str, empty: str = "-") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return empty
    return format(value, spec)


def status_table(snapshot: dict) -> str:
    """The status (:meth:`skelfuse.live.hub.Hub.snapshot`) as a few aligned lines: one per
    camera (state, frames/s, latency ms, late and dropped frames, bodies, tracked share,
    clock offset ms), then the fused output."""
    rows = [f"{'camera':<14} {'state':<8} {'Hz':>5} {'lat ms':>7} {'late':>5} {'drop':>5} "
            f"{'bodies':>6} {'tracked':>7} {'clock ms':>9}"]
    for c in snapshot["cameras"]:
        dropped = c.get("dropped", 0) + c["off_clock"]
        rows.append(f"{c['camera'][:14]:<14} {c['state']:<8} {c['rate']:>5.1f} "
                    f"{_number(c['latency_ms'], '7.1f'):>7} {c['late']:>5} {dropped:>5} "
                    f"{c['bodies']:>6} {_number(c['tracked'], '7.0%'):>7} "
                    f"{_number(c['offset_ms'], '9.2f'):>9}")
    f = snapshot["fused"]
    line = (f"fused: {f['phase']}, {f['ticks']:,} ticks at {f['rate']:g} Hz, "
            f"{f['people']} people, latency {_number(f['latency_ms'], '.1f')} ms, "
            f"CPU {100 * f['cpu']:.0f} %")
    if "calibration_progress" in f:
        line += f", calibrating {100 * f['calibration_progress']:.0f} %"
        if f.get("calibration_verdict"):
            residuals = ", ".join(f"{pair} {mm} mm" for pair, mm in
                                  (f.get("calibration_residuals_mm") or {}).items())
            line += f" (so far: {f['calibration_verdict']}" + (f"; {residuals})"
                                                               if residuals else ")")
    rows.append(line)
    return "\n".join(rows)


def status_json(snapshot: dict) -> str:
    """The status as one JSON line (NaN and infinities as null)."""
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, list):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(snapshot), separators=(",", ":"))
