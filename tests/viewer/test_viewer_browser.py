"""The viewer in a real browser: Debian's chromium driven by Playwright, WebGL on
SwiftShader. The avatar is drawn where the projected pose says, a kick moves the ball on
screen, the page reconnects to a restarted server, thumbnails toggle, the token works
through the page."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("aiohttp")

from blobmocap.conventions import JOINTS  # noqa: E402
from blobmocap.viewer.server import ViewerServer, hello_message  # noqa: E402
from viewer_helpers import (  # noqa: E402
    BALL_REST,
    FramePump,
    screenshot_rgb,
    standing_joints,
    synthetic_frame,
    wait_drawn,
    wait_for,
)


@pytest.fixture
def live_server(rig4):
    srv = ViewerServer(port=0, scene_info=hello_message(rig4, 0.11, 3.0)).start()
    yield srv
    srv.stop()


def _pixel(img: np.ndarray, xy) -> np.ndarray:
    """The median colour of the 3x3 pixels around page point ``xy`` (CSS px = image px)."""
    x, y = int(round(xy[0])), int(round(xy[1]))
    assert 1 <= x < img.shape[1] - 1 and 1 <= y < img.shape[0] - 1, (xy, img.shape)
    return np.median(img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3), axis=0)


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(float) - np.asarray(b, float)).max())


def _publish_and_draw(page, server, message: dict) -> None:
    server.publish(message)
    wait_drawn(page, message["frame"])


def test_the_avatar_is_drawn_where_the_projected_pose_says(live_server, rig4, browser_page, artifacts_dir) -> None:
    joints = standing_joints()
    names = rig4.names
    with FramePump(live_server, lambda i: synthetic_frame(i, joints, cameras=names)) as pump:
        page = browser_page(live_server.url)
        wait_for(page, "window.blobmocap.frames > 10 && window.blobmocap.state === 'live'")
        last = pump.stop()
    assert page.evaluate("window.blobmocap.webgl") is True
    assert page.locator("#state").inner_text() == "live"
    hello = page.evaluate("window.blobmocap.hello")
    assert [c["name"] for c in hello["cameras"]] == list(names)

    shown = synthetic_frame(last + 1, joints, cameras=names)
    _publish_and_draw(page, live_server, shown)
    assert page.evaluate("window.blobmocap.lastFrame.frame") == last + 1
    with_avatar = screenshot_rgb(page, artifacts_dir / "viewer_avatar.png")
    _publish_and_draw(page, live_server, synthetic_frame(last + 2, None, cameras=names))
    without = screenshot_rgb(page, artifacts_dir / "viewer_no_avatar.png")

    background = np.array(page.evaluate("window.blobmocap.background"))
    height, width = with_avatar.shape[:2]
    corner = (width - 4, 4)  # sky, far from the avatar, the HUD and the frusta
    for img in (with_avatar, without):
        assert _diff(_pixel(img, corner), background) <= 3, _pixel(img, corner)

    project = lambda xyz: page.evaluate("([x, y, z]) => window.blobmocap.project(x, y, z)", list(map(float, xyz)))
    J = {name: joints[j] for j, name in enumerate(JOINTS)}
    torso = (J["pelvis"] + J["neck"]) / 2
    points = {"head": J["head"], "torso": torso, "left_knee": J["left_knee"], "right_knee": J["right_knee"]}
    for name, xyz in points.items():
        xy = project(xyz)
        drawn, empty = _pixel(with_avatar, xy), _pixel(without, xy)
        assert _diff(drawn, empty) > 30, (name, xy, drawn, empty)
    head, shirt = _pixel(with_avatar, project(J["head"])), _pixel(with_avatar, project(torso))
    assert head[0] > head[2] + 20, head      # skin: red over blue
    assert shirt[2] > shirt[0] + 20, shirt   # shirt: blue over red
    # Away from the body (1.2 m to its side, at hip height) nothing changed.
    beside = project(torso + np.array([0.0, 1.2, 0.0]))
    assert _diff(_pixel(with_avatar, beside), _pixel(without, beside)) <= 3
    # The avatar's screen box is where the projected joints are.
    changed = np.abs(with_avatar.astype(int) - without.astype(int)).max(axis=2) > 30
    hud = page.evaluate("(() => { const r = document.getElementById('hud').getBoundingClientRect();"
                        " return [r.left, r.top, r.right, r.bottom]; })()")
    changed[: int(hud[3]) + 2, : int(hud[2]) + 2] = False  # the HUD's numbers changed too
    ys, xs = np.nonzero(changed)
    assert len(xs) > 500  # the avatar covers thousands of pixels
    pts = np.array([project(p) for p in joints])
    assert xs.min() >= pts[:, 0].min() - 40 and xs.max() <= pts[:, 0].max() + 40
    assert ys.min() >= pts[:, 1].min() - 40 and ys.max() <= pts[:, 1].max() + 40
    assert page.console_errors == []


def test_a_kick_moves_the_ball_on_screen(live_server, rig4, browser_page, artifacts_dir) -> None:
    joints = standing_joints()
    page = browser_page(live_server.url)
    at_rest = synthetic_frame(1, joints, BALL_REST)
    _publish_and_draw(page, live_server, at_rest)
    project = lambda xyz: np.array(page.evaluate("([x, y, z]) => window.blobmocap.project(x, y, z)", list(map(float, xyz))))
    p0 = project(BALL_REST)
    before = screenshot_rgb(page, artifacts_dir / "viewer_ball_before.png")
    assert _pixel(before, p0).min() > 150, _pixel(before, p0)  # the white ball

    # A scripted kick: the right foot touches the ball, which rolls away at 3 m/s.
    v = np.array([3.0, 1.2, 0.0])
    frames = []
    for k in range(15):
        xyz = np.array(BALL_REST) + v * (k / 30.0)
        frames.append(synthetic_frame(2 + k, joints, tuple(xyz), hit="right_foot" if k == 0 else None,
                                      ball_vel=tuple(v)))
    for msg in frames:
        live_server.publish(msg)
        time.sleep(1 / 30)
    wait_drawn(page, frames[-1]["frame"])
    # The hit flash is over once the ball has rolled on (0.3 s).
    page.wait_for_timeout(400)
    after = screenshot_rgb(page, artifacts_dir / "viewer_ball_after.png")
    end = frames[-1]["ball"]
    assert page.evaluate("window.blobmocap.lastFrame.ball") == end
    p1 = project(end)
    assert np.linalg.norm(p1 - p0) > 30, (p0, p1)
    assert _pixel(after, p1).min() > 150, _pixel(after, p1)       # the ball is drawn where it went
    assert _diff(_pixel(after, p0), _pixel(before, p0)) > 60      # and is gone from where it was


def test_the_page_reconnects_when_the_server_restarts(rig4, browser_page) -> None:
    srv = ViewerServer(port=0, scene_info=hello_message(rig4)).start()
    port = srv.port
    joints = standing_joints()
    try:
        with FramePump(srv, lambda i: synthetic_frame(i, joints)):
            page = browser_page(srv.url)
            wait_for(page, "window.blobmocap.frames > 3")
            srv.stop()
            wait_for(page, "window.blobmocap.state === 'reconnecting'", 10)
            assert page.locator("#state").inner_text() == "reconnecting"
            frames = page.evaluate("window.blobmocap.frames")
            time.sleep(0.5)
        srv = ViewerServer(port=port, scene_info=hello_message(rig4)).start()
        t0 = time.monotonic()
        with FramePump(srv, lambda i: synthetic_frame(1000 + i, joints)):
            wait_for(page, "window.blobmocap.state === 'live'", 15)
            wait_for(page, f"window.blobmocap.frames > {frames + 3}", 10)
        assert time.monotonic() - t0 < 10
        assert page.locator("#state").inner_text() == "live"
        assert page.evaluate("window.blobmocap.lastFrame.frame") >= 1000
    finally:
        srv.stop()


def test_thumbnails_toggle_with_blob_crosses_and_jpegs(live_server, rig4, browser_page, artifacts_dir) -> None:
    import cv2

    page = browser_page(live_server.url)
    assert page.locator("#thumbs").is_hidden()
    page.click("#toggle-thumbs")
    assert page.evaluate("window.blobmocap.thumbnails") is True
    jpeg = np.zeros((480, 640, 3), np.uint8)
    jpeg[:, :] = (0, 0, 200)  # BGR: red
    ok, data = cv2.imencode(".jpg", jpeg)
    assert ok
    live_server.publish_thumbnail("cam_0", data.tobytes())
    time.sleep(0.3)
    msg = synthetic_frame(5, standing_joints(), cameras=rig4.names)
    _publish_and_draw(page, live_server, msg)
    assert page.locator("#thumbs").is_visible()
    assert page.locator("#thumbs canvas").count() == len(rig4)
    # cam_0's picture is the red JPEG, with the torso's cross at (100, 200) px -> (25, 50).
    wait_for(page, "(() => { const c = document.querySelector('#thumbs canvas');"
                   " const d = c.getContext('2d').getImageData(150, 100, 1, 1).data; return d[0] > 150 && d[2] < 60; })()")
    cross = page.evaluate("(() => { const c = document.querySelector('#thumbs canvas');"
                          " return Array.from(c.getContext('2d').getImageData(25, 50, 1, 1).data); })()")
    assert cross[2] > 150, cross  # the torso's blue cross
    page.screenshot(path=str(artifacts_dir / "viewer_thumbnails.png"))
    page.keyboard.press("t")
    assert page.locator("#thumbs").is_hidden()


def test_the_page_works_with_a_token_and_not_without(browser, browser_page) -> None:
    with ViewerServer(port=0, token="page-token-123") as srv:
        srv.publish(synthetic_frame(1, standing_joints()))
        page = browser_page(srv.url)
        wait_for(page, "window.blobmocap.frames >= 1")
        assert page.console_errors == []
        # The page's own context holds the cookie for its files...
        ok = page.request.get(f"http://127.0.0.1:{srv.port}/app.js")
        assert ok.status == 200
        # ...a fresh context (no cookie, no token) gets 403 and nothing else.
        fresh = browser.new_context()
        try:
            for path in ("/", "/app.js", "/?token=wrong"):
                refused = fresh.request.get(f"http://127.0.0.1:{srv.port}{path}")
                assert (refused.status, refused.body()) == (403, b""), path
        finally:
            fresh.close()
