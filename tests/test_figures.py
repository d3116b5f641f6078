"""The report's figures: valid PNGs of the promised size that follow the data, lazily imported."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from skelfuse.errors import InputError
from skelfuse.evaluation.figures import (
    ERROR_PER_JOINT_FILE,
    _bridge_gaps,
    plot_error_per_joint,
    plot_trajectory,
    readable_joint_name,
    write_report,
)
from skelfuse.evaluation.metrics import evaluate
from skelfuse.model.recording import PoseSequence
from skelfuse.model.skeletons import KINECT_V1, KINECT_V2, joint_mapping
from skelfuse.sim.procedural import animate_skeleton

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

RATE = 30.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: (height, width, RGBA) of every figure: 1200 × 700 px at 100 dpi.
PNG_SHAPE = (700, 1200, 4)


def make_truth(n_frames: int = 60) -> PoseSequence:
    """One person walking on the spot and turning, world frame, metres."""
    times = np.arange(n_frames) / RATE
    positions = animate_skeleton(KINECT_V2, times)[:, None]  # (T, 1, J, 3)
    return PoseSequence(times, positions, np.array([3]), KINECT_V2)


def noisy(truth: PoseSequence, sigma_m: float, seed: int) -> PoseSequence:
    """``truth`` plus Gaussian noise of ``sigma_m`` metres per axis, under another person id."""
    rng = np.random.default_rng(seed)
    positions = truth.positions + rng.normal(scale=sigma_m, size=truth.positions.shape)
    return PoseSequence(truth.timestamps, positions, np.array([11]), truth.skeleton)


def make_case(seed: int = 0):
    truth = make_truth()
    estimates = {"fused": noisy(truth, 0.01, seed), "naive average": noisy(truth, 0.04, seed + 1)}
    rows = {name: evaluate(estimate, truth) for name, estimate in estimates.items()}
    return truth, estimates, rows


def read_png(path) -> np.ndarray:
    from matplotlib.image import imread

    with open(path, "rb") as f:
        assert f.read(8) == PNG_MAGIC
    return imread(path)


@pytest.fixture(scope="module")
def case():
    return make_case()


# --------------------------------------------------------------------------------------
# The report


def test_write_report_writes_two_pngs_of_the_promised_size(case, tmp_path):
    truth, estimates, rows = case
    paths = write_report(tmp_path / "report", truth, estimates, rows)
    assert paths == [str(tmp_path / "report" / ERROR_PER_JOINT_FILE),
                     str(tmp_path / "report" / "trajectory_HandRight.png")]
    for path in paths:
        image = read_png(path)
        assert image.shape == PNG_SHAPE
        assert image[..., :3].std() > 0.05  # something is drawn, not a blank page
    # atomic writes leave no temporary files behind
    assert sorted(os.listdir(tmp_path / "report")) == sorted(os.path.basename(p) for p in paths)


def test_report_takes_the_skeletons_spelling_of_the_joint(case, tmp_path):
    truth, estimates, rows = case
    paths = write_report(tmp_path, truth, estimates, rows, joint="hand_left")
    assert os.path.basename(paths[1]) == "trajectory_HandLeft.png"
    assert read_png(paths[1]).shape == PNG_SHAPE


def test_figures_follow_the_data(case, tmp_path):
    truth, estimates, rows = case
    first = write_report(tmp_path / "a", truth, estimates, rows)
    again = write_report(tmp_path / "b", truth, estimates, rows)
    other = write_report(tmp_path / "c", *make_case(seed=5))
    for a, b, c in zip(first, again, other, strict=True):
        with open(a, "rb") as fa, open(b, "rb") as fb, open(c, "rb") as fc:
            data = fa.read()
            assert data == fb.read(), f"{a}: same data should give the same image"
            assert data != fc.read(), f"{a}: other data should give another image"
        # and not only in the bytes: the pixels differ
        assert not np.array_equal(read_png(a), read_png(c))


def test_trajectory_of_another_joint_differs(case, tmp_path):
    truth, estimates, _ = case
    plot_trajectory(truth, estimates, "HandRight", tmp_path / "right.png")
    plot_trajectory(truth, estimates, "FootLeft", tmp_path / "foot.png")
    assert not np.array_equal(read_png(tmp_path / "right.png"), read_png(tmp_path / "foot.png"))


def test_estimates_on_other_rates_and_with_gaps_are_drawn(tmp_path):
    """A 15 Hz estimate, one with a dropout and one that never saw the hand all plot."""
    truth = make_truth()
    half_rate = noisy(truth, 0.01, 1)
    half_rate = PoseSequence(half_rate.timestamps[::2], half_rate.positions[::2],
                             half_rate.person_ids, KINECT_V2)
    dropout = noisy(truth, 0.01, 2)
    dropout.positions[20:40] = np.nan
    handless = noisy(truth, 0.01, 3)
    handless.positions[..., KINECT_V2.index("HandRight"), :] = np.nan
    estimates = {"15 Hz": half_rate, "dropout": dropout, "no hand": handless}
    plot_trajectory(truth, estimates, "HandRight", tmp_path / "t.png")
    plot_trajectory(truth, {}, "HandRight", tmp_path / "truth_only.png")
    assert read_png(tmp_path / "t.png").shape == PNG_SHAPE
    assert not np.array_equal(read_png(tmp_path / "t.png"), read_png(tmp_path / "truth_only.png"))


def test_a_joint_never_estimated_has_no_bar_but_the_figure_is_drawn(case, tmp_path):
    truth, _, rows = case
    partial = noisy(truth, 0.02, 9)
    partial.positions[..., KINECT_V2.index("HandTipLeft"), :] = np.nan
    rows = {**rows, "partial": evaluate(partial, truth)}
    assert np.isnan(rows["partial"].mpjpe_per_joint_mm[KINECT_V2.index("HandTipLeft")])
    plot_error_per_joint(rows, tmp_path / "e.png")
    assert read_png(tmp_path / "e.png").shape == PNG_SHAPE


def test_threads_draw_the_same_figures_as_one_thread(case, tmp_path):
    truth, estimates, rows = case
    plot_error_per_joint(rows, tmp_path / "serial_e.png")
    plot_trajectory(truth, estimates, "HandRight", tmp_path / "serial_t.png")
    with ThreadPoolExecutor(max_workers=4) as pool:
        jobs = [pool.submit(plot_error_per_joint, rows, tmp_path / f"e{k}.png") for k in range(2)]
        jobs += [pool.submit(plot_trajectory, truth, estimates, "HandRight",
                             tmp_path / f"t{k}.png") for k in range(2)]
        for job in jobs:
            job.result()
    for kind in "et":
        serial = (tmp_path / f"serial_{kind}.png").read_bytes()
        for k in range(2):
            assert (tmp_path / f"{kind}{k}.png").read_bytes() == serial


# --------------------------------------------------------------------------------------
# Errors


def test_unknown_joint_names_the_valid_ones(case, tmp_path):
    truth, estimates, rows = case
    with pytest.raises(InputError, match=r"unknown joint name 'Tail'.*HandRight.*ThumbRight"):
        plot_trajectory(truth, estimates, "Tail", tmp_path / "t.png")
    with pytest.raises(InputError, match=r"unknown joint name 'Tail'.*SpineBase"):
        write_report(tmp_path / "report", truth, estimates, rows, joint="Tail")
    # checked before anything is written
    assert not (tmp_path / "report").exists()
    assert not (tmp_path / "t.png").exists()


def test_person_out_of_range(case, tmp_path):
    truth, estimates, _ = case
    with pytest.raises(InputError, match=r"person 1 .*expected 0\.\.0.*ids 3"):
        plot_trajectory(truth, estimates, "HandRight", tmp_path / "t.png", person=1)


def test_no_rows(tmp_path):
    with pytest.raises(InputError, match="no evaluations"):
        plot_error_per_joint({}, tmp_path / "e.png")


def test_rows_of_different_skeletons(case, tmp_path):
    truth, _, rows = case
    mapping = joint_mapping(KINECT_V2, KINECT_V1)
    v1_truth = PoseSequence(truth.timestamps, truth.positions[..., mapping.source_index, :],
                            truth.person_ids, KINECT_V1)
    rows = {**rows, "v1": evaluate(v1_truth, v1_truth)}
    with pytest.raises(InputError, match="'v1' was evaluated on other joints"):
        plot_error_per_joint(rows, tmp_path / "e.png")


# --------------------------------------------------------------------------------------
# Helpers


@pytest.mark.parametrize(("name", "readable"), [
    ("HandTipRight", "Hand tip right"),
    ("SpineBase", "Spine base"),
    ("SPINE_NAVEL", "Spine navel"),
    ("Head", "Head"),
])
def test_readable_joint_names(name, readable):
    assert readable_joint_name(name) == readable


def test_short_gaps_are_bridged_and_long_ones_broken():
    times = np.arange(10) / RATE
    values = np.zeros((10, 3))
    values[1::2] = np.nan  # every other frame: a 15 Hz estimate on 30 Hz truth frames
    t, v = _bridge_gaps(times, values, max_gap=3.5 / RATE)
    assert np.isfinite(t).all() and t.size == 5  # one unbroken line through the points
    values = np.zeros((10, 3))
    values[3:8] = np.nan  # a dropout of five frames
    t, v = _bridge_gaps(times, values, max_gap=3.5 / RATE)
    assert np.isnan(t).sum() == 1 and np.isnan(v[np.isnan(t)]).all()


# --------------------------------------------------------------------------------------
# Lazy import


def test_matplotlib_is_imported_only_when_a_figure_is_drawn(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        import skelfuse.commands.main
        import skelfuse.evaluation.figures as figures
        from skelfuse.model.recording import PoseSequence
        from skelfuse.model.skeletons import KINECT_V2
        assert "matplotlib" not in sys.modules, "imported at module import"
        truth = PoseSequence(np.arange(3) / 30.0, np.zeros((3, 1, 25, 3)), np.array([0]),
                             KINECT_V2)
        figures.plot_trajectory(truth, {{}}, "HandRight", {str(tmp_path / "t.png")!r})
        assert "matplotlib" in sys.modules, "a figure was drawn without matplotlib?"
        assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
