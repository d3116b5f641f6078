"""The live viewer's side of the hub, without a browser: the hooks keep the newest frame and
the viewer's thread draws it; the status panel shows the cameras (mirrored share included)
and the calibration's progress and verdict; a tuning control's change goes to the hub, and a
refused value is put back with the reason."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")

#: Never fuses: runs while the suite compiles the kernels.
USES_KERNELS = False


@pytest.fixture
def live():
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.viewer.app import LiveViewer, start_server

    changes = []
    viewer = LiveViewer(start_server(0), FusionConfig(),
                        retune=lambda config, refused: changes.append((config, refused)))
    viewer.changes = changes
    viewer._stopping.set()  # the tests call the drawing thread's passes themselves
    viewer._thread.join()
    yield viewer
    viewer.stop()


def _snapshot(**fused):
    camera = {"camera": "cam1", "state": "live", "rate": 29.8, "latency_ms": 4.2,
              "bodies": 1, "tracked": 0.93, "offset_ms": -1.5, "late": 2, "dropped": 1,
              "off_clock": 0, "mirrored": 1.0}
    return {"time": 12.0, "cameras": [camera],
            "fused": {"phase": "fusing", "ticks": 300, "people": 1, "rate": 30.0,
                      "latency_ms": 12.0, "cpu": 0.14, **fused}}


def test_the_status_panel_shows_cameras_and_the_calibration_under_way(live):
    live.status(_snapshot(phase="calibrating", calibration_progress=0.4,
                          calibration_verdict="good",
                          calibration_residuals_mm={"cam1-cam2": 24.1}))
    live.update_status()
    panels = live.panels
    assert panels.calibrating.visible and panels.calibrating.value == 40.0
    assert "good" in panels.verdict.content and "cam1-cam2 24.1 mm" in panels.verdict.content
    row = next(line for line in panels.cameras.content.splitlines()
               if line.startswith("| cam1"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells == ["cam1", "live", "29.8", "4", "3", "93%", "100%", "-2"]
    assert "calibrating" in panels.fused.content and "CPU 14 %" in panels.fused.content
    live.status(_snapshot())
    live.update_status()
    assert not panels.calibrating.visible and not panels.verdict.visible


def test_the_hooks_keep_the_newest_frame_and_the_viewer_draws_it(live):
    from skelfuse.model.frames import CameraFrame, FusedFrame
    from skelfuse.sim.simulate import simulate

    recording = simulate("cmu_131_01", "front-3", seed=0).recording
    stream = recording.cameras["cam1"]
    live.attach(["cam1"], [stream.skeleton], recording.calibration)
    live.open(stream.skeleton)
    for k in (10, 11):  # the hub's thread: two ticks before the viewer's thread looks
        frame = CameraFrame(stream.positions[k], stream.states[k], stream.body_ids[k],
                            float(stream.timestamps[k]))
        live.tick(float(stream.timestamps[k]), {"cam1": frame})
        truth = recording.truth.positions[k]
        live.write(FusedFrame(float(stream.timestamps[k]), truth, np.array([7])))
    live.update(0.0)
    drawn = live.scene.drawn
    assert drawn is not None and drawn.time == float(stream.timestamps[11])
    np.testing.assert_array_equal(drawn.fused, recording.truth.positions[11])
    present = stream.body_ids[11] >= 0
    world = recording.calibration.camera("cam1").to_world(stream.positions[11][present])
    np.testing.assert_allclose(drawn.cameras["cam1"].positions, world)
    assert live.scene.camera_joints["cam1"] == int((stream.states[11][present] > 0).sum())
    assert "cam1" in live.panels.camera_toggles
    live.update(0.1)  # nothing new: nothing drawn again
    assert live.drawn == 1


def test_a_tuning_change_goes_to_the_hub_and_a_refused_one_is_put_back(live):
    rule = live.panels.controls["rule"]
    rule.value = "average"  # set from Python: no client, so no callback acts
    assert live.changes == []
    live.panels._changed("rule", rule)  # what the callback does for a person's change
    ((config, refused),) = live.changes
    assert config.rule.rule == "average" and live.config is config
    gate = live.panels.controls["gate"]
    gate.value = 2.0  # below the configuration's range (8)
    live.panels._changed("gate", gate)
    assert len(live.changes) == 1 and gate.value == config.outliers.gate
    assert "refused" in live.panels.tuning_note.content
    assert "outliers.gate" in live.panels.tuning_note.content
    # a change the hub refuses (its state would not fit in memory) puts the panel back
    particles = live.panels.controls["particles"]
    particles.value = 40_000
    live.panels._changed("particles", particles)
    bigger, refused = live.changes[-1]
    assert live.config is bigger and bigger.particles.count == 40_000
    refused("--particles 40000 for 6 people of 25 joints needs 9 GB")
    assert live.config is config and particles.value == config.particles.count
    assert rule.value == "average"
    assert "refused by the hub" in live.panels.tuning_note.content
