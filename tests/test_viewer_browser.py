"""The viewer in a real browser (Debian's chromium driven by Playwright, software WebGL):
the page loads from 127.0.0.1 alone and shows the skeletons; a slider moved in the page
retunes the fusion; a camera's toggle hides it; play, pause, step and scrub move the frame;
the screenshot button writes a PNG; and ``skelfuse live --viewer`` shows a running hub and
retunes it.

Software WebGL draws 5-20 frames a second here, so every check is on state (the viewer's
values, the scene's nodes, pixels of a screenshot), with generous timeouts, never on speed.
"""

from __future__ import annotations

import io
import shutil

import numpy as np
import pytest

import waiting

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
playwright = pytest.importorskip("playwright.sync_api",
                                 reason="playwright is not installed (the test extra)")

#: Chromium's flags: no traffic of its own (updates, field trials, first-run pages).
BROWSER_FLAGS = ["--disable-background-networking", "--disable-component-update",
                 "--no-first-run", "--no-default-browser-check"]
VIEWPORT = {"width": 640, "height": 360}
TIMEOUT = 30.0


def wait_for(condition, what: str, timeout: float = TIMEOUT):
    return waiting.wait_for(condition, what, timeout, every=0.05)


def _chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:  # scripts/test installs it; without it these tests cannot be judged
        pytest.fail("chromium is not installed: apt-get install -y chromium (scripts/test "
                    "does this when it runs as root)")
    return path


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as driver:
        launched = driver.chromium.launch(executable_path=_chromium(), args=BROWSER_FLAGS)
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A simulated four-camera rig (around-4, one person) with its calibration and truth."""
    from skelfuse.io.native import write_native
    from skelfuse.sim.simulate import simulate

    path = tmp_path_factory.mktemp("view") / "rig.skf"
    write_native(simulate("cmu_131_01", "around-4", seed=0).recording, path)
    return path


@pytest.fixture(scope="module")
def viewer(recording, tmp_path_factory):
    """``skelfuse view``'s viewer in this process (its state can be read), on any port."""
    from skelfuse.fusion.config import FusionConfig
    from skelfuse.io.source import open_recording
    from skelfuse.viewer.app import PlaybackViewer, start_server
    from skelfuse.viewer.playback import Player

    source = open_recording([recording])
    player = Player(source, source.calibration, FusionConfig(), truth=source.truth)
    shown = PlaybackViewer(start_server(0), player,
                           screenshots=str(tmp_path_factory.mktemp("shots")))
    yield shown
    shown.stop()


@pytest.fixture(scope="module")
def page(browser, viewer):
    """One page on the viewer, every request it made kept (``page.requests``)."""
    tab = browser.new_page(viewport=VIEWPORT)
    tab.requests = []
    tab.on("request", lambda request: tab.requests.append(request.url))
    tab.goto(viewer.url)
    wait_for(lambda: viewer.server.get_clients() and viewer.drawn > 0, "a client and a frame")
    tab.wait_for_selector("text=Status", timeout=TIMEOUT * 1000)
    dismiss_notices(tab)
    yield tab
    tab.close()


def dismiss_notices(page) -> None:
    """Close the browser's notices over the 3D view ("Software WebGL rendering detected")."""
    page.wait_for_timeout(500)
    for button in page.locator("[class*='Notification-closeButton']").all():
        button.click()


def control(page, label: str):
    """The input a viser label names (its ``for`` attribute), scrolled into view."""
    target = page.locator(f'label:text-is("{label}")')
    target.wait_for(timeout=TIMEOUT * 1000)
    found = page.locator(f'[id="{target.get_attribute("for")}"]')
    found.scroll_into_view_if_needed(timeout=TIMEOUT * 1000)
    return found


def pixels(page) -> np.ndarray:
    """The page as an ``(H, W, 3)`` uint8 array."""
    import matplotlib.image

    return (matplotlib.image.imread(io.BytesIO(page.screenshot()), format="png")[..., :3]
            * 255).round().astype(np.uint8)


def near(image: np.ndarray, colour, tolerance: int = 40) -> int:
    """How many pixels are within ``tolerance`` of ``colour`` on every channel."""
    return int((np.abs(image.astype(int) - np.array(colour)) <= tolerance).all(axis=-1).sum())


def scene_part(page, viewer) -> np.ndarray:
    """The 3D view's pixels (left of the panel), looking at the person from the front."""
    viewer.look_from("front")
    page.wait_for_timeout(2500)  # a few software-rendered frames
    image = pixels(page)
    return image[:, : int(0.45 * image.shape[1])]


def test_the_page_loads_from_loopback_alone_and_shows_the_skeletons(page, viewer):
    from skelfuse.viewer.scene import SIDE_COLOURS

    hosts = {url.split("/")[2] for url in page.requests if "://" in url}
    assert hosts == {viewer.url.split("/")[2]}, f"requests off the viewer: {hosts}"
    assert viewer.url.startswith("http://127.0.0.1:")
    image = scene_part(page, viewer)
    # the fused person: left red and right blue joints and bones, hundreds of pixels each
    assert near(image, SIDE_COLOURS["left"]) > 50
    assert near(image, SIDE_COLOURS["right"]) > 50
    drawn = viewer.scene.drawn
    assert drawn is not None and len(drawn.fused_ids) == 1 and len(drawn.cameras) == 4


def test_a_slider_moved_in_the_page_retunes_the_fusion_and_its_output(page, viewer):
    viewer.seek(40)
    wait_for(lambda: viewer.index == 40, "frame 40 drawn")
    player = viewer.player
    later = len(player) - 1
    before = player.frame(later).fused.copy()  # fused to the end with the defaults
    early = player.frame(20).fused.copy()
    slider = control(page, "Process noise ×")
    box = slider.bounding_box()
    page.mouse.click(box["x"] + 0.9 * box["width"], box["y"] + box["height"] / 2)
    noise = wait_for(lambda: viewer.config.filter.process_noise > 5
                     and viewer.config.filter.process_noise, "the process noise raised")
    assert player.config.filter.process_noise == noise
    after = player.frame(later).fused
    # from frame 40 on the fusion follows the new noise: a later frame moved
    assert np.nanmax(np.abs(after - before)) > 1e-3
    # and the frames before the change are as they were
    np.testing.assert_array_equal(player.frame(20).fused, early)


def test_the_camera_toggle_hides_that_camera(page, viewer):
    from skelfuse.viewer.scene import CAMERA_COLOURS

    colour = CAMERA_COLOURS[viewer.scene.order.index("cam1")]
    shown = near(scene_part(page, viewer), colour, 25)
    assert shown > 20, "cam1's skeleton should be on screen first"
    control(page, "show cam1").click()
    wait_for(lambda: not viewer.scene.visible["cam1"], "cam1 hidden")
    drawn = viewer.scene.camera_joints  # the joints each camera has in the scene now
    assert "cam1" not in drawn and len(drawn) == 3 and min(drawn.values()) > 0
    hidden = near(scene_part(page, viewer), colour, 25)
    assert hidden < shown / 4
    control(page, "show cam1").click()
    wait_for(lambda: viewer.scene.visible["cam1"], "cam1 shown again")


def test_play_pause_step_and_scrub_move_the_frame(page, viewer):
    viewer.seek(10)
    wait_for(lambda: viewer.index == 10, "frame 10")
    page.get_by_role("button", name="Play / pause (space)").click()
    wait_for(lambda: viewer.index > 20, "playing moves the frame")
    page.get_by_role("button", name="Play / pause (space)").click()
    wait_for(lambda: not viewer.playing, "paused")
    page.wait_for_timeout(500)
    held = viewer.index
    page.wait_for_timeout(1000)
    assert viewer.index == held  # paused: the frame stays
    page.get_by_role("button", name="+1 frame").click()
    wait_for(lambda: viewer.index == held + 1, "+1 frame")
    page.get_by_role("button", name="−1 frame").click()
    wait_for(lambda: viewer.index == held, "-1 frame")
    page.locator("body").click(position={"x": 100, "y": 300})  # focus off the panel
    page.keyboard.press("ArrowRight")
    wait_for(lambda: viewer.index == held + 1, "the → key")
    page.keyboard.press("Space")
    wait_for(lambda: viewer.playing, "space plays")
    page.keyboard.press("Space")
    wait_for(lambda: not viewer.playing, "space pauses")
    scrub = control(page, "Frame")
    box = scrub.bounding_box()
    page.mouse.click(box["x"] + 0.75 * box["width"], box["y"] + box["height"] / 2)
    target = 0.75 * (len(viewer.player) - 1)
    wait_for(lambda: abs(viewer.index - target) < 0.1 * len(viewer.player), "scrubbed")


def test_the_screenshot_button_writes_a_png(page, viewer, tmp_path):
    from pathlib import Path

    folder = Path(viewer.screenshots)
    before = set(folder.glob("*.png"))
    page.get_by_role("button", name="Screenshot (PNG)").click()
    written = wait_for(lambda: set(folder.glob("*.png")) - before, "a PNG written")
    (path,) = written
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000
    import matplotlib.image

    image = matplotlib.image.imread(path)
    assert image.shape[0] > 100 and image.shape[1] > 100
    assert (image[..., :3] < 0.9).any()  # not blank: the grid and skeletons are there


def test_live_viewer_shows_the_running_hub_and_retunes_it(browser, tmp_path):
    """``skelfuse live --viewer``: the page shows the fused person of a live session; a
    rule chosen in the page reaches the running fusion (its event, with no restart), and the
    session's recording replays to exactly what was published, the change included."""
    pytest.importorskip("pylsl", reason="the live extra (pylsl) is not installed")
    from live_processes import Command, write_rig
    from skelfuse.live.replay import replay
    from skelfuse.sim.simulate import simulate
    from skelfuse.viewer.scene import SIDE_COLOURS

    skf = write_rig(simulate("cmu_131_01", "front-3", seed=0).recording, tmp_path)
    node = Command("node", skf, "--loop")
    hub = Command("live", "--calibration", tmp_path / "calibration.json", "--duration", "45",
                  "--status-json", "--viewer", "--record", tmp_path / "session.skf")
    try:
        url = hub.wait_for(lambda: next((text.split()[1] for _, text in list(hub.lines)
                                         if text.startswith("viewer: ")), None), 90,
                           "the viewer's address")
        assert url.startswith("http://127.0.0.1:")
        hub.wait_for(lambda: hub.events("fusing"), 30, "fusing")
        tab = browser.new_page(viewport=VIEWPORT)
        tab.goto(url)
        tab.get_by_role("button", name="front").click(timeout=TIMEOUT * 1000)
        dismiss_notices(tab)

        def person_drawn():
            tab.get_by_role("button", name="front").click()
            tab.wait_for_timeout(1500)
            image = pixels(tab)[:, :280]
            return (near(image, SIDE_COLOURS["left"]) > 50
                    and near(image, SIDE_COLOURS["right"]) > 50)

        wait_for(person_drawn, "the fused person on the page", 40)
        control(tab, "Rule").click()
        tab.get_by_role("option", name="average", exact=True).click()
        retuned = hub.wait_for(lambda: hub.events("retuned"), 20, "the hub retuned")
        assert len(hub.events("fusing")) == 1  # the running fusion, not a new one
        tab.close()
    finally:
        hub.stop()
        node.stop()
    assert hub.process.returncode == 0, hub.stderr()
    from skelfuse.io.live_file import read_live

    data = read_live(tmp_path / "session.skf")
    assert [tick for tick, _ in data.retunes] == [retuned[0]["tick"]]
    assert 'rule = "average"' in data.retunes[0][1]
    published = data.fused_frames()
    again = list(replay(data))
    assert len(again) == len(published) > 100
    for live, replayed in zip(published, again, strict=True):
        np.testing.assert_array_equal(live.positions, replayed.positions)
