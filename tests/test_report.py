"""``skelfuse report``: one self-contained HTML page, opened in a real headless browser.

The page must open from the file alone: every figure drawn, no request for anything but the
file itself (figures are embedded ``data:`` images, the style is in the page).
"""

from __future__ import annotations

import re
import shutil

import pytest

from conftest import shared
from skelfuse.commands.main import main

playwright = pytest.importorskip("playwright.sync_api",
                                 reason="playwright is not installed (the test extra)")

BROWSER_FLAGS = ["--disable-background-networking", "--disable-component-update",
                 "--no-first-run", "--no-default-browser-check"]
#: Every figure of the report; those that need ground truth.
FIGURES = ("error-per-joint", "trajectory", "labels", "cameras", "rules", "particles", "bones")
NEED_TRUTH = {"error-per-joint", "rules", "particles"}


@pytest.fixture(scope="module")
def browser():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:  # scripts/test installs it; without it the page cannot be judged
        pytest.fail("chromium is not installed: apt-get install -y chromium")
    with playwright.sync_playwright() as driver:
        launched = driver.chromium.launch(executable_path=path, args=BROWSER_FLAGS)
        yield launched
        launched.close()


def _open(browser, path):
    """The page's figures as the browser shows them, and every request it made."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    requests = []
    page.on("request", lambda request: requests.append(request.url))
    page.goto(path.as_uri())
    page.wait_for_load_state("load")
    figures = page.evaluate("""() => Array.from(document.querySelectorAll('figure')).map(f => ({
        id: f.id, img: f.querySelector('img') !== null,
        drawn: Array.from(f.querySelectorAll('img')).every(i => i.complete && i.naturalWidth > 600),
        text: f.innerText}))""")
    page.close()
    return {f["id"]: f for f in figures}, requests


def test_a_report_with_ground_truth_has_every_figure_and_asks_for_nothing(browser, tmp_path):
    simulated = tmp_path / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "thesis-facing",
                 "-o", str(simulated)]) == 0
    out = tmp_path / "report.html"
    assert main(["report", str(simulated / "recording.skf"), "--truth",
                 str(simulated / "recording.skf"), "--joint", "WristLeft", "-o", str(out)]) == 0
    figures, requests = _open(browser, out)
    assert list(figures) == list(FIGURES)
    for key, figure in figures.items():
        assert figure["img"] and figure["drawn"], key
    assert "WristLeft" in figures["trajectory"]["text"]
    assert requests == [out.as_uri()]  # nothing but the file itself


def test_without_ground_truth_the_figures_that_need_none_are_drawn(browser, tmp_path):
    """On the real Azure Kinect pair (no truth): the trajectory, labels, cameras and bones are
    drawn; the three that need truth say so in their place."""
    data = shared("azure_kinect_dual")
    out = tmp_path / "azure.html"
    assert main(["report", f"master={data / '01_master' / 'positions_3d.csv'}",
                 f"sub={data / '01_sub' / 'positions_3d.csv'}", "-o", str(out)]) == 0
    figures, requests = _open(browser, out)
    assert list(figures) == list(FIGURES)
    for key, figure in figures.items():
        if key in NEED_TRUTH:
            assert not figure["img"] and "Needs ground truth" in figure["text"], key
        else:
            assert figure["img"] and figure["drawn"], key
    assert requests == [out.as_uri()]


def test_with_two_people_the_figures_are_of_the_person_asked_for(tmp_path, capsys):
    """Two people on the rig: each fused person has their own figures, drawn against their
    own truth; an id the fusion lacks is one line and exit status 2."""
    from skelfuse.io.native import write_native
    from skelfuse.sim.simulate import simulate

    path = tmp_path / "two.skf"
    write_native(simulate("cmu_131_01", "thesis-90", "kinect2", 5, people=2).recording, path)
    pages = {}
    for person in (0, 1):
        out = tmp_path / f"p{person}.html"
        assert main(["report", str(path), "--person", str(person), "-o", str(out)]) == 0
        pages[person] = out.read_text()
        assert f"figures of person {person}" in pages[person]
    # another person, other figures
    figure = [page.split('id="trajectory"')[1][:5000] for page in pages.values()]
    assert figure[0] != figure[1]
    capsys.readouterr()
    assert main(["report", str(path), "--person", "7", "-o", str(tmp_path / "x.html")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "no fused person 7" in error[0]


def test_a_fused_file_is_reported_as_it_is(tmp_path, capsys):
    """--fused takes a fusion already made; a bad joint name or output name is one line and
    exit status 2, before any work, and nothing is written."""
    simulated = tmp_path / "sim"
    assert main(["simulate", "--motion", "cmu_131_01", "--rig", "front-3",
                 "-o", str(simulated)]) == 0
    fused = tmp_path / "fused.csv"
    assert main(["fuse", str(simulated / "recording.skf"), "-o", str(fused)]) == 0
    out = tmp_path / "r.html"
    assert main(["report", str(simulated / "recording.skf"), "--fused", str(fused),
                 "-o", str(out)]) == 0
    assert out.stat().st_size > 100_000
    capsys.readouterr()
    assert main(["report", str(simulated / "recording.skf"), "--joint", "Tail",
                 "-o", str(tmp_path / "bad.html")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "Tail" in error[0]
    assert main(["report", str(simulated / "recording.skf"), "-o", str(tmp_path / "r.txt")]) == 2
    assert main(["report", str(simulated / "recording.skf"), "--seconds", "0",
                 "-o", str(tmp_path / "bad.html")]) == 2
    # the first seconds of a longer recording, the given fusion cut to them
    short = tmp_path / "short.html"
    assert main(["report", str(simulated / "recording.skf"), "--fused", str(fused),
                 "--seconds", "3", "-o", str(short)]) == 0
    ticks = int(re.search(r"(\d+) ticks", short.read_text()).group(1))
    assert 85 <= ticks <= 100  # 3 s at 30 Hz (the cameras' clocks a few frames apart)
    assert not (tmp_path / "bad.html").exists() and not (tmp_path / "r.txt").exists()
