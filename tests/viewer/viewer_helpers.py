"""Helpers for the viewer's tests (and the live demo's end-to-end test): chromium's
switches, waiting on the page, screenshots, synthetic frames and a publisher thread.
Import them by name (``from viewer_helpers import ...``); the fixtures are in conftest.py."""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs
from blobmocap.conventions import BLOBS, JOINTS

#: Chromium's switches: headless, no sandbox (root in CI), nothing from the network;
#: WebGL runs on SwiftShader (ANGLE's software Vulkan) with the GPU process disabled.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    "--disable-quic",
    "--disable-dev-shm-usage",
)
VIEWPORT = {"width": 960, "height": 640}
BALL_REST = (0.5, 0.0, 0.11)


def chromium_path() -> str | None:
    """The chromium executable to drive, or None."""
    env = os.environ.get("BLOBMOCAP_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for candidate in ("/usr/bin/chromium", shutil.which("chromium") or ""):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def run_async(coro: Any, timeout_s: float = 60.0) -> Any:
    """``asyncio.run(coro)`` in a thread of its own: works where the main thread has a
    loop running (Playwright's sync API has one while a browser is open)."""
    import asyncio
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(asyncio.run, coro).result(timeout=timeout_s)


def wait_for(page: Any, expression: str, timeout_s: float = 20.0) -> None:
    """Wait until the JS ``expression`` is truthy on ``page``. (Passed as a function: a
    bare string would be eval'ed in the page, which the page's CSP forbids.)"""
    page.wait_for_function(f"() => ({expression})", timeout=timeout_s * 1000, polling=50)


def wait_drawn(page: Any, frame: int, timeout_s: float = 10.0) -> None:
    """Wait until the page has drawn frame message ``frame`` and one more animation frame
    has passed (so a screenshot shows it)."""
    wait_for(page, f"window.blobmocap.drawnFrame === {int(frame)}", timeout_s)
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def screenshot_rgb(page: Any, path: Path) -> np.ndarray:
    """A screenshot of the viewport saved to ``path``: (H, W, 3) uint8, RGB."""
    import cv2

    page.screenshot(path=str(path))
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise AssertionError(f"screenshot {path} could not be read")
    return bgr[:, :, ::-1].copy()


# --------------------------------------------------------------------------- frames


def standing_joints(xy: tuple[float, float] = (0.0, 0.0), height: float = 1.70) -> np.ndarray:
    """(J, 3) m world: the body model's neutral standing pose, pelvis above ``xy``."""
    dims = BodyDims.from_height(height)
    return forward_kinematics(standing_dofs(dims, xy=xy), dims)


def synthetic_frame(
    frame: int,
    joints: np.ndarray | None,
    ball: tuple[float, float, float] = BALL_REST,
    *,
    cameras: tuple[str, ...] = (),
    hit: str | None = None,
    ball_vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> dict[str, Any]:
    """A frame message as :func:`blobmocap.viewer.server.frame_message` makes them;
    ``joints`` None hides the avatar."""
    return {
        "type": "frame",
        "frame": frame,
        "t_us": 1_000_000 + frame * 33_333,
        "joints": {
            name: (None if joints is None else [float(v) for v in joints[j]])
            for j, name in enumerate(JOINTS)
        },
        "ball": list(ball),
        "ball_vel": list(ball_vel),
        "ball_radius_m": 0.11,
        "hit": hit,
        "blobs2d": {cam: {b: [100.0 + 40 * i, 200.0] for i, b in enumerate(BLOBS)} for cam in cameras},
        "hud": {"fps": 30.0, "latency_ms": 12.5, "dropped": 0},
    }


class FramePump:
    """Publishes ``make(i)`` to ``server`` at ``rate_hz`` from a thread, until stopped
    (then ``last`` is the frame number of the last message published)."""

    def __init__(self, server: Any, make: Callable[[int], dict], rate_hz: float = 30.0) -> None:
        self.server = server
        self.make = make
        self.period = 1.0 / rate_hz
        self.last = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="frame-pump", daemon=True)

    def _run(self) -> None:
        i = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.server.publish(self.make(i))
            self.last = i
            i += 1
            next_t += self.period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def __enter__(self) -> "FramePump":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> int:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        return self.last
