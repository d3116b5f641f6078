"""The particle filter: its kernels on known inputs, and fused recordings against the truth."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from conftest import best_camera_mpjpe
from skelfuse.commands.main import main
from skelfuse.evaluation.metrics import mpjpe_mm
from skelfuse.fusion import draws
from skelfuse.fusion import particles as pf
from skelfuse.fusion.config import FusionConfig
from skelfuse.fusion.fuser import fuse_recording
from skelfuse.fusion.kernel.kalman import predict
from skelfuse.sim.simulate import simulate

PARTICLE = {"filter": {"kind": "particle"}}


@pytest.fixture(scope="module")
def front3():
    return simulate("cmu_131_01", "front-3", "kinect2", 3).recording


def _particle_config(**particles) -> FusionConfig:
    return FusionConfig().with_changes(**PARTICLE, particles=particles)


# ----- the kernels on their own ---------------------------------------------------------

class Clouds:
    """One person's clouds for ``joints`` joints, driven through :func:`advance_person`."""

    def __init__(self, joints: int, count: int, dims: int = 6, seed: int = 0, **params):
        threads = numba.config.NUMBA_NUM_THREADS
        self.parts = np.zeros((joints, dims, count), np.float32)
        self.logw = np.zeros((joints, count), np.float32)
        self.states = pf.seed_states(np.random.default_rng(seed), (joints,))
        self.shift = np.zeros((joints, 6))
        self.uniform = np.ones(joints, np.bool_)
        self.tally = np.zeros((joints, 2), np.int64)
        self.init = np.zeros(joints, np.bool_)
        self.x = np.zeros((joints, 6))
        self.pc = np.zeros((joints, 6, 6))
        self.pf = np.zeros(pf.N_PFLOAT)
        self.pf[pf.P_ESS] = params.get("ess", 0.5)
        self.pf[pf.P_GRID] = params.get("grid", 0.0)
        self.pf[pf.P_BIN] = params.get("bin", 0.01)
        self.pf[pf.P_GATE] = params.get("gate", 0.0)
        self.pf[pf.P_RESCUE] = params.get("rescue", 0.0)
        self.pi = np.zeros(pf.N_PINT, np.int64)
        self.pi[pf.P_RESAMPLER] = pf.RESAMPLERS.index(params.get("resampler", "systematic"))
        self.pi[pf.P_ESTIMATOR] = pf.ESTIMATORS.index(params.get("estimator", "mean"))
        self.q = np.full(joints, params.get("q", 2.0))
        self.scratch = (np.zeros((threads, dims, count), np.float32),
                        np.zeros((threads, count), np.int32),
                        np.zeros((threads, count), np.int32),
                        np.zeros((threads, count), np.float32),
                        np.zeros((threads, pf.HIST_CELLS), np.float32))

    def start(self, position, sigma: float, velocity_sigma: float = 0.5) -> None:
        joints = self.x.shape[0]
        self.x[:] = 0.0
        self.x[:, :3] = position
        self.pc[:] = 0.0
        for a in range(3):
            self.pc[:, a, a] = sigma**2
            self.pc[:, 3 + a, 3 + a] = velocity_sigma**2
        self.init[:] = True
        self._advance(np.full(joints, 3), np.zeros((joints, 3)), np.zeros((joints, 3, 3)), 0.0)

    def step(self, dt: float, z=None, sigma: float = 0.01) -> None:
        """Advance by ``dt``; weigh with ``z`` ``(J, 3)`` (σ per axis) unless None. The
        summaries are predicted first, as the fusion kernel does before gating."""
        joints = self.x.shape[0]
        for j in range(joints):
            predict(self.x[j], self.pc[j], dt, self.q[j], self.parts.shape[1] == 3)
        if z is None:
            mode, z, info = np.zeros(joints, np.int64), np.zeros((joints, 3)), np.zeros(
                (joints, 3, 3))
        else:
            mode, info = np.full(joints, 2), np.broadcast_to(np.eye(3) / sigma**2,
                                                             (joints, 3, 3)).copy()
        self._advance(mode, np.asarray(z, float), info, dt)

    def _advance(self, mode, z, info, dt) -> None:
        pf.advance_person(self.parts, self.logw, self.states, self.shift, self.uniform,
                          self.tally, mode.astype(np.int64), z, info, self.x, self.pc, dt, self.q,
                          self.init, self.pf, self.pi, *self.scratch)


def _kalman_steady_sigma(q: float, dt: float, sigma: float) -> float:
    """σ per axis of the optimal (Kalman) constant-velocity estimate in the steady state."""
    f = np.array([[1.0, dt], [0.0, 1.0]])
    noise = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    p = np.eye(2)
    for _ in range(2000):
        p = f @ p @ f.T + noise
        gain = p[:, :1] / (p[0, 0] + sigma**2)
        p = p - gain @ p[:1, :]
    return float(np.sqrt(p[0, 0]))


def test_a_known_straight_walk_is_tracked_as_well_as_the_optimal_filter_would():
    rng = np.random.default_rng(5)
    clouds = Clouds(joints=4, count=4000)
    velocity = np.array([0.8, 0.0, -0.3])  # m/s
    noise = 0.02  # σ per axis of the measurements, metres
    clouds.start(np.zeros(3), noise)
    errors, speeds = [], []
    for k in range(1, 151):
        truth = velocity * k / 30.0
        clouds.step(1 / 30, truth + rng.normal(0.0, noise, (4, 3)), noise)
        if k > 30:
            errors.append(np.linalg.norm(clouds.x[:, :3] - truth, axis=1))
            speeds.append(clouds.x[:, 3:])
    rms = np.sqrt(np.mean(np.square(errors)))
    optimal = np.sqrt(3) * _kalman_steady_sigma(2.0, 1 / 30, noise)  # 27 mm
    assert rms < 1.1 * optimal, (rms, optimal)
    assert rms < 0.8 * noise * np.sqrt(3)  # well below the measurements' own error
    assert np.allclose(np.mean(speeds, axis=(0, 1)), velocity, atol=0.1)  # m/s


def test_a_joint_no_camera_sees_spreads_out_and_holds_its_place_without_nan():
    clouds = Clouds(joints=2, count=3000, dims=3, q=0.05)
    clouds.start(np.array([0.1, 1.0, 2.0]), 0.01)
    spread = []
    for _ in range(30):
        clouds.step(1 / 30)  # nobody sees it
        spread.append(np.trace(clouds.pc[0, :3, :3]))
    assert np.isfinite(clouds.parts).all() and np.isfinite(clouds.x).all()
    assert np.all(np.diff(spread) > 0)
    # a random walk's variance grows by q·dt per axis per tick
    assert spread[-1] - spread[0] == pytest.approx(3 * 0.05 * 29 / 30, rel=0.15)
    assert np.linalg.norm(clouds.x[0, :3] - [0.1, 1.0, 2.0]) < 0.03


def test_the_same_seed_repeats_exactly_and_another_seed_does_not():
    def run(seed):
        rng = np.random.default_rng(1)
        clouds = Clouds(joints=3, count=2000, seed=seed)
        clouds.start(np.zeros(3), 0.02)
        for k in range(20):
            clouds.step(1 / 30, rng.normal(0.0, 0.02, (3, 3)) + k * 0.01, 0.02)
        return clouds.x.copy()

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


@pytest.mark.parametrize("resampler", pf.RESAMPLERS)
def test_every_resampler_keeps_the_count_and_draws_in_proportion_to_the_weights(resampler):
    rng = np.random.default_rng(2)
    n = 20000
    w = rng.random(n).astype(np.float32) ** 3
    counts = np.zeros(n, np.int32)
    total = float(w.sum(dtype=np.float64))
    draws.offspring(w, total, pf.RESAMPLERS.index(resampler), np.array([7, 0], np.uint64), counts)
    expected = n * w / total
    assert counts.sum() == n and counts.min() >= 0
    # pooled over blocks of 200 particles, the copies follow the weights
    blocks = counts.reshape(100, -1).sum(1), expected.reshape(100, -1).sum(1)
    assert np.abs(blocks[0] - blocks[1]).max() < 5 * np.sqrt(blocks[1].max()) + 2
    if resampler in ("systematic", "residual"):  # never fewer than the whole copies
        assert np.all(counts >= np.floor(expected) - (resampler == "systematic"))


def test_resampling_in_place_keeps_every_surviving_particle_where_it_was():
    n = 1000
    pp = np.arange(3 * n, dtype=np.float32).reshape(3, n)
    original = pp.copy()
    w = np.zeros(n, np.float32)
    w[::10] = 1.0  # one particle in ten carries all the weight
    counts = np.zeros(n, np.int32)
    draws.resample(pp, np.zeros(n, np.float32), w, float(w.sum()), 0,
                 np.array([1, 0], np.uint64), counts, np.zeros(n, np.int32))
    survivors = np.arange(0, n, 10)
    assert np.array_equal(pp[:, survivors], original[:, survivors])
    values, copies = np.unique(pp[0], return_counts=True)
    assert set(values) == set(original[0, survivors]) and np.all(copies == 10)


def test_the_histogram_mode_finds_the_heavier_of_two_modes_and_a_grid_rounds_to_it():
    rng = np.random.default_rng(3)
    n = 6000
    heavy = rng.normal([0.05, 1.0, 2.0], 0.004, (4000, 3))
    light = rng.normal([-0.05, 1.0, 2.0], 0.004, (2000, 3))
    pp = np.concatenate([heavy, light]).T.astype(np.float32).copy()
    x = np.concatenate([pp.mean(1), np.zeros(3)])
    out = np.zeros(3)
    hist = np.zeros(pf.HIST_CELLS, np.float32)
    pf._mode(pp, np.ones(n, np.float32), True, x, 0.0, 0.01, hist, out)
    assert np.linalg.norm(out - [0.05, 1.0, 2.0]) < 0.004  # the mean is 0.017 m off it
    pf._mode(pp, np.ones(n, np.float32), True, x, 0.01, 0.01, hist, out)
    assert np.allclose(out / 0.01, np.round(out / 0.01), atol=1e-6)


def test_a_grid_rounds_every_particle_and_suppression_drops_far_particles():
    clouds = Clouds(joints=1, count=3000, grid=0.01, gate=9.0, ess=0.0)
    clouds.start(np.array([0.0, 1.0, 2.0]), 0.05)
    clouds.step(1 / 30, np.array([[0.0, 1.0, 2.0]]), 0.01)
    positions = clouds.parts[0, :3]
    assert np.allclose(positions / 0.01, np.round(positions / 0.01), atol=1e-3)
    far = np.linalg.norm(positions.T - [0.0, 1.0, 2.0], axis=1) / 0.01 > 3.5
    assert far.any()
    assert np.all(clouds.logw[0, far] < -1e29)  # no weight at all


def test_the_fast_exponential_and_normals_are_accurate():
    x = -np.linspace(0.0, 86.0, 200001).astype(np.float32)
    exp = pf._fast_exp(x)
    assert np.max(np.abs(exp / np.exp(x.astype(np.float64)) - 1.0)) < 1e-5
    assert np.all(exp > 1e-38)  # never a denormal
    normals = np.zeros(1_000_000, np.float32)
    draws.fill_normals(normals, np.uint64(11), np.uint64(0))
    z = normals.astype(np.float64)
    assert abs(z.mean()) < 0.005 and abs(z.var() - 1.0) < 0.005
    assert abs(np.mean(z**4) - 3.0) < 0.25  # the eight-term Irwin-Hall sum: 2.85


# ----- the whole pipeline -----------------------------------------------------------------

def test_with_10000_particles_it_is_near_the_kalman_filter_and_beats_the_best_camera(front3):
    truth = front3.truth
    kalman = mpjpe_mm(fuse_recording(front3), truth)
    particle = mpjpe_mm(fuse_recording(front3, config=_particle_config(count=10000)), truth)
    best = best_camera_mpjpe(front3)
    assert particle < 0.8 * best
    assert particle < 1.1 * kalman, (particle, kalman)


def test_sequential_costs_one_weighting_and_equals_the_covariance_rule(front3):
    short = front3  # both rules hand the clouds the same fused likelihood
    config = _particle_config(count=500)
    a = fuse_recording(short, config=config)
    b = fuse_recording(short, config=config.with_changes(rule={"rule": "sequential"}))
    assert np.array_equal(a.positions, b.positions, equal_nan=True)


def test_threads_do_not_change_the_result(front3):
    """Every joint's cloud draws from its own counter-based stream, so one thread and two
    give the same estimates. (Online steps equal the offline run: test_online_offline.)"""
    config = _particle_config(count=300)
    two = fuse_recording(front3, config=config)
    single = fuse_recording(front3, config=config.with_changes(particles={"count": 300,
                                                                          "threads": 1}))
    assert np.isfinite(two.positions).mean() > 0.5
    assert np.array_equal(single.positions, two.positions, equal_nan=True)


def test_the_command_line_runs_the_particle_filter_and_refuses_stray_flags(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "thesis-90", "-o",
                 str(out)]) == 0
    fused = tmp_path / "pf.csv"
    assert main(["fuse", str(out / "recording.skf"), "-o", str(fused), "--filter", "particle",
                 "--particles", "800", "--resampler", "stratified", "--seed", "4",
                 "--particle-gate", "25"]) == 0
    assert "(covariance, particle)" in capsys.readouterr().out
    assert fused.stat().st_size > 1000
    assert main(["fuse", str(out / "recording.skf"), "-o", str(fused), "--grid",
                 "0.01"]) == 2
    assert "--grid is a particle filter setting" in capsys.readouterr().err
    assert main(["fuse", str(out / "recording.skf"), "-o", str(fused), "--filter", "particle",
                 "--particles", "-5"]) == 2
    assert "--particles: must be a whole number from 16 to 1,000,000, got -5" in \
        capsys.readouterr().err


def test_a_cloud_collapsed_onto_one_particle_still_reports_a_usable_covariance():
    # few particles and a wide random walk: resampling keeps one particle, and a covariance
    # computed as E[d²] - mean² cancels to zero or below (bone constraints divide by it)
    clouds = Clouds(joints=1, count=50, dims=3, q=12.0, ess=1.0)
    clouds.start(np.array([0.0, 1.0, 2.0]), 1e-6)
    rng = np.random.default_rng(9)
    for _ in range(40):
        clouds.step(1 / 30, rng.normal([0.0, 1.0, 2.0], 0.03, (1, 3)), 0.03)
        assert np.all(np.diag(clouds.pc[0]) >= 1e-10)
        assert np.all(np.linalg.eigvalsh(clouds.pc[0, :3, :3]) > -1e-12)
        assert np.all(np.abs(clouds.x[0, :3] - [0.0, 1.0, 2.0]) < 2.0)


def test_a_measurement_in_the_clouds_tail_redraws_it_instead_of_collapsing_it():
    def after_sudden_stop(rescue: float) -> Clouds:
        clouds = Clouds(joints=1, count=5000, q=30.0, rescue=rescue)
        clouds.start(np.zeros(3), 0.01, velocity_sigma=0.05)
        clouds.parts[0, 3] += 6.0  # a foot swinging forward at 6 m/s ...
        clouds.x[0, 3] = 6.0
        for k in range(1, 6):
            clouds.step(1 / 30, np.array([[6.0 * k / 30, 0.0, 0.0]]), 0.005)
        clouds.step(1 / 30, np.array([[6.0 * 5 / 30, 0.0, 0.0]]), 0.005)  # ... stops dead
        return clouds

    kept = after_sudden_stop(0.0)
    rescued = after_sudden_stop(0.01)
    assert rescued.tally[0, 1] >= 1 and kept.tally[0, 1] == 0
    # the redrawn cloud keeps the spread a Gaussian posterior would have; the other shrank
    assert np.sqrt(rescued.pc[0, 0, 0]) > 2 * np.sqrt(kept.pc[0, 0, 0])
    assert abs(rescued.x[0, 0] - 1.0) < 0.01  # at the measurement (σ 5 mm), not past it


def test_a_clouds_summary_is_a_covariance_even_when_its_axes_and_velocities_correlate():
    # a fast joint under much process noise: positions spread along one diagonal and each
    # axis's velocity follows its position. The summary leaves out the velocities'
    # cross-axis terms, and the matrix that was left had a negative eigenvalue, which a
    # fixed lag of 9 frames amplified tick by tick to joints 20 m away
    rng = np.random.default_rng(4)
    along = rng.normal(0.0, 0.05, 64)
    pp = np.empty((6, 64), np.float32)
    for a in range(3):
        pp[a] = 1.0 + along + rng.normal(0.0, 0.002, 64)
        pp[3 + a] = 30.0 * (pp[a] - 1.0) + rng.normal(0.0, 0.1, 64)
    w = np.ones(64, np.float32)
    ref = np.ones(3)
    sums, x, pc = np.empty(pf.N_SUMS), np.empty(6), np.empty((6, 6))
    pf._sums(pp, w, ref, sums)
    pf._summary(sums, ref, x, pc)
    assert np.linalg.eigvalsh(pc).min() > 0
    # the variances and each axis's position–velocity term are the cloud's own
    sample = np.cov(pp.astype(np.float64), bias=True)
    np.testing.assert_allclose(np.diag(pc), np.diag(sample), rtol=1e-4)
    for a in range(3):
        np.testing.assert_allclose(pc[a, 3 + a], sample[a, 3 + a], rtol=1e-4)
    # a cloud whose summary is a covariance as it stands keeps its cross-axis terms
    pp[:3] = rng.normal(1.0, 0.05, (3, 64))
    pp[3:] = rng.normal(0.0, 0.1, (3, 64))
    pf._sums(pp, w, ref, sums)
    pf._summary(sums, ref, x, pc)
    sample = np.cov(pp.astype(np.float64), bias=True)
    np.testing.assert_allclose(pc[:3, :3], sample[:3, :3], rtol=1e-4, atol=1e-9)
