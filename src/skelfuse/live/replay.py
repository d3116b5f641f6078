"""The exact replay of a live recording: the recorded ticks, with the recorded frames,
through the same ``Fuser.step`` calls the hub made.

Which frame stood for which tick depended live on when frames arrived, so re-synchronising
a recording (``Fuser.run``) gives other ticks. The recorder stores the tick table instead
(:mod:`skelfuse.live.recorder`); :func:`replay` builds the hub's fuser (cameras, skeletons,
calibration, by default the stored configuration) and steps it through that table, each
frame at its recorded hub time, then flushes it: exactly what the hub published.
``skelfuse fuse LIVE.skf -o OUT.csv`` writes it (:func:`replay_to`).
"""

from __future__ import annotations

from collections.abc import Iterator
from os import PathLike, fspath

from ..fusion.config import FusionConfig
from ..fusion.config_file import config_from_toml
from ..fusion.fuser import Fuser
from ..io.live_file import LiveData, read_live
from ..model.calibration import Calibration
from ..model.frames import CameraFrame, FusedFrame
from ..sinks import Tally, open_sink

__all__ = ["replay", "replay_fuser", "replay_to", "stored_config"]


def stored_config(data: LiveData) -> FusionConfig:
    """The configuration the hub fused with, as stored in the recording."""
    return config_from_toml(data.config_toml, "the live recording's live/config.toml")


def _data(source: LiveData | str | PathLike[str]) -> LiveData:
    return source if isinstance(source, LiveData) else read_live(fspath(source))


def replay_fuser(data: LiveData, config: FusionConfig | None = None,
                 calibration: Calibration | None = None) -> Fuser:
    """The hub's fuser: the recording's cameras in its order, their skeletons, its
    calibration (or ``calibration``), the stored configuration (or ``config``), the stored
    fused skeleton."""
    recording = data.recording
    return Fuser(data.cameras, data.camera_skeletons,
                 recording.calibration if calibration is None else calibration,
                 stored_config(data) if config is None else config, data.skeleton)


def replay(source: LiveData | str | PathLike[str], config: FusionConfig | None = None, *,
           calibration: Calibration | None = None) -> Iterator[FusedFrame]:
    """The fused frames of a live recording's ticks, as the hub published them.

    Parameters
    ----------
    source:
        A live recording's path, or what :func:`skelfuse.io.live_file.read_live` read.
    config:
        Fusion parameters for the whole replay; default: those stored in the recording,
        with every change made while the hub ran applied at its tick (the output is then
        identical to what was published).
    calibration:
        Default: the recording's.

    Yields
    ------
    FusedFrame
        Time in seconds (world clock), positions ``(N, J, 3)`` metres in the world frame,
        person ids ``(N,)``: each ``Fuser.step`` result that is not None, then
        ``Fuser.flush()``'s.
    """
    data = _data(source)
    return _stepped(data, replay_fuser(data, config, calibration), retuned=config is None)


def _stepped(data: LiveData, fuser, retuned: bool) -> Iterator[FusedFrame]:
    """``fuser`` stepped through ``data``'s tick table (see :func:`replay`), with the
    recorded configuration changes where ``retuned``."""
    # a camera that never sent a frame has no stream, and -1 in every tick
    streams = [data.recording.cameras.get(name) for name in data.cameras]
    chosen = data.chosen.tolist()
    changes: dict[int, list[str]] = {}
    for tick, text in data.retunes if retuned else ():
        changes.setdefault(tick, []).append(text)
    for index, (time, row) in enumerate(zip(data.tick_times.tolist(), chosen, strict=True)):
        for text in changes.get(index, ()):
            fuser.set_config(config_from_toml(text, f"the configuration changed at tick "
                                                    f"{index}"))
        frameset: dict[str, CameraFrame | None] = {}
        for name, stream, i in zip(data.cameras, streams, row, strict=True):
            frameset[name] = None if i < 0 else CameraFrame(
                stream.positions[i], stream.states[i], stream.body_ids[i],
                float(stream.timestamps[i]))
        frame = fuser.step(time, frameset)
        if frame is not None:
            yield frame
    yield from fuser.flush_all()


def replay_to(source: LiveData | str | PathLike[str], output: str | PathLike[str],
              config: FusionConfig | None = None, *,
              calibration: Calibration | None = None, retuned: bool | None = None) -> Tally:
    """Write the replay to the sink ``output`` names (a fused CSV, or a ``.skf`` of the
    fused people), one frame at a time, as the hub's sink was written: the same bytes.
    ``retuned``: apply the recorded changes of the configuration at their ticks (default:
    when ``config`` is None). Returns the counts."""
    data = _data(source)
    fuser = replay_fuser(data, config, calibration)  # a bad configuration fails before the sink
    tally = Tally()
    with open_sink(output, fuser.skeleton, calibration=fuser.calibration) as sink:
        for frame in _stepped(data, fuser, config is None if retuned is None else retuned):
            tally.add(frame)
            sink.write(frame)
    return tally
