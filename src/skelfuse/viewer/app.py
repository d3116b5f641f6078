"""The browser viewer: a viser server on 127.0.0.1 with the scene and the panels, and the
two things it shows.

- :class:`LiveViewer` watches a running hub: it is one of the hub's sinks (the fused
  frames) and its tick watcher (each tick's camera frames). Both only keep the newest
  frame, so the hub spends microseconds per tick on it; the viewer's own thread draws at
  most :data:`DRAW_RATE` frames a second, and viser drops the updates a slow browser has
  not taken yet in favour of newer ones, so a slow or closed browser never slows the
  fusion. Tuning goes to the hub (:meth:`~skelfuse.live.hub.Hub.retune`), which applies it
  between two ticks through ``Fuser.set_config``.
- :class:`PlaybackViewer` plays a recording (:class:`~skelfuse.viewer.playback.Player`):
  play, pause, 0.25–4× speed, steps, scrubbing and a loop range; a change of the tuning
  re-fuses from the frame shown on.

viser is imported only here, when a viewer is made (``pip install 'skelfuse[viewer]'``).
"""

from __future__ import annotations

import io
import logging
import os
import threading
import time
from collections.abc import Callable

import numpy as np

from ..errors import InputError
from ..fusion.config import FusionConfig
from ..model.frames import FusedFrame
from ..model.skeletons import SkeletonDefinition
from ..sinks.base import BaseSink
from .panels import Panels
from .playback import FrameView, Player, camera_view
from .scene import Scene

__all__ = ["DRAW_RATE", "LiveViewer", "PlaybackViewer", "Viewer", "start_server",
           "stop_server"]

logger = logging.getLogger(__name__)

#: Most frames drawn per second.
DRAW_RATE = 20.0
#: Seconds between status panel updates.
STATUS_EVERY = 0.25


def start_server(port: int = 0, host: str = "127.0.0.1", label: str = "skelfuse"):
    """A ``viser.ViserServer`` on ``host:port`` (0: any free port), quiet, without the
    share button (it would open a tunnel off this machine). ``OSError`` when the port is
    taken."""
    try:
        import viser
    except ImportError as error:
        raise InputError("the viewer needs viser: pip install 'skelfuse[viewer]'") from error
    import contextlib

    # viser prints a banner on stdout whatever its verbose flag; stdout is the command's
    # (``viewer: URL`` is its one line there)
    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
        if port and server.get_port() != port:  # viser moves on to the next free port
            server.stop()
            import errno

            raise OSError(errno.EADDRINUSE, "the port is taken")
    server.gui.configure_theme(show_share_button=False, dark_mode=False,
                               control_width="medium")
    server.gui.main_panel.dock_right()  # a sidebar beside the 3D view, not over it
    # and no page may ask for a share link: that would open a tunnel off this machine
    server.request_share_url = _no_share
    return server


def _no_share(*args, **kwargs) -> None:
    return None


def stop_server(server) -> None:
    """Stop a server from :func:`start_server` (quietly: viser says so on stdout)."""
    import contextlib

    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


class Viewer:
    """What both viewers share: the server, scene, panels and the actions of the panels.

    ``frames`` is the recording's tick count (None live); ``tunable`` False shows a given
    result without fusing; ``screenshots`` the folder PNGs go to.
    """

    def __init__(self, server, fused_skeleton: SkeletonDefinition, config: FusionConfig, *,
                 truth_skeleton: SkeletonDefinition | None = None, frames: int | None = None,
                 tunable: bool = True, screenshots: str = ".") -> None:
        self.server = server
        self.config = config
        self.screenshots = screenshots
        self.scene = Scene(server, fused_skeleton, truth_skeleton)
        self.panels = Panels(server, self, config, frames=frames, tunable=tunable)
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.drawn = 0  # frames drawn so far
        self.index = 0  # the frame shown (a recording's tick)

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}/"

    # ----- the drawing thread -----------------------------------------------------------
    def start(self) -> None:
        """Start drawing (the viewer's own thread)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="skelfuse-viewer",
                                            daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        period = 1.0 / DRAW_RATE
        next_status = 0.0
        failed = False
        while not self._stopping.is_set():
            started = time.perf_counter()
            try:
                self.update(started)
                if started >= next_status:
                    next_status = started + STATUS_EVERY
                    self.update_status()
            except Exception:  # the viewer must not die of one bad frame; say it once
                if not failed:
                    logger.exception("the viewer failed to draw a frame")
                    failed = True
            self._stopping.wait(max(0.0, period - (time.perf_counter() - started)))

    def update(self, now: float) -> None:
        """Draw what is new (one pass of the drawing thread)."""

    def update_status(self) -> None:
        """Refresh the status panel."""

    def add_camera(self, name: str) -> None:
        """Camera ``name`` in the scene (its colour) and in the Cameras panel."""
        self.scene.add_camera(name)
        self.panels.add_camera(name)

    def draw(self, view: FrameView) -> None:
        """Draw ``view``: its messages wait in viser's buffer for the browsers (and a
        browser that connects later gets the scene as it stands)."""
        self.scene.draw(view)
        self.panels.show_people([int(i) for i in view.fused_ids])
        self.drawn += 1

    def stop(self) -> None:
        """Stop drawing and serving."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        stop_server(self.server)

    # ----- the panels' actions ------------------------------------------------------------
    def retune(self, config: FusionConfig) -> None:
        """Fuse with ``config`` from the next frame on (InputError: refused)."""
        self.config = config

    def show_camera(self, name: str, shown: bool) -> None:
        self.scene.show_camera(name, shown)

    def _clients(self, client) -> list:
        return [client] if client is not None else list(self.server.get_clients().values())

    def look_from(self, which: str, client=None) -> None:
        """Look at the people from the ``top``, ``side`` (+x) or ``front`` (+z)."""
        centres = list(self.scene.people_centres().values())
        centre = np.mean(centres, axis=0) if centres else self.scene.rig_centre
        # near enough that a person fills a good part of the view; the rig from its edge
        distance = 3.2 if centres else 1.2 * self.scene.rig_radius
        offset = {"top": (0.0, distance, 0.01), "side": (distance, 0.3, 0.0),
                  "front": (0.0, 0.3, distance)}[which]
        for each in self._clients(client):
            with each.atomic():  # (viser moves the target with the position: position first)
                each.camera.position = centre + np.array(offset)
                each.camera.look_at = centre

    def centre_on(self, person: str, client=None) -> None:
        """Turn the view to person ``person`` (an id, as the dropdown gives it)."""
        centres = self.scene.people_centres()
        try:
            centre = centres[int(person)]
        except (ValueError, KeyError):
            return
        for each in self._clients(client):
            with each.atomic():
                offset = np.asarray(each.camera.position) - np.asarray(each.camera.look_at)
                each.camera.position = centre + offset
                each.camera.look_at = centre

    def screenshot(self, client=None) -> str:
        """Render the view of ``client`` (default: the first connected) to a PNG in the
        screenshot folder; what was written, for the panel."""
        from ..io.atomic import atomic_write_bytes

        clients = self._clients(client)
        if not clients:
            return "no browser is connected: nothing to take a screenshot of"
        each = clients[0]
        height = each.camera.image_height or 720
        width = each.camera.image_width or 1280
        image = each.get_render(height=height, width=width, transport_format="png")
        path = os.path.join(self.screenshots, time.strftime("skelfuse-%Y%m%d-%H%M%S") +
                            f"-{max(self.index, 0):06d}.png")
        try:
            atomic_write_bytes(path, _png(image))
        except OSError as error:
            return f"cannot write {path}: {error.strerror or error}"
        self.on_screenshot(path)
        return f"wrote {path}"

    def on_screenshot(self, path: str) -> None:
        """Told of each screenshot written (the commands print it)."""

    def save_config(self, path: str) -> str:
        """Write the configuration in use as the TOML ``--config`` reads."""
        from ..fusion.config_file import defaults_toml
        from ..io.atomic import atomic_write_text

        if not path.strip():
            return "name the file first"
        try:
            atomic_write_text(path, defaults_toml(self.config))
        except OSError as error:
            return f"cannot write {path}: {error.strerror or error}"
        return f"wrote {path}"

    # playback (a recording's viewer overrides these)
    def toggle_play(self) -> None: ...

    def step(self, frames: int) -> None: ...

    def seek(self, index: int) -> None: ...

    def set_speed(self, speed: float) -> None: ...

    def set_loop(self, on: bool, span) -> None: ...


def _png(image: np.ndarray) -> bytes:
    """``(H, W, 3 or 4)`` uint8 as PNG bytes."""
    import matplotlib.image

    buffer = io.BytesIO()
    matplotlib.image.imsave(buffer, np.ascontiguousarray(image), format="png")
    return buffer.getvalue()


class LiveViewer(Viewer, BaseSink):
    """The viewer of a running hub (see the module): a sink of the hub and its tick
    watcher (``Hub(on_tick=viewer.tick)``); ``retune(config, refused)`` is told of each
    change (the hub's :meth:`~skelfuse.live.hub.Hub.retune`), and calls ``refused(reason)``
    if the hub cannot take it: the panel then goes back to the configuration in force."""

    def __init__(self, server, config: FusionConfig, *,
                 retune: Callable[[FusionConfig, Callable[[str], None]], None],
                 screenshots: str = ".") -> None:
        from ..model.skeletons import get_skeleton

        # the fused skeleton is known once fusion starts (open); until then Kinect v2's
        Viewer.__init__(self, server, get_skeleton("kinect2"), config,
                        screenshots=screenshots)
        self._retune = retune
        self._frameset: tuple[float, dict] | None = None
        self._fused: FusedFrame | None = None
        self._snapshot: dict | None = None
        self._shown: tuple = (None, None)  # the (frameset, fused frame) drawn last
        self._rate = None  # fused frames per second, from the last two snapshots
        self._cameras: list[str] = []
        self._skeletons: list[SkeletonDefinition] = []
        self._calibration = None
        self.start()

    # the hub's side: keep the newest, return at once
    def open(self, skeleton: SkeletonDefinition, *, rate: float | None = None) -> None:
        """Fusion starts: the fused skeleton."""
        if skeleton is not self.scene.fused_skeleton:
            self.scene.set_fused_skeleton(skeleton)

    def attach(self, cameras: list[str], skeletons: list[SkeletonDefinition],
               calibration) -> None:
        """The fuser's cameras, their skeletons and the calibration (fusion started)."""
        self._cameras, self._skeletons = list(cameras), list(skeletons)
        self._calibration = calibration

    def tick(self, time_: float, frameset: dict) -> None:
        """A tick's camera frames (camera name -> ``CameraFrame``, camera frame), as the
        hub fuses them."""
        self._frameset = (time_, frameset)

    def write(self, frame: FusedFrame) -> None:
        self._fused = frame

    def status(self, snapshot: dict) -> None:
        """The hub's once-a-second status (the fused rate: frames published since the
        snapshot before, over the time between)."""
        before, self._snapshot = self._snapshot, snapshot
        if before is not None and snapshot["time"] > before["time"]:
            self._rate = ((snapshot["fused"]["published"] - before["fused"]["published"])
                          / (snapshot["time"] - before["time"]))

    def close(self, error: BaseException | None = None) -> None:  # the sink's close
        """Fusion ended; the page keeps the last frame until :meth:`stop`."""

    def retune(self, config: FusionConfig) -> None:
        before = self.config

        def refused(reason: str) -> None:  # (the hub's thread)
            if self.config is config:
                self.config = before
                self.panels.show_config(before, f"refused by the hub: {reason}")

        self.config = config
        self._retune(config, refused)

    # the viewer's side
    def update(self, now: float) -> None:
        frameset, fused = self._frameset, self._fused
        if fused is None or (frameset is self._shown[0] and fused is self._shown[1]):
            return
        if not self.server.get_clients() and self.drawn:
            return  # nobody is looking: no work for the hub's process (drawn on connect)
        self._shown = (frameset, fused)
        if self._calibration is not None:
            self.scene.set_calibration(self._calibration,
                                       dict(zip(self._cameras, self._skeletons, strict=True)))
        cameras = {}
        if frameset is not None:
            for name, skeleton in zip(self._cameras, self._skeletons, strict=True):
                frame = frameset[1].get(name)
                view = None if frame is None else camera_view(
                    self._calibration, name, frame.positions, frame.states, frame.body_ids,
                    skeleton)
                if view is not None:
                    cameras[name] = view
        for name in self._cameras:
            self.add_camera(name)
        view = FrameView(-1, fused.time, cameras, np.asarray(fused.positions),
                         np.asarray(fused.person_ids))
        self.draw(view)

    def update_status(self) -> None:
        snapshot = self._snapshot
        if snapshot is None:
            return
        self.panels.show_status(snapshot["cameras"], dict(snapshot["fused"], rate=self._rate))


class PlaybackViewer(Viewer):
    """The viewer of a recording (see the module): ``player`` fuses it as it is watched."""

    def __init__(self, server, player: Player, *, screenshots: str = ".") -> None:
        Viewer.__init__(self, server, player.skeleton, player.config,
                        truth_skeleton=None if player.truth is None else player.truth.skeleton,
                        frames=len(player), tunable=player.given is None,
                        screenshots=screenshots)
        self.player = player
        self.playing = False
        self.speed = 1.0
        self.loop: tuple[int, int] | None = None
        self.position = 0.0  # the playhead, ticks
        self.index = -1  # the frame drawn (none yet)
        self._last = time.perf_counter()
        self._dirty = True
        self._rate = self._tick_rate()
        self._fusing = False
        skeletons = {s.name: s.skeleton for s in player.streams}
        self.scene.set_calibration(player.calibration, skeletons)
        for name in player.cameras:
            self.add_camera(name)
        self.start()

    def _tick_rate(self) -> float:
        from ..sync.match import median_period

        times = self.player.times
        return 1.0 / median_period(times) if times.size > 1 else 30.0

    # the panels' actions (any thread): they only set what the drawing thread reads
    def toggle_play(self) -> None:
        if not self.playing and int(self.position) >= len(self.player) - 1 and self.loop is None:
            self.position = 0.0  # at the end, play starts again from the start
        self.playing = not self.playing
        self._last = time.perf_counter()

    def step(self, frames: int) -> None:
        self.playing = False
        self.position = float(np.clip(int(self.position) + frames, 0, len(self.player) - 1))

    def seek(self, index: int) -> None:
        self.position = float(np.clip(int(index), 0, len(self.player) - 1))

    def set_speed(self, speed: float) -> None:
        self.speed = float(np.clip(speed, 0.25, 4.0))

    def set_loop(self, on: bool, span) -> None:
        self.loop = (int(min(span)), int(max(span))) if on else None

    def retune(self, config: FusionConfig) -> None:
        self.player.retune(int(self.position), config)
        self.config = config
        self._dirty = True

    # the drawing thread
    def update(self, now: float) -> None:
        elapsed, self._last = now - self._last, now
        last = len(self.player) - 1
        if self.playing and not self._fusing:
            self.position += elapsed * self.speed * self._rate
            low, high = self.loop if self.loop is not None else (0, last)
            if self.position > high + 0.999:
                if self.loop is not None:
                    self.position = float(low)
                else:
                    self.position, self.playing = float(last), False
            elif self.position < low:
                self.position = float(low)
        index = int(self.position)
        if index == self.index and not self._dirty:
            return
        view = self.player.frame(index, budget=2 * int(self._rate) + 64)
        self._fusing = view is None
        if view is None:  # still fusing up to it: the playhead waits
            return
        self._dirty = False
        self.index = index
        self.draw(view)
        self.panels.show_frame(index)

    def update_status(self) -> None:
        index = max(self.index, 0)
        view = self.scene.drawn
        fused = {"phase": "fusing…" if self._fusing else
                 ("playing" if self.playing else "paused"),
                 "rate": self._rate * self.speed if self.playing else None,
                 "people": 0 if view is None else len(view.fused_ids),
                 "fused_ticks": self.player.fused_ticks, "ticks": len(self.player)}
        if self.player.truth is not None:
            fused["mpjpe_mm"] = self.player.running_error_mm(index)
            fused["frame_mpjpe_mm"] = self.player.frame_error_mm(index)
        self.panels.show_status(self.player.camera_status(index, view), fused)
