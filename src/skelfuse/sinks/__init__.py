"""Sinks: where fused frames go (files now; the live hub's streams next)."""
