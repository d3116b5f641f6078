"""The simulated camera: geometry is exact without errors, a back view mirrors the labels."""

from __future__ import annotations

import numpy as np
import pytest

from skelfuse.model.skeletons import KINECT_V2
from skelfuse.sim.camera import ar1_noise, simulate_camera
from skelfuse.sim.procedural import animate_skeleton
from skelfuse.sim.rigs import make_rig
from skelfuse.sim.sensors import get_sensor

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False


def _actor(frames: int = 120, turn: float = 0.0):
    times = np.arange(frames) / 30.0
    truth = animate_skeleton(KINECT_V2, times, turn_rate=turn)[:, None]
    yaw = turn * times
    facing = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=-1)[:, None]
    return times, truth, facing


def _world(stream, world_from_camera):
    return stream.positions @ world_from_camera[:3, :3].T + world_from_camera[:3, 3]


def test_a_noiseless_camera_reproduces_the_truth_through_its_extrinsic():
    times, truth, facing = _actor()
    sensor = get_sensor("kinect2")
    pose = make_rig("front-1")["cam1"]
    stream, delivered, offset = simulate_camera(
        "c", pose, truth, facing, times, sensor, np.random.default_rng(0),
        sensor.errors.without_errors())
    assert delivered.all() and offset == 0.0
    np.testing.assert_allclose(stream.timestamps, times, atol=1e-12)
    seen = stream.states > 0
    assert seen.mean() > 0.9
    error = np.abs(_world(stream, pose) - truth)[seen]
    assert error.max() < 1e-9


def test_a_camera_behind_the_actor_reports_left_and_right_swapped():
    times, truth, facing = _actor()
    sensor = get_sensor("kinect2")
    behind = make_rig("thesis-facing")["cam2"]  # at azimuth 180°: sees the actor's back
    stream, _, _ = simulate_camera("back", behind, truth, facing, times, sensor,
                                   np.random.default_rng(0), sensor.errors.without_errors())
    world = _world(stream, behind)
    left, right = KINECT_V2.index("HandLeft"), KINECT_V2.index("HandRight")
    # the joint the camera calls HandLeft is at the true right hand
    np.testing.assert_allclose(world[:, 0, left], truth[:, 0, right], atol=1e-9)
    np.testing.assert_allclose(world[:, 0, right], truth[:, 0, left], atol=1e-9)
    assert stream.metadata["back_view_share"] == 1.0


def test_joints_outside_the_field_of_view_are_not_reported_as_tracked():
    times, truth, facing = _actor(60)
    sensor = get_sensor("kinect2")
    # a camera close and low, looking up at the knees: the head is out of view
    from skelfuse.sim.rigs import look_at
    pose = look_at(np.array([0.0, 0.3, 1.2]), np.array([0.0, 0.5, 0.0]))
    stream, _, _ = simulate_camera("low", pose, truth, facing, times, sensor,
                                   np.random.default_rng(0), sensor.errors.without_errors())
    head = KINECT_V2.index("Head")
    present = stream.present
    assert present.any()
    assert (stream.states[present][:, head] < 2).all()


def test_noise_is_correlated_in_time_with_the_stated_spread():
    noise = ar1_noise(np.random.default_rng(3), (20000, 3), 0.01, 0.9)
    assert noise.std() == pytest.approx(0.01, rel=0.05)
    lag1 = np.corrcoef(noise[1:, 0], noise[:-1, 0])[0, 1]
    assert lag1 == pytest.approx(0.9, abs=0.02)


def test_errors_grow_with_distance():
    sensor = get_sensor("kinect2")
    times, truth, facing = _actor(300)
    errors = []
    from skelfuse.sim.rigs import look_at
    for distance in (1.5, 3.5):
        pose = look_at(np.array([0.0, 1.0, distance]), np.array([0.0, 0.9, 0.0]))
        stream, _, _ = simulate_camera("c", pose, truth, facing, times, sensor,
                                       np.random.default_rng(5))
        tracked = stream.states == 2
        errors.append(np.median(np.linalg.norm(_world(stream, pose) - truth, axis=-1)[tracked]))
    assert errors[1] > 1.5 * errors[0]
