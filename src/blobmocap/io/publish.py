"""The live pose interface: every pose published on a ZeroMQ PUB socket, as JSON.

Default address ``tcp://127.0.0.1:5557`` (loopback: another machine cannot subscribe
unless the user names an address). Each message has two frames: the topic ``b"pose"``
and a UTF-8 JSON object::

    {"frame": 42, "t_us": 1234567890,           capture time, µs (the live clock)
     "latency_ms": 4.1,                          capture -> publish
     "tracked": true,                            false until a blob was fused (the joints
                                                 are then the model's neutral pose)
     "joints": {"head": [x, y, z], ...},         m, world, z up (conventions.JOINTS)
     "blobs3d": {"torso": [x, y, z], ...},       m, world (null where never seen)
     "blobs2d": {"cam_0": {"torso": [u, v], ...}, ...},   px per view (null = not found)
     "ball": [x, y, z], "ball_vel": [vx, vy, vz], "hit": "right_foot" or null,
                                                 (with the scene: the ball the avatar kicks)
     "flags": ["merged3d:left_hand", ...]}

NaN is written as null. A subscriber::

    import json, zmq
    sub = zmq.Context().socket(zmq.SUB)
    sub.connect("tcp://127.0.0.1:5557"); sub.setsockopt(zmq.SUBSCRIBE, b"pose")
    topic, body = sub.recv_multipart(); pose = json.loads(body)

A PUB socket never blocks the pipeline: a slow or absent subscriber loses messages
(ZeroMQ's high-water mark), the capture goes on.
"""

from __future__ import annotations

import json
import math

import numpy as np

from blobmocap.conventions import BLOBS, JOINTS

#: The topic frame of every pose message.
TOPIC = b"pose"
DEFAULT_ADDRESS = "tcp://127.0.0.1:5557"


def _xyz(a: np.ndarray) -> list | None:
    vals = [float(v) for v in a]
    return None if any(math.isnan(v) for v in vals) else [round(v, 5) for v in vals]


def pose_message(pose_frame, camera_names, latency_ms: float | None = None, ball=None) -> dict:
    """The JSON object of one ``types.PoseFrame`` (see the module docstring); ``ball``: the
    scene's ``types.BallState`` or None."""
    per = pose_frame.perceived
    blobs2d = {}
    for name, b in zip(camera_names, per.blobs2d):
        if b is not None:
            blobs2d[name] = {bn: _xyz(b.uv[i]) for i, bn in enumerate(BLOBS)}
    extra = {}
    if ball is not None:
        extra = {"ball": _xyz(ball.xyz), "ball_vel": _xyz(ball.vel), "hit": ball.hit}
    return {
        **extra,
        "frame": int(pose_frame.frame),
        "t_us": int(pose_frame.t_us),
        "latency_ms": None if latency_ms is None else round(float(latency_ms), 3),
        "tracked": bool(np.isfinite(per.blobs3d.xyz).all(axis=1).any()),
        "joints": {j: _xyz(pose_frame.pose.joints[i]) for i, j in enumerate(JOINTS)},
        "blobs3d": {b: _xyz(per.blobs3d.xyz[i]) for i, b in enumerate(BLOBS)},
        "blobs2d": blobs2d,
        "flags": list(per.flags) + list(pose_frame.flags),
    }


class PosePublisher:
    """A ZeroMQ PUB socket bound at ``address``; :meth:`send` one PoseFrame."""

    def __init__(self, address: str = DEFAULT_ADDRESS, camera_names=()) -> None:
        import zmq  # noqa: PLC0415

        self.address = address
        self.camera_names = list(camera_names)
        self._ctx = zmq.Context.instance()
        self._sock = self._ctx.socket(zmq.PUB)
        self._sock.setsockopt(zmq.SNDHWM, 100)
        self._sock.setsockopt(zmq.LINGER, 0)
        try:
            self._sock.bind(address)
        except zmq.ZMQError as exc:
            self._sock.close()
            from blobmocap.errors import InputError  # noqa: PLC0415

            raise InputError("--publish", f"cannot bind {address}: {exc}") from None
        self.sent = 0

    def send(self, pose_frame, latency_ms: float | None = None, ball=None) -> None:
        import zmq  # noqa: PLC0415

        body = json.dumps(pose_message(pose_frame, self.camera_names, latency_ms, ball), separators=(",", ":"))
        try:
            self._sock.send_multipart([TOPIC, body.encode()], flags=zmq.NOBLOCK)
            self.sent += 1
        except zmq.Again:
            pass

    def close(self) -> None:
        self._sock.close()
