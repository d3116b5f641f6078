"""The viewer's panels: status, cameras, tuning, playback and view.

The panels only show and ask: each control calls a method of the viewer
(:class:`~skelfuse.viewer.app.Viewer`), which does the work on its own thread. A value set
from Python (the frame slider following playback, a control put back after a refused value)
reaches the callbacks with no client; those are ignored, so only a person's change acts.
"""

from __future__ import annotations

import math

from ..errors import InputError
from ..fusion.config import ESTIMATORS, FILTERS, MOTION_MODELS, RULES, FusionConfig
from ..model.skeletons import JOINT_GROUPS
from . import tuning

__all__ = ["Panels", "camera_rows", "fused_line"]

#: Slider ranges of the tuning panel (the configuration accepts more; a config file can
#: set it).
PROCESS_NOISE = (0.01, 10.0, 0.01)
GROUP_NOISE = (0.1, 300.0, 0.1)
GATE = (8.0, 400.0, 1.0)
PARTICLES = (100, 50_000, 100)


def _cell(value, spec: str, empty: str = "–") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return empty
    return format(value, spec)


def camera_rows(cameras: list[dict]) -> str:
    """The cameras' status as a Markdown table (short headers, the panel is narrow): state,
    frames/s, latency (ms), dropped frames, tracked share, mirrored share (of the people it
    sees, whose left and right it reports swapped), clock offset (ms)."""
    lines = ["| camera | state | Hz | lat | drop | trk | mir | clk |",
             "|---|---|---|---|---|---|---|---|"]
    for c in cameras:
        drops = c.get("dropped", 0) + c.get("off_clock", 0) + c.get("late", 0)
        lines.append(f"| {c['camera']} | {c['state']} | {_cell(c.get('rate'), '.1f')} | "
                     f"{_cell(c.get('latency_ms'), '.0f')} | {drops} | "
                     f"{_cell(c.get('tracked'), '.0%')} | {_cell(c.get('mirrored'), '.0%')} | "
                     f"{_cell(c.get('offset_ms'), '.0f')} |")
    lines += ["", "lat: latency ms · drop: frames missed · trk: joints tracked · mir: people "
              "seen mirrored · clk: clock offset ms"]
    return "\n".join(lines)


def fused_line(fused: dict) -> str:
    """The fused output in one line: phase, rate, people, CPU, MPJPE where known."""
    parts = [f"**{fused.get('phase', 'fusing')}**"]
    if fused.get("rate") is not None:
        parts.append(f"{fused['rate']:.1f} Hz")
    parts.append(f"{fused.get('people', 0)} people")
    if fused.get("cpu") is not None:
        parts.append(f"CPU {100 * fused['cpu']:.0f} %")
    if fused.get("latency_ms") is not None:
        parts.append(f"latency {fused['latency_ms']:.0f} ms")
    if fused.get("mpjpe_mm") is not None and math.isfinite(fused["mpjpe_mm"]):
        parts.append(f"MPJPE {fused['mpjpe_mm']:.0f} mm so far, "
                     f"{_cell(fused.get('frame_mpjpe_mm'), '.0f')} mm at this frame")
    if fused.get("fused_ticks") is not None:
        parts.append(f"fused {fused['fused_ticks']:,} of {fused['ticks']:,} ticks")
    return " · ".join(parts)


class Panels:
    """Every panel of one viewer (see the module).

    ``viewer`` is the :class:`~skelfuse.viewer.app.Viewer`; ``frames`` the recording's tick
    count (None live: no playback panel); ``tunable`` False disables the tuning panel
    (a given fused result is shown, nothing is fused).
    """

    def __init__(self, server, viewer, config: FusionConfig, *, frames: int | None,
                 tunable: bool = True) -> None:
        self.server, self.viewer, self.config = server, viewer, config
        gui = server.gui
        self.controls: dict[str, object] = {}
        self.camera_toggles: dict[str, object] = {}
        self.tuning_note = None  # the tuning panel's line (None: not tunable)
        with gui.add_folder("Status"):
            self.fused = gui.add_markdown("waiting for the first frame")
            self.calibrating = gui.add_progress_bar(0.0, visible=False)
            self.verdict = gui.add_markdown("", visible=False)
            self.cameras = gui.add_markdown("")
        self.playback = None if frames is None else self._playback(frames)
        with gui.add_folder("Cameras") as self._cameras_folder:
            gui.add_markdown("Show each camera's skeletons; **mirror** flips its left and "
                             "right before fusing.")
        self._tuning(tunable)
        self._view()

    # ----- building -----------------------------------------------------------------
    def _playback(self, frames: int) -> dict[str, object]:
        gui, viewer = self.server.gui, self.viewer
        with gui.add_folder("Playback"):
            play = gui.add_button("Play / pause (space)")
            steps = gui.add_button_group("Step (← →)", ("−1 frame", "+1 frame"))
            frame = gui.add_slider("Frame", min=0, max=max(frames - 1, 1), step=1,
                                   initial_value=0)
            speed = gui.add_slider("Speed", min=0.25, max=4.0, step=0.25, initial_value=1.0)
            loop = gui.add_checkbox("Loop the range", initial_value=False)
            span = gui.add_multi_slider("Range", min=0, max=max(frames - 1, 1), step=1,
                                        initial_value=(0, max(frames - 1, 1)))
        play.on_click(lambda event: viewer.toggle_play())
        steps.on_click(lambda event: viewer.step(-1 if event.target.value.startswith("−")
                                                 else 1))
        frame.on_update(lambda event: event.client is not None and viewer.seek(frame.value))
        speed.on_update(lambda event: viewer.set_speed(speed.value))
        loop.on_update(lambda event: viewer.set_loop(loop.value, span.value))
        span.on_update(lambda event: viewer.set_loop(loop.value, span.value))
        for key, action in (("space", viewer.toggle_play), ("arrowleft", lambda: viewer.step(-1)),
                            ("arrowright", lambda: viewer.step(1))):
            command = gui.add_command(f"playback: {key}", hotkey=key)
            command.on_trigger(lambda event, action=action: action())
        return {"play": play, "steps": steps, "frame": frame, "speed": speed, "loop": loop,
                "range": span}

    def _tuning(self, tunable: bool) -> None:
        gui, config = self.server.gui, self.config
        with gui.add_folder("Tuning", expand_by_default=tunable):
            if not tunable:
                gui.add_markdown("Showing a given fused result: nothing is fused here, so "
                                 "there is nothing to tune.")
                return
            self.tuning_note = gui.add_markdown("Changes apply from the next frame on.")
            self._control("rule", gui.add_dropdown("Rule", RULES, initial_value=config.rule.rule))
            self._control("filter", gui.add_dropdown("Filter", FILTERS,
                                                     initial_value=config.filter.kind))
            self._control("motion", gui.add_dropdown("Motion model", MOTION_MODELS,
                                                     initial_value=config.filter.motion))
            low, high, step = PROCESS_NOISE
            self._control("process_noise", gui.add_slider(
                "Process noise ×", min=low, max=high, step=step,
                initial_value=float(config.filter.process_noise)))
            with gui.add_folder("Process noise per group", expand_by_default=False):
                low, high, step = GROUP_NOISE
                for group in JOINT_GROUPS:
                    value = float(config.filter.group_process_noise[group])
                    self._control(f"noise.{group}", gui.add_slider(
                        group, min=low, max=max(high, value), step=step, initial_value=value))
            low, high, step = GATE
            self._control("gate", gui.add_slider("Gate (χ²)", min=low,
                                                 max=max(high, config.outliers.gate), step=step,
                                                 initial_value=float(config.outliers.gate)))
            self._control("outliers", gui.add_checkbox("Outlier gating",
                                                       initial_value=config.outliers.enabled))
            low, high, step = PARTICLES
            self._control("particles", gui.add_slider(
                "Particles", min=low, max=max(high, config.particles.count), step=step,
                initial_value=int(config.particles.count)))
            self._control("estimator", gui.add_dropdown(
                "Particle estimator", ESTIMATORS, initial_value=config.particles.estimator))
            self._control("constraints", gui.add_checkbox(
                "Bone constraints", initial_value=config.constraints.enabled))
            self.save_path = gui.add_text("Config file", initial_value="skelfuse-config.toml")
            save = gui.add_button("Save config")
            save.on_click(lambda event: self._say(self.viewer.save_config(
                self.save_path.value)))

    def _control(self, key: str, handle) -> None:
        self.controls[key] = handle
        handle.on_update(lambda event: event.client is not None and self._changed(key, handle))

    def _changed(self, key: str, handle) -> None:
        try:
            config = tuning.changed(self.viewer.config, key, handle.value)
            self.viewer.retune(config)
        except InputError as error:
            self._say(f"refused: {error.message}")
            handle.value = tuning.value_of(self.viewer.config, key)
            return
        self._say(f"{key} = {handle.value}: applied")

    def _view(self) -> None:
        gui, viewer = self.server.gui, self.viewer
        with gui.add_folder("View"):
            views = gui.add_button_group("Look from", ("top", "side", "front"))
            views.on_click(lambda event: viewer.look_from(event.target.value, event.client))
            self.person = gui.add_dropdown("Person", ("none yet",), initial_value="none yet")
            centre = gui.add_button("Centre on the person")
            centre.on_click(lambda event: viewer.centre_on(self.person.value, event.client))
            shot = gui.add_button("Screenshot (PNG)")
            shot.on_click(lambda event: self._say(viewer.screenshot(event.client)))
            self.said = gui.add_markdown("")

    def add_camera(self, name: str) -> None:
        """A show toggle (and a mirror toggle, when tunable) for camera ``name``."""
        if name in self.camera_toggles:
            return
        gui = self.server.gui
        with self._cameras_folder:
            shown = gui.add_checkbox(f"show {name}", initial_value=True)
            shown.on_update(lambda event: self.viewer.show_camera(name, shown.value))
            self.camera_toggles[name] = shown
            if "rule" in self.controls:
                mirror = gui.add_checkbox(
                    f"mirror {name}", initial_value=name in self.viewer.config.labels.mirror)
                self._control(f"mirror.{name}", mirror)

    # ----- showing ------------------------------------------------------------------
    def _say(self, text: str | None) -> None:
        if text:
            self.said.content = text
            if self.tuning_note is not None and not text.startswith("wrote "):
                self.tuning_note.content = text

    def show_status(self, cameras: list[dict], fused: dict) -> None:
        """The status panel (cameras as :func:`camera_rows` reads them, the fused output as
        :func:`fused_line`; ``calibration_progress``/``calibration_verdict`` while the hub
        calibrates)."""
        self.cameras.content = camera_rows(cameras)
        self.fused.content = fused_line(fused)
        progress = fused.get("calibration_progress")
        self.calibrating.visible = self.verdict.visible = progress is not None
        if progress is not None:
            self.calibrating.value = round(100 * float(progress), 1)
            verdict = fused.get("calibration_verdict") or "collecting"
            residuals = ", ".join(f"{pair} {mm} mm" for pair, mm in
                                  (fused.get("calibration_residuals_mm") or {}).items())
            self.verdict.content = (f"calibrating: {verdict}" +
                                    (f" (pair residuals {residuals})" if residuals else ""))

    def show_config(self, config: FusionConfig, note: str) -> None:
        """Put every tuning control to ``config`` (a change was refused), saying why."""
        for key, handle in self.controls.items():
            handle.value = tuning.value_of(config, key)
        self._say(note)

    def show_people(self, ids: list[int]) -> None:
        """The persons the centring dropdown offers."""
        options = tuple(str(i) for i in ids) or ("none yet",)
        if tuple(self.person.options) != options:
            self.person.options = options

    def show_frame(self, index: int) -> None:
        """The frame slider follows playback."""
        if self.playback is not None and self.playback["frame"].value != index:
            self.playback["frame"].value = index
