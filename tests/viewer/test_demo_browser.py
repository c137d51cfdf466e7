"""The live demo end to end (issue 13, deliverable 6): ``blobmocap demo --headless`` on
loopback, its page in a real browser (Debian's chromium through Playwright, WebGL on
SwiftShader) and a raw WebSocket client beside it.

The demo renders the CMU 11_01 kick into a fresh folder, waits for a viewer, runs the clip
live at 30 fps and exits. The test checks the messages (a hello, then frames with
``t_us``, every joint and the ball), that the avatar is drawn where the projected pose
says, that the kick (the ball placed where the right foot will meet it) moves the ball in
the messages and on screen, and that the demo ends cleanly, printing the ball's touches
and the accuracy.

Chromium runs at a low CPU priority here (``BROWSER_NICE``): it only watches, and at normal
priority its software WebGL takes enough of a small machine's CPUs that the paced live run
drops frame-sets, loses the fast kicking foot and misses the ball. Where a run missed the
ball while frame-sets were dropped (the machine did not keep up, other work on it), the
capture runs again, up to ``MAX_RUNS`` in all (the session is rendered once); a miss in a
run that kept up fails at once. ``$BLOBMOCAP_DEMO_OUT`` names a session folder to render
into once and reuse across test runs (default: a fresh one)."""

from __future__ import annotations

import asyncio
import base64
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("aiohttp")

from blobmocap.conventions import JOINTS  # noqa: E402
from viewer_helpers import CHROMIUM_ARGS, VIEWPORT, chromium_path, screenshot_rgb, wait_for  # noqa: E402

pytestmark = pytest.mark.slow

#: Render (first run: 20-60 s on a loaded machine) and kernel start before the port listens.
LISTEN_TIMEOUT_S = 180.0
#: From the page's connection to 20 frames drawn (the workers start, numba's cache loads).
FRAMES_TIMEOUT_S = 120.0
#: From the end of the clip to the demo's exit (outputs closed, accuracy computed).
EXIT_TIMEOUT_S = 60.0


#: chromium's CPU priority (nice). The browser only watches: on a machine with few cores
#: SwiftShader's rendering at normal priority starves the demo's live pipeline, which then
#: drops frame-sets and can lose the kicking foot (no hit).
BROWSER_NICE = 15


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory):
    """conftest's browser, but chromium started through ``nice -n BROWSER_NICE``."""
    import shutil

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[test]')")
    path = chromium_path()
    if path is None:
        _missing("chromium not found (apt-get install -y chromium; `make test` does it)")
    nice = shutil.which("nice")
    if nice is not None:
        wrapper = tmp_path_factory.mktemp("chromium-nice") / "chromium"
        wrapper.write_text(f'#!/bin/sh\nexec "{nice}" -n {BROWSER_NICE} "{path}" "$@"\n')
        wrapper.chmod(0o755)
        path = str(wrapper)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True, args=list(CHROMIUM_ARGS), timeout=60_000)
        try:
            yield browser
        finally:
            browser.close()


def _missing(reason: str) -> None:
    if os.environ.get("BLOBMOCAP_REQUIRE_BROWSER") == "1":
        pytest.fail(reason)
    pytest.skip(reason)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def _tail(path: Path, n: int = 3000) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return text[-n:]


class WsRecorder:
    """A raw WebSocket client of ``/ws`` in a thread of its own (its own asyncio loop):
    keeps every text message, parsed, until the server closes the socket or ``stop()``."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.messages: list[dict] = []
        self.binary = 0
        self.error: BaseException | None = None
        self.connected = threading.Event()
        self.closed = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ws-recorder", daemon=True)

    def start(self) -> "WsRecorder":
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc
        finally:
            self.closed.set()

    async def _main(self) -> None:
        import aiohttp

        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(self.url, heartbeat=None, max_msg_size=0) as ws:
                self.connected.set()
                while not self._stop.is_set():
                    try:
                        msg = await ws.receive(timeout=0.5)
                    except asyncio.TimeoutError:
                        continue
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        self.messages.append(json.loads(msg.data))
                    elif msg.type == aiohttp.WSMsgType.BINARY:
                        self.binary += 1
                    elif msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED,
                                      aiohttp.WSMsgType.CLOSING, aiohttp.WSMsgType.ERROR):
                        return

    def frames(self) -> list[dict]:
        return [m for m in list(self.messages) if m.get("type") == "frame"]


def _stop_demo(proc: subprocess.Popen) -> None:
    """End the demo this test started (and its camera workers: its own process group)."""
    if proc.poll() is not None:
        return
    for sig, wait_s in ((signal.SIGINT, 15.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


# What one evaluate reads from the page, all at once (no animation frame runs in between,
# so the canvas shows exactly ``frame``): the drawn frame's joints and ball, their
# projections, and the WebGL canvas (preserveDrawingBuffer) as a PNG. null while the
# newest message received is not the one drawn yet.
_SNAPSHOT_JS = """(names) => {
  const b = window.blobmocap;
  const m = b.lastFrame;
  if (!m || b.drawnFrame !== m.frame) return null;
  const proj = {};
  for (const n of names) { const j = m.joints[n]; proj[n] = j ? b.project(j[0], j[1], j[2]) : null; }
  const canvas = document.querySelector('#view canvas');
  return { frame: m.frame, joints: m.joints, ball: m.ball, hit: m.hit, proj,
           ball_px: m.ball ? b.project(m.ball[0], m.ball[1], m.ball[2]) : null,
           png: canvas.toDataURL('image/png'), rect: (() => { const r = canvas.getBoundingClientRect();
             return [r.left, r.top, r.width, r.height]; })() };
}"""


def _snapshot(page, names=("head", "pelvis", "neck"), timeout_s: float = 10.0) -> dict:
    t_end = time.monotonic() + timeout_s
    while True:
        snap = page.evaluate(_SNAPSHOT_JS, list(names))
        if snap is not None:
            break
        if time.monotonic() > t_end:
            raise AssertionError("the page never showed its newest frame")
        page.wait_for_timeout(10)
    import cv2

    data = base64.b64decode(snap["png"].split(",", 1)[1])
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None
    snap["img"] = bgr[:, :, ::-1].copy()
    snap["png_bytes"] = data
    return snap


def _pixel(img: np.ndarray, xy) -> np.ndarray:
    """The median colour of the 3x3 pixels around canvas point ``xy``."""
    x, y = int(round(xy[0])), int(round(xy[1]))
    assert 1 <= x < img.shape[1] - 1 and 1 <= y < img.shape[0] - 1, (xy, img.shape)
    return np.median(img[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3), axis=0)


def _diff(a, b) -> float:
    return float(np.abs(np.asarray(a, float) - np.asarray(b, float)).max())


def _is_avatar_colour(rgb) -> bool:
    """Shirt, skin, trousers (saturated) or socks (bright): not the dark grey floor, grid or sky."""
    rgb = np.asarray(rgb, float)
    return bool(rgb.max() - rgb.min() > 30 or rgb.min() > 150)


def _one_run(demo_out: Path, run_dir: Path, browser_page, artifacts_dir: Path, tag: str) -> dict:
    """One demo run watched by the page and a raw client, every check made on the way.
    Returns what it saw; ``missed`` True where the ball was never touched, or touched but
    never sent 0.8 m in a run that dropped frame-sets (nothing else failed), for the caller
    to judge."""
    art = lambda name: artifacts_dir / f"demo{tag}_{name}"  # noqa: E731
    t_start = time.monotonic()
    port = _free_port()
    run_dir.mkdir(parents=True, exist_ok=True)
    out_log, err_log = run_dir / "demo.stdout", run_dir / "demo.stderr"
    cmd = [sys.executable, "-m", "blobmocap.cli", "demo", "--out", str(demo_out), "--headless",
           "--port", str(port), "--wait", "120", "--quiet"]
    with open(out_log, "wb") as fo, open(err_log, "wb") as fe:
        proc = subprocess.Popen(cmd, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, start_new_session=True)
    recorder = page = None
    try:
        # -- the server comes up after the render -------------------------------------
        t_end = time.monotonic() + LISTEN_TIMEOUT_S
        while not _listening(port):
            if proc.poll() is not None:
                pytest.fail(f"the demo exited ({proc.returncode}) before serving:\n{_tail(err_log)}\n{_tail(out_log)}")
            if time.monotonic() > t_end:
                pytest.fail(f"the demo did not listen on {port} in {LISTEN_TIMEOUT_S:g} s:\n{_tail(err_log)}")
            time.sleep(0.2)
        t_listen = time.monotonic()

        # A raw client of /ws and the page; the capture starts once a viewer is connected.
        recorder = WsRecorder(f"ws://127.0.0.1:{port}/ws").start()
        assert recorder.connected.wait(10), recorder.error
        page = browser_page(f"http://127.0.0.1:{port}/", timeout_s=30)
        assert page.response.status == 200
        assert "content-security-policy" in {k.lower() for k in page.response.headers}
        assert page.evaluate("() => window.blobmocap.webgl") is True

        # -- frames arrive; the avatar is drawn where the projected pose says ----------
        wait_for(page, "window.blobmocap.frames > 20 && window.blobmocap.state === 'live'", FRAMES_TIMEOUT_S)
        t_live = time.monotonic()
        assert page.locator("#state").inner_text() == "live"
        background = np.array(page.evaluate("() => window.blobmocap.background"), float)
        snap = None
        for _ in range(30):  # a frame where the head and the pelvis are both known
            snap = _snapshot(page)
            if snap["proj"]["head"] is not None and snap["proj"]["pelvis"] is not None:
                break
            page.wait_for_timeout(30)
        assert snap["proj"]["head"] is not None and snap["proj"]["pelvis"] is not None, snap["joints"]
        (art("live_canvas.png")).write_bytes(snap["png_bytes"])
        screenshot_rgb(page, art("live.png"))
        img = snap["img"]
        assert img.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"]), img.shape
        assert snap["rect"][:2] == [0, 0], snap["rect"]  # canvas px = page px
        corner = _pixel(img, (img.shape[1] - 4, 4))
        assert _diff(corner, background) <= 3, (corner, background)
        head, pelvis = _pixel(img, snap["proj"]["head"]), _pixel(img, snap["proj"]["pelvis"])
        for name, rgb in (("head", head), ("pelvis", pelvis)):
            assert _diff(rgb, background) > 30 and _diff(rgb, corner) > 30, (name, snap["proj"][name], rgb)
            assert _is_avatar_colour(rgb), (name, snap["proj"][name], rgb)
        assert head[0] > head[2] + 20, head  # skin: red over blue
        J = {n: np.array(v) for n, v in snap["joints"].items() if v is not None}
        if "neck" in J:
            torso = (J["pelvis"] + J["neck"]) / 2
            shirt = _pixel(img, page.evaluate("([x, y, z]) => window.blobmocap.project(x, y, z)",
                                              [float(v) for v in torso]))
            assert shirt[2] > shirt[0] + 20, shirt  # shirt: blue over red
        # The shirt's pixels (blue over green over red; opened with a 3x3 square, which
        # removes the floor axes' 2 px wide blue line) lie where the upper body's joints
        # project, and only there.
        upper = ("neck", "pelvis", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
                 "left_wrist", "right_wrist", "left_hip", "right_hip")
        pts = np.array([page.evaluate("([x, y, z]) => window.blobmocap.project(x, y, z)", [float(v) for v in J[n]])
                        for n in upper if n in J])
        rgb = img.astype(int)
        shirt_mask = ((rgb[..., 2] > rgb[..., 0] + 60) & (rgb[..., 1] > rgb[..., 0] + 20) & (rgb[..., 0] > 35))
        import cv2

        shirt_mask = cv2.morphologyEx(shirt_mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        _, _, stats, _ = cv2.connectedComponentsWithStats(shirt_mask, connectivity=8)
        blobs = [s_ for s_ in stats[1:] if s_[4] >= 20]
        assert sum(s_[4] for s_ in blobs) > 300, stats  # the shirt covers hundreds of pixels
        x0 = min(s_[0] for s_ in blobs)
        y0 = min(s_[1] for s_ in blobs)
        x1 = max(s_[0] + s_[2] - 1 for s_ in blobs)
        y1 = max(s_[1] + s_[3] - 1 for s_ in blobs)
        margin = 30
        assert pts[:, 0].min() - margin <= x0 and x1 <= pts[:, 0].max() + margin, ((x0, x1), pts[:, 0])
        assert pts[:, 1].min() - margin <= y0 and y1 <= pts[:, 1].max() + margin, ((y0, y1), pts[:, 1])

        # The ball, before the kick: at rest, drawn white where it projects.
        before = snap
        assert before["ball"] is not None and before["ball_px"] is not None
        assert _pixel(img, before["ball_px"]).min() > 150, (before["ball_px"], _pixel(img, before["ball_px"]))
        assert page.console_errors == [], page.console_errors

        # -- the kick on screen: once the ball has gone 0.8 m, it is drawn where it went ----
        rest_xyz = [float(v) for v in before["ball"]]

        # (or until the demo ends and the page stops being live: judged below, from the
        # messages and what the demo printed)
        outcome = page.wait_for_function("""(r) => { const b = window.blobmocap, m = b.lastFrame;
            if (m && m.ball && Math.hypot(m.ball[0] - r[0], m.ball[1] - r[1], m.ball[2] - r[2]) > 0.8) return "kicked";
            return b.state !== "live" ? "ended" : false; }""", arg=rest_xyz, timeout=60_000, polling=50).json_value()
        kicked = None
        if outcome == "kicked":
            kicked = _snapshot(page)
            art("kicked_canvas.png").write_bytes(kicked["png_bytes"])
            p0, p1 = np.array(before["ball_px"]), np.array(kicked["ball_px"])
            assert np.linalg.norm(p1 - p0) > 20, (p0, p1)
            # the ball (white, or the hit's yellow) is drawn where it went: on one of the
            # next few frames the page draws (on one frame it can be behind the avatar),
            # unless it leaves the picture or the run ends first
            looked, snap_k = [], kicked
            for _ in range(10):
                p = np.array(snap_k["ball_px"])
                if not (1 <= p[0] < VIEWPORT["width"] - 1 and 1 <= p[1] < VIEWPORT["height"] - 1):
                    break
                seen = _pixel(snap_k["img"], p)
                looked.append((snap_k["frame"], p.round().tolist(), seen.tolist()))
                if seen[0] > 150 and seen[1] > 150:
                    break
                from playwright.sync_api import TimeoutError as PlaywrightTimeoutError  # noqa: PLC0415

                try:
                    page.wait_for_function("(f) => window.blobmocap.drawnFrame > f || window.blobmocap.state !== 'live'",
                                           arg=snap_k["frame"], timeout=5_000, polling=10)
                except PlaywrightTimeoutError:
                    break
                if page.evaluate("() => window.blobmocap.state") != "live":
                    break
                snap_k = _snapshot(page)
            else:
                pytest.fail(f"the kicked ball is not drawn where it went on 10 frames: {looked}")

        # -- the run ends: the demo exits cleanly -------------------------------------
        try:
            rc = proc.wait(timeout=30 + EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the demo did not exit:\n{_tail(err_log)}")
        t_exit = time.monotonic()
        stdout, stderr = out_log.read_text(errors="replace"), err_log.read_text(errors="replace")
        assert rc == 0, f"exit {rc}\n{stderr[-3000:]}\n{stdout[-2000:]}"
        assert recorder.closed.wait(10), "the WebSocket stayed open after the demo ended"
        assert recorder.error is None, repr(recorder.error)
        wait_for(page, "window.blobmocap.state !== 'live'", 15)  # the page saw the server go

        # -- the messages ---------------------------------------------------------------
        msgs = list(recorder.messages)
        assert msgs and msgs[0]["type"] == "hello", msgs[:1]
        frames = recorder.frames()
        with open(art("messages.jsonl"), "w") as f:  # for a look afterwards
            for m in msgs:
                f.write(json.dumps(m) + "\n")
        assert all(m["type"] in ("hello", "frame") for m in msgs)
        t_us = [m["t_us"] for m in frames]
        assert all(isinstance(t, int) for t in t_us)
        assert all(b > a for a, b in zip(t_us, t_us[1:])), "t_us not increasing"
        assert 4.0e6 < t_us[-1] - t_us[0] < 6.0e6, (t_us[0], t_us[-1])  # the 5 s clip
        assert all(b > a for a, b in zip([m["frame"] for m in frames], [m["frame"] for m in frames][1:]))
        known = 0
        for m in frames:
            assert set(m["joints"]) == set(JOINTS), sorted(m["joints"])
            for name, xyz in m["joints"].items():
                if xyz is not None:
                    assert len(xyz) == 3 and all(math.isfinite(v) for v in xyz), (m["frame"], name, xyz)
                    assert -5 < xyz[0] < 5 and -5 < xyz[1] < 5 and -0.3 < xyz[2] < 2.5, (m["frame"], name, xyz)
            known += all(v is not None for v in m["joints"].values())
            assert len(m["ball"]) == 3 and all(math.isfinite(v) for v in m["ball"]), m["ball"]
        assert known >= 0.9 * len(frames), (known, len(frames))

        # -- what the demo printed -------------------------------------------------------
        assert "ball touched on" in stdout and "accuracy" in stdout, stdout
        touched = int(re.search(r"ball touched on (\d+) frame", stdout).group(1))
        dropped = int(re.search(r"dropped (\d+);", stdout).group(1))
        mpjpe_cm = float(re.search(r"MPJPE ([\d.]+) cm", stdout).group(1))
        frame_sets = int(re.search(r"demo: (\d+) frame-sets", stdout).group(1))
        assert mpjpe_cm < 25.0, stdout  # a sanity bound; accuracy has its own tests
        # Of the 150 frames a loaded machine drops some (the demo is paced at 30 fps); of the
        # frame-sets published, latest wins may skip a few to a client that was busy.
        assert frame_sets >= 30 and len(frames) >= 0.8 * frame_sets, (len(frames), frame_sets)

        # The page's last frame is the demo's last.
        nums = [m["frame"] for m in frames]
        balls = np.array([m["ball"] for m in frames])
        after = _snapshot(page)
        art("after_canvas.png").write_bytes(after["png_bytes"])
        screenshot_rgb(page, art("after.png"))
        assert after["frame"] == nums[-1], (after["frame"], nums[-1])
        assert np.allclose(after["ball"], balls[-1]), (after["ball"], balls[-1])

        # -- the kick: the ball rests, the right foot hits it, it goes ------------------
        hits = [(m["frame"], m["hit"]) for m in frames if m.get("hit") is not None]
        info = {"missed": False, "stdout": stdout, "touched": touched, "dropped": dropped, "mpjpe_cm": mpjpe_cm,
                "hits": hits, "frames": len(frames), "frame_sets": frame_sets,
                "kept_up": dropped == 0 and frame_sets >= 145}
        if not hits and touched == 0 and kicked is None:
            assert np.abs(balls - balls[0]).max() < 1e-3, "untouched, the ball moved"
            return {**info, "missed": True}
        if kicked is None and not info["kept_up"]:
            # touched, but a run that dropped frame-sets swept the foot over fewer, longer
            # steps (a loaded machine): a weak kick is judged like a miss, by the caller
            return {**info, "missed": True}
        assert kicked is not None, f"hit {hits} but the page's ball never went 0.8 m"
        assert touched >= 1, stdout
        # A hit is on its contact frame only; latest wins may have skipped that one message.
        assert hits or len(frames) < frame_sets, f"the demo touched the ball on {touched} frame(s), no message says so"
        if hits:
            assert "right_foot" in {h for _, h in hits}, hits
        first_move = int(np.argmax(np.abs(balls - balls[0]).max(axis=1) > 1e-3))
        first_hit = hits[0][0] if hits else nums[first_move]
        assert nums[first_move] >= first_hit, (nums[first_move], hits)  # nothing moved it before the hit
        rest = balls[:first_move]
        assert len(rest) > 30, len(rest)
        assert abs(rest[0][2] - msgs[0].get("ball_radius_m", 0.11)) < 0.02, rest[0]  # at rest on the floor
        kick_s = (frames[nums.index(first_hit)]["t_us"] - t_us[0]) / 1e6 if first_hit in nums else None
        assert kick_s is None or 2.5 < kick_s < 4.5, kick_s  # the truth's kick is at ~3.4 s
        moved = float(np.linalg.norm(balls - balls[0], axis=1).max())
        assert moved > 0.3, moved
        assert np.allclose(before["ball"], balls[0], atol=1e-3), (before["ball"], balls[0])
        px = float(np.linalg.norm(np.array(kicked["ball_px"]) - np.array(before["ball_px"])))
        print(f"\ndemo e2e{tag}: listen after {t_listen - t_start:.0f} s, 20 frames after {t_live - t_listen:.1f} s, "
              f"exit after {t_exit - t_start:.0f} s; {len(frames)} frames received, hits {hits}, "
              f"ball moved {moved:.2f} m (at 0.8 m: {px:.0f} px on screen); MPJPE {mpjpe_cm} cm")
        return {**info, "moved_m": moved, "moved_px": px}
    finally:
        _stop_demo(proc)
        if recorder is not None:
            recorder.stop()
        if page is not None:
            page.close()  # no reconnecting in the background during a second run


#: Runs of the capture at most: another one (the session is rendered once) where one missed
#: the ball while the machine could not keep up with the 30 fps (frame-sets dropped): then
#: the live pose can lose the fast kicking foot.
MAX_RUNS = 3


def test_the_live_demo_in_a_browser(tmp_path, browser, browser_page, artifacts_dir, record_property) -> None:
    # $BLOBMOCAP_DEMO_OUT: a folder the demo renders into once and reuses (default: a fresh one)
    demo_out = Path(os.environ.get("BLOBMOCAP_DEMO_OUT") or tmp_path / "demo")
    runs = []
    for k in range(MAX_RUNS):
        result = _one_run(demo_out, tmp_path / f"run{k}", browser_page, artifacts_dir, "" if k == 0 else f"_{k + 1}")
        runs.append(result)
        if not result["missed"]:
            break
        if result["kept_up"]:
            pytest.fail(f"the kick missed the ball in a run that kept up (no frame-set dropped):\n{result['stdout']}")
        print(f"\ndemo e2e: run {k + 1} missed the ball (or kicked it weakly) with {result['dropped']} frame-set(s) dropped "
              f"(the machine did not keep up): {result['stdout'].splitlines()[0]}")
    record_property("demo_runs", len(runs))
    record_property("demo_mpjpe_cm", [r["mpjpe_cm"] for r in runs])
    record_property("demo_ball_touched_frames", [r["touched"] for r in runs])
    if runs[-1]["missed"]:
        pytest.fail(f"the kick missed the ball in all {len(runs)} runs; frame-sets dropped: "
                    f"{[r['dropped'] for r in runs]}; the last run said:\n{runs[-1]['stdout']}")
    print(runs[-1]["stdout"])
