"""The viewer's web server: the seed's RRM picture (METHOD.md §1, §6.2) in a browser.

:class:`ViewerServer` runs aiohttp in a thread of its own, with its own asyncio loop, and
serves two things only:

- ``GET /`` and the files of ``static/`` (the page, ``app.js``, three.js vendored from the
  npm package ``three`` 0.187.0 with its licence: ``static/vendor/three/``), nothing
  outside that folder (the path is resolved and checked; ``..``, encoded ``%2e%2e`` and
  absolute paths are 404);
- ``GET /ws``, a WebSocket: the scene's ``hello`` message first (:func:`hello_message`),
  then the frames (:func:`frame_message`) at the rate they are published, as JSON text;
  camera thumbnails (JPEG) as binary messages ``[n][n bytes of camera name, UTF-8][JPEG]``
  to a page that asked for them with ``{"type": "thumbnails", "on": true}``.

Latest wins: :meth:`ViewerServer.publish` keeps one message, the newest, and each client's
sender takes the newest one when its socket is ready again, so a slow browser skips
frames and never holds up the pipeline or grows a queue.

Security: it binds 127.0.0.1 unless told another host. On a host that is not loopback it
needs a token (``secrets.token_urlsafe``, made when none is given, in :attr:`url`): the
page, every static file and the WebSocket answer a missing or wrong token with 403 and an
empty body. The page's own requests carry it as a cookie set when ``/?token=...`` is
loaded (HttpOnly, SameSite=Strict), the WebSocket also as ``?token=``. Without a token
(loopback) a request must name a loopback host in its ``Host`` header (no DNS rebinding),
and a WebSocket whose ``Origin`` is another site's is refused (403) in either case.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import hmac
import ipaddress
import json
import logging
import math
import re
import secrets
import socket
import threading
from pathlib import Path, PurePosixPath
from typing import Any, Mapping, Sequence

import numpy as np
from aiohttp import WSMsgType, web

from blobmocap.body.model import PARTS
from blobmocap.conventions import BLOBS, JOINTS

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "STATIC_DIR",
    "TOKEN_COOKIE",
    "ViewerServer",
    "frame_message",
    "hello_message",
    "is_loopback",
]

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: The folder served, and the only one.
STATIC_DIR = Path(__file__).resolve().parent / "static"
TOKEN_COOKIE = "blobmocap_token"
#: Thin links that join the 14 parts into one figure (the limbs start at the shoulders and
#: hips, the torso part runs pelvis -> neck).
CONNECTORS: tuple[tuple[str, str], ...] = (
    ("neck", "left_shoulder"),
    ("neck", "right_shoulder"),
    ("pelvis", "left_hip"),
    ("pelvis", "right_hip"),
)
#: Default floor half size, m (the synthetic studio's capture volume fits in it).
FLOOR_HALF_SIZE_M = 3.0
#: Default ball radius, m (a size-5 football) when the scene does not say.
BALL_RADIUS_M = 0.11

_CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8",
    ".md": "text/plain; charset=utf-8",
    "": "text/plain; charset=utf-8",  # LICENSE
}
#: WebSocket write buffer, bytes, past which a send waits for the socket to drain: small,
#: so that a slow client's sender stalls early and skips to the newest frame.
_WRITER_LIMIT = 16 * 1024
_LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip("[]").lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


# --------------------------------------------------------------------------- messages


def _xyz(values: Any, ndigits: int) -> list[float] | None:
    """A finite point as a list of rounded floats; None where any coordinate is NaN."""
    arr = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(arr)):
        return None
    return np.round(arr, ndigits).tolist()


def _rows(values: np.ndarray, ndigits: int) -> list[list[float] | None]:
    """(N, D) points as rounded lists, None for a row with a NaN (one numpy pass)."""
    finite = np.isfinite(values).all(axis=1).tolist()
    rows = np.round(np.where(np.isfinite(values), values, 0.0), ndigits).tolist()
    return [row if ok else None for row, ok in zip(rows, finite)]


def frame_message(
    scene_frame: Any, camera_names: Sequence[str], hud: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """One frame for the page, from a ``types.SceneFrame``.

    camera_names : the C names of the rig's cameras, in the order of
        ``scene_frame.pose_frame.perceived.blobs2d``.
    hud : what the HUD shows, e.g. ``{"fps": 30.0, "latency_ms": 12.5, "dropped": 0}``.

    Returns ``{"type": "frame", "frame", "t_us", "joints": {joint: [x, y, z] m world or
    None}, "ball": [x, y, z] m, "ball_vel": [vx, vy, vz] m/s, "ball_radius_m", "hit": part
    or None, "blobs2d": {camera: {blob: [u, v] px or None} or None (no view)}, "hud"}``;
    positions rounded to 10 µm, pixels to 0.01 px.
    """
    pose_frame = scene_frame.pose_frame
    joints = np.asarray(pose_frame.pose.joints, dtype=np.float64)
    if joints.shape != (len(JOINTS), 3):
        raise ValueError(f"pose.joints: expected ({len(JOINTS)}, 3), got {joints.shape}")
    views = tuple(pose_frame.perceived.blobs2d)
    names = tuple(camera_names)
    if len(views) != len(names):
        raise ValueError(f"camera_names: expected {len(views)} names (one per view), got {len(names)}")
    blobs2d: dict[str, dict[str, list[float] | None] | None] = {}
    for name, view in zip(names, views):
        if view is None:
            blobs2d[name] = None
            continue
        uv = np.asarray(view.uv, dtype=np.float64)
        if uv.shape != (len(BLOBS), 2):
            raise ValueError(f"blobs2d[{name}].uv: expected ({len(BLOBS)}, 2), got {uv.shape}")
        blobs2d[name] = dict(zip(BLOBS, _rows(uv, 2)))
    ball = scene_frame.ball
    return {
        "type": "frame",
        "frame": int(scene_frame.frame),
        "t_us": int(scene_frame.t_us),
        "joints": dict(zip(JOINTS, _rows(joints, 5))),
        "ball": _xyz(ball.xyz, 5),
        "ball_vel": _xyz(ball.vel, 4),
        "ball_radius_m": float(ball.radius_m),
        "hit": ball.hit,
        "blobs2d": blobs2d,
        "hud": dict(hud or {}),
    }


def hello_message(
    rig: Any | None,
    ball_radius_m: float = BALL_RADIUS_M,
    floor_half_size_m: float = FLOOR_HALF_SIZE_M,
) -> dict[str, Any]:
    """The scene, sent first on every WebSocket connection.

    rig : a ``calib.rig.Rig`` (its cameras become the frusta) or None (no cameras).
    Returns ``{"type": "hello", "world", "joints", "blobs", "parts", "segments",
    "connectors", "cameras": [{"name", "size": [w, h] px, "K" (3, 3) px, "dist" (5,),
    "R" (3, 3), "t" (3,) m}], "ball_radius_m", "floor_half_size_m"}``. World: z up, m;
    ``x_cam = R @ x_world + t`` with OpenCV camera axes (x right, y down, z forward).
    """
    if not (math.isfinite(ball_radius_m) and ball_radius_m > 0):
        raise ValueError(f"ball_radius_m: expected a length > 0 m, got {ball_radius_m!r}")
    if not (math.isfinite(floor_half_size_m) and floor_half_size_m > 0):
        raise ValueError(f"floor_half_size_m: expected a length > 0 m, got {floor_half_size_m!r}")
    cameras = []
    for cam in rig or ():
        cameras.append(
            {
                "name": cam.name,
                "size": [int(cam.size.width), int(cam.size.height)],
                "K": np.asarray(cam.K, dtype=np.float64).tolist(),
                "dist": np.asarray(cam.dist, dtype=np.float64).tolist(),
                "R": np.asarray(cam.R, dtype=np.float64).tolist(),
                "t": np.asarray(cam.t, dtype=np.float64).tolist(),
            }
        )
    return {
        "type": "hello",
        "world": "z up, metres; cam_from_world x_cam = R x + t; OpenCV camera axes",
        "joints": list(JOINTS),
        "blobs": list(BLOBS),
        "parts": [part[0] for part in PARTS],
        "segments": [[part[2], part[3]] for part in PARTS],
        "connectors": [list(pair) for pair in CONNECTORS],
        "cameras": cameras,
        "ball_radius_m": float(ball_radius_m),
        "floor_half_size_m": float(floor_half_size_m),
    }


def _plain(value: Any) -> Any:
    """``value`` with numpy types as Python ones and NaN / inf as None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    return value


def _dumps(message: Mapping[str, Any]) -> str:
    try:  # plain Python already (frame_message's output): the fast path
        return json.dumps(message, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):  # numpy values, NaN
        return json.dumps(_plain(message), separators=(",", ":"), allow_nan=False)


def _inline_script_hashes(html: str) -> list[str]:
    """CSP sources for the page's inline scripts (its import map)."""
    out = []
    for match in re.finditer(r"<script(?![^>]*\ssrc=)[^>]*>(.*?)</script>", html, flags=re.S):
        digest = hashlib.sha256(match.group(1).encode("utf-8")).digest()
        out.append(f"'sha256-{base64.b64encode(digest).decode('ascii')}'")
    return out


# --------------------------------------------------------------------------- the server


class _Client:
    """One WebSocket connection: what it was last sent (sequence numbers, not a queue)."""

    def __init__(self, ws: web.WebSocketResponse, request: web.Request) -> None:
        self.ws = ws
        self.request = request
        self.wake = asyncio.Event()
        self.hello_version = -1
        self.frame_seq = 0
        self.thumbnails = False
        self.thumb_seq: dict[str, int] = {}
        self.sent = 0
        self.skipped = 0
        self.max_buffer = 0


class ViewerServer:
    """The viewer's HTTP + WebSocket server, in a thread of its own.

    host : the address to bind (127.0.0.1 by default: only this machine).
    port : TCP port; 0 picks a free one (:attr:`port` holds it after :meth:`start`).
    token : required on the page, its files and the WebSocket when set. None on a loopback
        host means none is needed; None on any other host makes one
        (``secrets.token_urlsafe(24)``), shown in :attr:`url`.
    scene_info : the hello message (:func:`hello_message`); None sends one with no cameras.
    static_dir : the folder served (tests only; the package's ``static/`` by default).

    ``publish`` and ``publish_thumbnail`` may be called from any thread, before or after
    :meth:`start`; they never block on the network.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        token: str | None = None,
        scene_info: Mapping[str, Any] | None = None,
        *,
        static_dir: str | Path | None = None,
    ) -> None:
        if not isinstance(host, str) or not host:
            raise ValueError(f"host: expected an address or host name, got {host!r}")
        port = int(port)
        if not 0 <= port <= 65535:
            raise ValueError(f"port: expected 0..65535, got {port}")
        if token is not None and (not isinstance(token, str) or not token):
            raise ValueError("token: expected a non-empty string or None")
        self.host = host
        self.port = port
        self.loopback = is_loopback(host)
        self.token = token if token is not None or self.loopback else secrets.token_urlsafe(24)
        self.static_dir = Path(static_dir or STATIC_DIR).resolve()
        if not (self.static_dir / "index.html").is_file():
            raise ValueError(f"static_dir: {self.static_dir} has no index.html")
        scripts = _inline_script_hashes((self.static_dir / "index.html").read_text(encoding="utf-8"))
        self._csp = (
            "default-src 'self'; "
            f"script-src 'self' {' '.join(scripts)}; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' blob: data:; "
            "connect-src 'self'; object-src 'none'; base-uri 'none'; "
            "frame-ancestors 'none'; form-action 'none'"
        )
        self._lock = threading.Lock()
        self._hello_version = 0
        self._hello_text = _dumps(self._as_hello(scene_info))
        self._frame_seq = 0
        self._thumb_seq = 0
        self._frame_text: str | None = None
        self._thumbs: dict[str, tuple[int, bytes]] = {}
        self._kick_pending = False
        self._clients: set[_Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._runner: web.AppRunner | None = None
        self._stopping: asyncio.Event | None = None

    # ------------------------------------------------------------------ public API
    @property
    def url(self) -> str:
        """``http://HOST:PORT/``, with ``?token=...`` when one is needed."""
        host = self.host
        if host in ("0.0.0.0", "::", ""):
            host = socket.gethostname()
        elif ":" in host and not host.startswith("["):
            host = f"[{host}]"
        query = f"?token={self.token}" if self.token else ""
        return f"http://{host}:{self.port}/{query}"

    @property
    def clients(self) -> int:
        """WebSocket clients connected now."""
        return len(self._clients)

    @property
    def running(self) -> bool:
        return self._loop is not None

    def start(self) -> "ViewerServer":
        """Listen; returns once the socket is bound (raises OSError if it cannot be)."""
        if self._thread is not None:
            raise RuntimeError("ViewerServer.start: already started")
        ready = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._run, args=(ready, failure), name="blobmocap-viewer", daemon=True
        )
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            self._thread = None
            raise failure[0]
        return self

    def stop(self) -> None:
        """Close every connection (code 1001, going away) and the listening socket."""
        thread, loop, stopping = self._thread, self._loop, self._stopping
        if thread is None:
            return
        if loop is not None and stopping is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed already
                loop.call_soon_threadsafe(stopping.set)
        thread.join(timeout=10.0)
        self._thread = None

    def __enter__(self) -> "ViewerServer":
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def publish(self, message: Mapping[str, Any]) -> None:
        """Send ``message`` (JSON-able; NaN becomes null) to every client; latest wins."""
        text = _dumps(message)
        with self._lock:
            self._frame_seq += 1
            self._frame_text = text
        self._kick()

    def publish_thumbnail(self, camera: str, jpeg: bytes) -> None:
        """A camera's picture (JPEG bytes) for the pages that show thumbnails; latest wins."""
        name = str(camera).encode("utf-8")
        if not 0 < len(name) < 256:
            raise ValueError(f"camera: expected a name of 1..255 bytes, got {camera!r}")
        data = bytes([len(name)]) + name + bytes(jpeg)
        with self._lock:
            self._thumb_seq += 1
            self._thumbs[str(camera)] = (self._thumb_seq, data)
        self._kick()

    def set_scene_info(self, scene_info: Mapping[str, Any] | None) -> None:
        """A new hello message, sent to the clients connected now and to later ones."""
        text = _dumps(self._as_hello(scene_info))
        with self._lock:
            self._hello_version += 1
            self._hello_text = text
        self._kick()

    def client_stats(self) -> list[dict[str, int]]:
        """Per client: frames ``sent``, frames ``skipped`` (latest wins) and the largest
        ``max_buffer`` (bytes waiting in its socket's write buffer) seen after a send."""
        with self._lock:
            clients = list(self._clients)
        return [{"sent": c.sent, "skipped": c.skipped, "max_buffer": c.max_buffer} for c in clients]

    # ------------------------------------------------------------------ the loop's thread
    @staticmethod
    def _as_hello(scene_info: Mapping[str, Any] | None) -> dict[str, Any]:
        hello = dict(scene_info) if scene_info is not None else hello_message(None)
        hello["type"] = "hello"
        return hello

    def _run(self, ready: threading.Event, failure: list[BaseException]) -> None:
        loop = asyncio.new_event_loop()
        try:
            try:
                loop.run_until_complete(self._open())
            except Exception as exc:  # noqa: BLE001 - handed to start(), which raises it
                failure.append(exc)
                ready.set()
                return
            self._loop = loop
            ready.set()
            loop.run_until_complete(self._stopping.wait())  # type: ignore[union-attr]
            loop.run_until_complete(self._close())
        finally:
            self._loop = None
            loop.close()

    async def _open(self) -> None:
        self._stopping = asyncio.Event()
        app = web.Application(middlewares=[], client_max_size=64 * 1024)
        app.router.add_get("/ws", self._handle_ws)
        app.router.add_get("/{tail:.*}", self._handle_static)
        app.on_response_prepare.append(self._headers)
        runner = web.AppRunner(app, access_log=None, shutdown_timeout=1.0, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port, reuse_address=True)
        try:
            await site.start()
        except BaseException:
            await runner.cleanup()
            raise
        self._runner = runner
        if self.port == 0:
            self.port = int(runner.addresses[0][1])

    async def _close(self) -> None:
        with self._lock:
            clients = list(self._clients)
        for client in clients:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(
                    client.ws.close(code=1001, message=b"server stopping"), timeout=0.5
                )
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    def _kick(self) -> None:
        """Wake every client's sender once (at most one wake-up pending in the loop)."""
        loop = self._loop
        with self._lock:
            if loop is None or self._kick_pending:
                return
            self._kick_pending = True
        try:
            loop.call_soon_threadsafe(self._wake_all)
        except RuntimeError:  # the loop closed under us: nothing to wake
            with self._lock:
                self._kick_pending = False

    def _wake_all(self) -> None:
        with self._lock:
            self._kick_pending = False
            clients = list(self._clients)
        for client in clients:
            client.wake.set()

    # ------------------------------------------------------------------ HTTP
    async def _headers(self, request: web.Request, response: web.StreamResponse) -> None:
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "no-referrer"
        response.headers["Cache-Control"] = "no-store"
        if response.status == 200 and response.content_type == "text/html":
            response.headers["Content-Security-Policy"] = self._csp

    def _authorised(self, request: web.Request) -> bool:
        if self.token is None:
            # Loopback without a token: the Host must be a loopback name too, so that a
            # web page whose name was re-pointed at 127.0.0.1 cannot read the stream.
            host = (request.url.host or "").strip("[]")
            return is_loopback(host) or host == self.host
        given = request.query.get("token") if "token" in request.query else request.cookies.get(TOKEN_COOKIE)
        return given is not None and hmac.compare_digest(given.encode("utf-8"), self.token.encode("utf-8"))

    def _resolve(self, tail: str) -> Path | None:
        """The static file that ``tail`` (the decoded URL path after ``/``) names, or None
        for anything that is not a file inside the static folder."""
        if tail in ("", "index.html"):
            tail = "index.html"
        if "\x00" in tail or "\\" in tail or tail.startswith("/"):
            return None
        if any(part in ("..", ".") or part.startswith(".") for part in PurePosixPath(tail).parts):
            return None
        try:
            path = (self.static_dir / tail).resolve()
        except (OSError, RuntimeError, ValueError):
            return None
        if not path.is_relative_to(self.static_dir) or not path.is_file():
            return None
        return path

    async def _handle_static(self, request: web.Request) -> web.StreamResponse:
        if not self._authorised(request):
            return web.Response(status=403)
        path = self._resolve(request.match_info.get("tail", ""))
        if path is None:
            return web.Response(status=404)
        content_type = _CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream")
        response = web.FileResponse(path, headers={"Content-Type": content_type})
        if self.token is not None and request.query.get("token"):
            response.set_cookie(
                TOKEN_COOKIE, self.token, httponly=True, samesite="Strict", path="/"
            )
        return response

    # ------------------------------------------------------------------ WebSocket
    async def _handle_ws(self, request: web.Request) -> web.StreamResponse:
        origin = request.headers.get("Origin")
        if not self._authorised(request) or (
            origin is not None and origin not in (f"http://{request.host}", f"https://{request.host}")
        ):
            return web.Response(status=403)
        ws = web.WebSocketResponse(
            heartbeat=10.0, max_msg_size=64 * 1024, compress=False, writer_limit=_WRITER_LIMIT,
            timeout=1.0,
        )
        await ws.prepare(request)
        client = _Client(ws, request)
        with self._lock:
            # The newest frame goes out at once; older ones were never this client's.
            client.frame_seq = self._frame_seq - 1 if self._frame_text is not None else self._frame_seq
            self._clients.add(client)
        client.wake.set()
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._on_client_message(client, msg.data)
        finally:
            with self._lock:
                self._clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
        return ws

    def _on_client_message(self, client: _Client, data: str) -> None:
        try:
            msg = json.loads(data)
        except ValueError:
            return
        if isinstance(msg, dict) and msg.get("type") == "thumbnails":
            client.thumbnails = bool(msg.get("on"))
            client.thumb_seq.clear()
            client.wake.set()

    async def _send_loop(self, client: _Client) -> None:
        ws = client.ws
        transport = client.request.transport
        try:
            while not ws.closed:
                await client.wake.wait()
                client.wake.clear()
                with self._lock:
                    hello = (self._hello_version, self._hello_text)
                    seq, frame = self._frame_seq, self._frame_text
                    thumbs = dict(self._thumbs) if client.thumbnails else {}
                if hello[0] != client.hello_version:
                    await ws.send_str(hello[1])
                    client.hello_version = hello[0]
                if frame is not None and seq > client.frame_seq:
                    await ws.send_str(frame)
                    client.skipped += seq - client.frame_seq - 1
                    client.sent += 1
                    client.frame_seq = seq
                for camera, (tseq, data) in thumbs.items():
                    if tseq > client.thumb_seq.get(camera, 0):
                        await ws.send_bytes(data)
                        client.thumb_seq[camera] = tseq
                if transport is not None:
                    client.max_buffer = max(client.max_buffer, transport.get_write_buffer_size())
        except (ConnectionError, RuntimeError) as exc:  # the client went away mid-send
            log.debug("viewer client closed: %s", exc)
