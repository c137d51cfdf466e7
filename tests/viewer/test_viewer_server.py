"""The viewer's server without a browser: messages over a real WebSocket on loopback,
latest wins for a slow client, only its own static files, the token, loopback binding."""

from __future__ import annotations

import asyncio
import base64
import http.client
import json
import os
import socket
import struct
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

aiohttp = pytest.importorskip("aiohttp")

from blobmocap.body.model import PARTS  # noqa: E402
from blobmocap.conventions import BLOBS, JOINTS  # noqa: E402
from blobmocap.types import (  # noqa: E402
    BallState,
    Blobs2D,
    Blobs3D,
    Perceived,
    Pose,
    PoseFrame,
    SceneFrame,
)
from blobmocap.viewer.server import (  # noqa: E402
    STATIC_DIR,
    TOKEN_COOKIE,
    ViewerServer,
    frame_message,
    hello_message,
    is_loopback,
)

from viewer_helpers import run_async, standing_joints, synthetic_frame  # noqa: E402


@pytest.fixture
def server(rig4):
    srv = ViewerServer(port=0, scene_info=hello_message(rig4, 0.11, 3.0)).start()
    yield srv
    srv.stop()


def scene_frame(frame: int, joints: np.ndarray, cameras: int, *, missing_view: int | None = None) -> SceneFrame:
    """A SceneFrame as the scene stage makes them (only the fields the viewer reads filled
    with meaning)."""
    t_us = 1_000_000 + 33_333 * frame
    empty3 = Blobs3D(frame, t_us, np.full((len(BLOBS), 3), np.nan), np.zeros(len(BLOBS), np.int64),
                     np.zeros(len(BLOBS), bool))
    views = []
    for c in range(cameras):
        if c == missing_view:
            views.append(None)
            continue
        uv = np.array([[100.0 + 10 * b + c, 200.0 + b] for b in range(len(BLOBS))])
        uv[2] = np.nan  # left hand not found
        views.append(Blobs2D(frame, t_us, f"cam_{c}", uv, np.ones(len(BLOBS), np.int64), np.full(len(BLOBS), 0.5)))
    perceived = Perceived(frame, t_us, (None,) * cameras, tuple(views), empty3, empty3, (),
                          np.zeros(len(BLOBS), np.int64))
    pose = Pose(frame, t_us, np.zeros(23), joints)
    ball = BallState(np.array([0.5, 0.0, 0.11]), np.array([2.0, 0.5, 0.0]), 0.11, "right_foot")
    return SceneFrame(frame, t_us, PoseFrame(frame, t_us, perceived, pose), ball)


async def _receive_json(ws, timeout: float = 5.0) -> dict:
    msg = await ws.receive(timeout=timeout)
    assert msg.type == aiohttp.WSMsgType.TEXT, msg
    return json.loads(msg.data)


# --------------------------------------------------------------------------- messages


def test_frame_message_from_a_scene_frame() -> None:
    joints = standing_joints()
    joints[JOINTS.index("left_toe")] = np.nan
    msg = frame_message(scene_frame(7, joints, 3, missing_view=1), ["cam_0", "cam_1", "cam_2"],
                        {"fps": 29.9, "latency_ms": 11.0, "dropped": 2})
    assert msg["type"] == "frame" and msg["frame"] == 7 and msg["t_us"] == 1_000_000 + 7 * 33_333
    assert set(msg["joints"]) == set(JOINTS)
    assert msg["joints"]["left_toe"] is None
    np.testing.assert_allclose(msg["joints"]["head"], joints[JOINTS.index("head")], atol=1e-5)
    assert msg["ball"] == [0.5, 0.0, 0.11] and msg["ball_vel"] == [2.0, 0.5, 0.0]
    assert msg["hit"] == "right_foot" and msg["ball_radius_m"] == 0.11
    assert msg["blobs2d"]["cam_1"] is None
    assert set(msg["blobs2d"]["cam_0"]) == set(BLOBS)
    assert msg["blobs2d"]["cam_0"]["left_hand"] is None
    assert msg["blobs2d"]["cam_2"]["torso"] == [102.0, 200.0]
    assert msg["hud"] == {"fps": 29.9, "latency_ms": 11.0, "dropped": 2}
    json.dumps(msg, allow_nan=False)  # plain JSON, no NaN
    with pytest.raises(ValueError, match="camera_names"):
        frame_message(scene_frame(7, joints, 3), ["cam_0"], None)
    with pytest.raises(ValueError, match="pose.joints"):
        frame_message(scene_frame(7, joints[:5], 3), ["cam_0", "cam_1", "cam_2"], None)


def test_hello_message_carries_the_rig_and_the_skeleton(rig4) -> None:
    hello = hello_message(rig4, 0.11, 3.0)
    assert hello["type"] == "hello"
    assert [c["name"] for c in hello["cameras"]] == list(rig4.names)
    for cam, out in zip(rig4, hello["cameras"]):
        assert out["size"] == [cam.size.width, cam.size.height]
        np.testing.assert_array_equal(out["K"], cam.K)
        np.testing.assert_array_equal(out["R"], cam.R)
        np.testing.assert_array_equal(out["t"], cam.t)
    assert hello["segments"] == [[p[2], p[3]] for p in PARTS] and len(hello["segments"]) == 14
    assert hello["parts"] == [p[0] for p in PARTS]
    joints = set(JOINTS)
    assert all(a in joints and b in joints for a, b in hello["segments"] + hello["connectors"])
    assert hello["ball_radius_m"] == 0.11 and hello["floor_half_size_m"] == 3.0
    assert hello_message(None)["cameras"] == []
    with pytest.raises(ValueError, match="ball_radius_m"):
        hello_message(rig4, 0.0, 3.0)


# --------------------------------------------------------------------------- the WebSocket


def test_hello_then_frames_over_a_websocket(server, rig4) -> None:
    joints = standing_joints()

    async def run() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{server.port}/ws") as ws:
                hello = await _receive_json(ws)
                assert hello["type"] == "hello"
                assert [c["name"] for c in hello["cameras"]] == list(rig4.names)
                deadline = time.monotonic() + 5
                while server.clients != 1 and time.monotonic() < deadline:
                    await asyncio.sleep(0.01)
                assert server.clients == 1
                for i in range(3):
                    server.publish(frame_message(scene_frame(i, joints, 4), rig4.names, {"fps": 30.0}))
                    frame = await _receive_json(ws)
                    assert frame["type"] == "frame" and frame["frame"] == i
                    assert isinstance(frame["t_us"], int)
                    assert set(frame["joints"]) == set(JOINTS)
                    assert all(len(v) == 3 for v in frame["joints"].values())
                    assert frame["ball"] == [0.5, 0.0, 0.11]
                # A NaN anywhere becomes null; numpy values become numbers.
                server.publish({"type": "frame", "frame": 3, "t_us": np.int64(5), "x": float("nan"),
                                "ball": np.array([1.0, 2.0, 3.0])})
                frame = await _receive_json(ws)
                assert frame["x"] is None and frame["ball"] == [1.0, 2.0, 3.0] and frame["t_us"] == 5
                # A new scene reaches the clients connected now.
                server.set_scene_info(hello_message(None, 0.2, 4.0))
                hello = await _receive_json(ws)
                assert hello["type"] == "hello" and hello["ball_radius_m"] == 0.2
            # A client connecting later gets the hello, then the newest frame at once.
            async with session.ws_connect(f"http://127.0.0.1:{server.port}/ws") as ws:
                assert (await _receive_json(ws))["type"] == "hello"
                assert (await _receive_json(ws))["frame"] == 3

    run_async(run())


def test_thumbnails_only_to_pages_that_ask(server) -> None:
    async def run() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{server.port}/ws") as ws:
                await _receive_json(ws)
                server.publish_thumbnail("cam_0", b"\xff\xd8first")
                server.publish(synthetic_frame(1, None))
                assert (await _receive_json(ws))["frame"] == 1  # no binary before it
                await ws.send_str(json.dumps({"type": "thumbnails", "on": True}))
                msg = await ws.receive(timeout=5)
                assert msg.type == aiohttp.WSMsgType.BINARY
                assert msg.data == bytes([5]) + b"cam_0" + b"\xff\xd8first"
                server.publish_thumbnail("cam_0", b"\xff\xd8second")
                msg = await ws.receive(timeout=5)
                assert msg.data.endswith(b"second")

    run_async(run())
    with pytest.raises(ValueError, match="camera"):
        server.publish_thumbnail("", b"")


def _raw_ws_connect(port: int, path: str = "/ws", *, rcvbuf: int | None = None,
                    headers: dict[str, str] | None = None) -> tuple[socket.socket, bytes, bytes]:
    """A WebSocket handshake by hand on a plain socket: (socket, status line + headers,
    bytes already read past them). A client that then reads nothing is a stalled browser."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.settimeout(5.0)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(4096)
        if not chunk:
            break
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    return sock, head, rest


def _ws_frames(sock: socket.socket, buf: bytes, until_frame: int, timeout_s: float) -> list[dict]:
    """Read server frames (unmasked) until a text message with "frame" == until_frame."""
    out: list[dict] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        while True:
            if len(buf) < 2:
                break
            n = buf[1] & 0x7F
            hdr = 2
            if n == 126:
                if len(buf) < 4:
                    break
                n, hdr = struct.unpack(">H", buf[2:4])[0], 4
            elif n == 127:
                if len(buf) < 10:
                    break
                n, hdr = struct.unpack(">Q", buf[2:10])[0], 10
            if len(buf) < hdr + n:
                break
            opcode, payload, buf = buf[0] & 0x0F, buf[hdr:hdr + n], buf[hdr + n:]
            if opcode == 1:
                msg = json.loads(payload)
                if msg.get("type") == "frame":
                    out.append(msg)
                    if msg["frame"] == until_frame:
                        return out
        buf += sock.recv(1 << 20)
    raise AssertionError(f"frame {until_frame} not received; got {len(out)} frames")


def test_latest_wins_for_a_slow_client(server) -> None:
    """1000 frames of 20 KB to a client that reads nothing: the server's buffer for it
    stays bounded (no queue grows), the client later gets the newest frame, and most of
    the others were skipped, not stored."""
    sock, head, rest = _raw_ws_connect(server.port, rcvbuf=4096)
    try:
        assert head.startswith(b"HTTP/1.1 101"), head
        deadline = time.monotonic() + 5
        while server.clients != 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        padding = "x" * 20_000
        tracemalloc.start()
        base, _ = tracemalloc.get_traced_memory()
        t0 = time.perf_counter()
        for i in range(1000):
            server.publish({"type": "frame", "frame": i, "t_us": i, "pad": padding})
        publish_s = time.perf_counter() - t0
        time.sleep(0.5)  # let the sender push what the socket takes
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        stats = server.client_stats()[0]
        assert publish_s < 2.0, publish_s  # publish never waited on the client
        # 1000 x 20 KB = 20 MB if frames queued; the write buffer holds a few at most.
        assert stats["max_buffer"] < 512 * 1024, stats
        assert peak - base < 8 * 1024 * 1024, (peak - base)
        frames = _ws_frames(sock, rest, until_frame=999, timeout_s=10.0)
        numbers = [f["frame"] for f in frames]
        assert numbers == sorted(set(numbers)) and numbers[-1] == 999
        assert len(numbers) < 1000
        assert server.client_stats()[0]["skipped"] == 1000 - len(numbers)
    finally:
        sock.close()


def test_stop_closes_clients_and_the_port_can_be_reused() -> None:
    srv = ViewerServer(port=0).start()
    port = srv.port
    assert port > 0 and srv.url == f"http://127.0.0.1:{port}/"

    async def run() -> int | None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(f"http://127.0.0.1:{port}/ws") as ws:
                await _receive_json(ws)
                await asyncio.get_running_loop().run_in_executor(None, srv.stop)
                msg = await ws.receive(timeout=5)
                assert msg.type == aiohttp.WSMsgType.CLOSE
                return msg.data  # the code the server closed with (1001: going away)

    assert run_async(run()) == 1001
    srv.stop()  # twice is fine
    again = ViewerServer(port=port).start()
    try:
        assert again.port == port
        with pytest.raises(OSError):
            ViewerServer(port=port).start()  # the port is taken: start says so
    finally:
        again.stop()


# --------------------------------------------------------------------------- security


def _get(port: int, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes, http.client.HTTPResponse]:
    """GET with the path sent byte for byte (http.client does not normalise it)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
        conn.putheader("Host", (headers or {}).pop("Host", f"127.0.0.1:{port}"))
        for k, v in (headers or {}).items():
            conn.putheader(k, v)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, resp.read(), resp
    finally:
        conn.close()


TRAVERSALS = (
    "/../../etc/passwd",
    "/../../../../../../etc/passwd",
    "/%2e%2e/%2e%2e/etc/passwd",
    "/%2E%2E/%2E%2E/%2E%2E/%2E%2E/etc/passwd",
    "/..%2f..%2f..%2f..%2fetc%2fpasswd",
    "/%2e%2e%2f%2e%2e%2f%2e%2e%2fetc%2fpasswd",
    "/.%2e/.%2e/.%2e/.%2e/etc/passwd",
    "/vendor/three/../../../server.py",
    "/vendor/three/%2e%2e/%2e%2e/%2e%2e/server.py",
    "/vendor/three/..%2f..%2f..%2fserver.py",
    "/..%5c..%5c..%5cserver.py",
    "/%5cetc%5cpasswd",
    "//etc/passwd",
    "/%2fetc%2fpasswd",
    "/etc/passwd",
    "/proc/self/environ",
    "http://127.0.0.1/etc/passwd",
    "/index.html%00.js",
    "/%252e%252e/%252e%252e/etc/passwd",
    "/vendor",
    "/vendor/",
    "/.hidden",
)


@pytest.mark.parametrize("path", TRAVERSALS)
def test_only_its_own_static_files(server, path: str) -> None:
    status, body, _ = _get(server.port, path)
    assert status in (400, 403, 404), (path, status, body[:80])
    assert b"root:" not in body and b"ViewerServer" not in body and b"PATH=" not in body


def test_serves_the_page_and_its_files(server) -> None:
    status, body, resp = _get(server.port, "/")
    assert status == 200 and b'<script type="importmap">' in body
    assert resp.getheader("Content-Type").startswith("text/html")
    assert "script-src 'self' 'sha256-" in resp.getheader("Content-Security-Policy")
    assert resp.getheader("X-Content-Type-Options") == "nosniff"
    for path, ctype in (("/app.js", "text/javascript"), ("/vendor/three/three.module.js", "text/javascript"),
                        ("/vendor/three/three.core.js", "text/javascript"), ("/vendor/three/LICENSE", "text/plain"),
                        ("/index.html", "text/html")):
        status, body, resp = _get(server.port, path)
        assert status == 200 and resp.getheader("Content-Type").startswith(ctype), path
        assert body == (STATIC_DIR / path.lstrip("/")).read_bytes()
    status, _, _ = _get(server.port, "/no-such-file.js")
    assert status == 404


def test_a_symlink_out_of_the_static_folder_is_not_followed(tmp_path: Path) -> None:
    static = tmp_path / "static"
    static.mkdir()
    (static / "index.html").write_text("<!doctype html><title>t</title>")
    secret = tmp_path / "secret.txt"
    secret.write_text("secret-outside")
    (static / "leak.txt").symlink_to(secret)
    (static / "up").symlink_to(tmp_path)
    with ViewerServer(port=0, static_dir=static) as srv:
        for path in ("/leak.txt", "/up/secret.txt"):
            status, body, _ = _get(srv.port, path)
            assert status == 404 and b"secret-outside" not in body


def _ws_status(port: int, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    sock, head, rest = _raw_ws_connect(port, path, headers=headers)
    try:
        status = int(head.split(b" ", 2)[1])
        length = 0
        for line in head.split(b"\r\n")[1:]:
            k, _, v = line.partition(b":")
            if k.strip().lower() == b"content-length":
                length = int(v)
        body = rest
        while len(body) < length:
            chunk = sock.recv(4096)
            if not chunk:
                break
            body += chunk
        return status, body
    finally:
        sock.close()


def test_a_token_guards_the_page_its_files_and_the_websocket() -> None:
    token = "correct-horse-battery"
    with ViewerServer(port=0, token=token) as srv:
        port = srv.port
        assert srv.url == f"http://127.0.0.1:{port}/?token={token}"
        for path in ("/", "/index.html", "/app.js", "/vendor/three/three.module.js", "/no-such-file"):
            for query in ("", "?token=wrong", f"?token={token}x", "?token="):
                status, body, resp = _get(port, path + query)
                assert (status, body) == (403, b""), (path, query)
                assert resp.getheader("Set-Cookie") is None
            status, body, _ = _get(port, path, {"Cookie": f"{TOKEN_COOKIE}=wrong"})
            assert (status, body) == (403, b"")
        for query in ("", "?token=wrong"):
            assert _ws_status(port, "/ws" + query) == (403, b"")
        assert _ws_status(port, "/ws", {"Cookie": f"{TOKEN_COOKIE}=nope"}) == (403, b"")

        # The right token: the page, then its files by the cookie it set, the WebSocket.
        status, body, resp = _get(port, f"/?token={token}")
        assert status == 200 and b"importmap" in body
        cookie = resp.getheader("Set-Cookie")
        assert f"{TOKEN_COOKIE}={token}" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        status, _, _ = _get(port, "/app.js", {"Cookie": f"{TOKEN_COOKIE}={token}"})
        assert status == 200
        status, _, _ = _get(port, "/app.js?token=wrong", {"Cookie": f"{TOKEN_COOKIE}={token}"})
        assert status == 403  # a token given and wrong is wrong, cookie or not
        assert _ws_status(port, f"/ws?token={token}")[0] == 101
        assert _ws_status(port, "/ws", {"Cookie": f"{TOKEN_COOKIE}={token}"})[0] == 101

        async def run() -> None:
            async with aiohttp.ClientSession() as session:
                async with session.ws_connect(f"http://127.0.0.1:{port}/ws?token={token}") as ws:
                    assert (await _receive_json(ws))["type"] == "hello"

        run_async(run())


def test_another_site_cannot_use_the_stream() -> None:
    with ViewerServer(port=0) as srv:
        port = srv.port
        # A WebSocket opened by another site's page (its Origin) is refused...
        assert _ws_status(port, "/ws", {"Origin": "http://evil.example"}) == (403, b"")
        assert _ws_status(port, "/ws", {"Origin": f"http://127.0.0.1:{port}"})[0] == 101
        # ...and so is a name re-pointed at 127.0.0.1 (DNS rebinding) on a tokenless server.
        assert _get(port, "/", {"Host": f"evil.example:{port}"})[:2] == (403, b"")
        assert _ws_status(port, "/ws")[0] == 101
        assert _get(port, "/", {"Host": f"localhost:{port}"})[0] == 200


def test_a_host_that_is_not_loopback_needs_a_token() -> None:
    srv = ViewerServer(host="0.0.0.0", port=8765)  # not started: nothing listens
    assert srv.token is not None and len(srv.token) >= 24
    assert srv.url.endswith(f":8765/?token={srv.token}")
    assert ViewerServer(host="192.0.2.7", token="given").token == "given"
    assert ViewerServer().token is None and ViewerServer().host == "127.0.0.1"
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1") and is_loopback("127.1.2.3")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.7") and not is_loopback("example.org")
    with pytest.raises(ValueError, match="port"):
        ViewerServer(port=70000)


def _listeners(port: int) -> set[str]:
    """Local addresses listening on TCP ``port`` (from /proc/net/tcp and tcp6)."""
    out = set()
    for name, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            local, state = fields[1], fields[3]
            addr, _, hexport = local.partition(":")
            if state != "0A" or int(hexport, 16) != port:
                continue
            raw = bytes.fromhex(addr)
            if width == 8:
                out.add(socket.inet_ntop(socket.AF_INET, raw[::-1]))
            else:
                words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                out.add(socket.inet_ntop(socket.AF_INET6, words))
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")
def test_binds_loopback_by_default() -> None:
    with ViewerServer(port=0) as srv:
        assert srv.host == "127.0.0.1"
        assert _listeners(srv.port) == {"127.0.0.1"}
        with pytest.raises(OSError):  # not reachable on another address of this machine
            other = socket.create_connection((_an_address_not_loopback() or "192.0.2.1", srv.port), timeout=0.5)
            other.close()


def _an_address_not_loopback() -> str | None:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))  # no packet is sent: this only picks a route
            addr = s.getsockname()[0]
        return None if addr.startswith("127.") else addr
    except OSError:
        return None


def test_the_path_check_itself(server) -> None:
    """The server's own check, whatever the HTTP layer normalised before it."""
    here = Path(__file__).resolve()
    for tail in ("../server.py", "vendor/../../server.py", "vendor/three/../../../__init__.py", "/etc/passwd",
                 "..\\server.py", "index.html\x00", str(here), "vendor/three", "."):
        assert server._resolve(tail) is None, tail
    assert server._resolve("") == STATIC_DIR / "index.html"
    assert server._resolve("vendor/three/LICENSE") == STATIC_DIR / "vendor" / "three" / "LICENSE"


def test_three_is_vendored_with_its_licence_and_nothing_comes_from_elsewhere() -> None:
    vendor = STATIC_DIR / "vendor" / "three"
    module = (vendor / "three.module.js").read_text(encoding="utf-8")
    core = (vendor / "three.core.js").read_text(encoding="utf-8")
    assert "from './three.core.js'" in module and "REVISION = '187'" in core
    assert (vendor / "LICENSE").read_text(encoding="utf-8").startswith("The MIT License")
    page = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    app = (STATIC_DIR / "app.js").read_text(encoding="utf-8")
    assert '"three": "./vendor/three/three.module.js"' in page
    for text in (page, app):
        assert "http://" not in text and "https://" not in text and "//cdn" not in text
