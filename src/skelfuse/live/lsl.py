"""The live transport over Lab Streaming Layer (``pylsl``, which bundles liblsl).

liblsl reads its configuration once, before its first stream: :func:`configure` applies
``--lsl-config FILE`` (or the shipped loopback-only one, :data:`LOOPBACK`) then. Without
either, liblsl's own rules hold: ``LSLAPICFG``, then ``lsl_api.cfg`` in the usual places,
else discovery over the local network (what a real rig of several machines needs).
"""

from __future__ import annotations

import contextlib
import os
import time
from importlib import resources

import numpy as np

from ..errors import InputError
from .layout import Description
from .transport import Found

__all__ = ["LOOPBACK", "LslTransport", "configure"]

#: The shipped configuration that keeps discovery on this machine (tests, benchmarks, a
#: one-machine demo).
LOOPBACK = "loopback"
#: Seconds of samples liblsl buffers per inlet: bounds memory whatever a node pushes.
INLET_SECONDS = 2
#: Seconds discovery keeps a stream it no longer hears from.
FORGET_AFTER = 1.0

_configured: list[str] = []


def loopback_path() -> str:
    """Path of the shipped loopback-only liblsl configuration."""
    return str(resources.files("skelfuse.data").joinpath("lsl-loopback.cfg"))


def configure(config: str | None = None):
    """Import ``pylsl`` with ``config`` (a file, :data:`LOOPBACK`, or None for liblsl's own
    rules) in force; returns the module. Only the first call's configuration can take
    effect (liblsl reads it once); a later, different one is an error."""
    path = loopback_path() if config == LOOPBACK else config
    if path is not None and not os.path.isfile(path):
        raise InputError("no such liblsl configuration file", path)
    if _configured and path is not None and _configured[0] != path:
        raise InputError(f"liblsl is already configured with {_configured[0]}", path)
    try:
        import pylsl
    except ImportError:
        raise InputError("live streams need pylsl: pip install 'skelfuse[live]'") from None
    if not _configured:
        if path is not None:
            pylsl.set_config_filename(path)
        _configured.append(path or os.environ.get("LSLAPICFG", ""))
    return pylsl


class _Outlet:
    def __init__(self, pylsl, info) -> None:
        self._outlet = pylsl.StreamOutlet(info, chunk_size=1, max_buffered=INLET_SECONDS)

    def push(self, sample: np.ndarray, timestamp: float) -> None:
        self._outlet.push_sample(np.asarray(sample, dtype=np.float32), timestamp)

    def close(self) -> None:
        del self._outlet


class _Inlet:
    def __init__(self, pylsl, info) -> None:
        self._inlet = pylsl.StreamInlet(info, max_buflen=INLET_SECONDS, recover=True,
                                        processing_flags=0)
        full = self._inlet.info(timeout=2.0)
        self.xml = full.as_xml()
        self.channels = full.channel_count()
        self._inlet.open_stream(timeout=2.0)
        self._offset: float | None = None
        self._checked = 0.0
        self._buffer = np.empty((1024, self.channels), dtype=np.float32)
        self.clock_offset(wait=1.0)

    def pull(self) -> tuple[np.ndarray, np.ndarray]:
        chunks, stamps = [], []
        while self._inlet.samples_available():  # a cheap check spares most pulls
            _, times = self._inlet.pull_chunk(timeout=0.0, max_samples=len(self._buffer),
                                              dest_obj=self._buffer)
            if not times:
                break
            chunks.append(self._buffer[:len(times)].copy())
            stamps.extend(times)
            if len(times) < len(self._buffer):
                break
        if not chunks:
            return np.empty((0, self.channels), np.float32), np.empty(0)
        return np.concatenate(chunks), np.asarray(stamps, dtype=np.float64)

    def clock_offset(self, wait: float = 0.0) -> float | None:
        now = time.monotonic()
        if self._offset is None or now - self._checked >= 1.0:
            self._checked = now
            # liblsl refreshes its estimate in the background; this reads it (a timeout or
            # a lost stream keeps the last)
            with contextlib.suppress(Exception):
                self._offset = self._inlet.time_correction(timeout=wait)
        return self._offset

    def close(self) -> None:
        self._inlet.close_stream()
        del self._inlet


class LslTransport:
    """:class:`~skelfuse.live.transport.Transport` over Lab Streaming Layer: MoCap streams,
    discovery by a continuous resolver, clocks mapped by LSL's time correction (clock
    synchronisation only: no dejittering, which misplaced timestamps by up to 314 ms once a
    camera dropped frames)."""

    def __init__(self, config: str | None = None) -> None:
        self._lsl = configure(config)
        self._resolver = None

    def clock(self) -> float:
        return self._lsl.local_clock()

    def outlet(self, name: str, source_id: str, description: Description, rate: float):
        lsl = self._lsl
        info = lsl.StreamInfo(name, "MoCap", description.channel_count, rate,
                              lsl.cf_float32, source_id)
        channels = info.desc().append_child("channels")
        for entry in description.channels:
            channel = channels.append_child("channel")
            for tag, text in entry.items():
                channel.append_child_value(tag, text)
        acquisition = info.desc().append_child("acquisition")
        for tag, text in description.acquisition.items():
            acquisition.append_child_value(tag, text)
        return _Outlet(lsl, info)

    def discover(self) -> list[Found]:
        if self._resolver is None:
            self._resolver = self._lsl.ContinuousResolver(prop="type", value="MoCap",
                                                          forget_after=FORGET_AFTER)
        return [Found(info.name(), info.source_id(), info.uid(), info.channel_count(),
                      info.nominal_srate(), info.hostname(), info)
                for info in self._resolver.results()]

    def open(self, found: Found) -> _Inlet:
        try:
            return _Inlet(self._lsl, found.handle)
        except Exception as error:  # liblsl's LostError, TimeoutError
            raise OSError(f"stream {found.name!r}: {error or type(error).__name__}") from None
