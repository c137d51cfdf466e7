"""`blobmocap live` (runtime/live.py): the stage graph run concurrently gives the same
poses as the graph run frame by frame; a killed worker is restarted and the outputs stay
whole; a camera whose input ends early leaves the others going; SIGTERM closes every
output; each pose is published on the ZeroMQ interface."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.conventions import JOINTS, time_us
from blobmocap.io.csvio import read_csv
from blobmocap.runtime.live import LiveConfig, LiveRunner

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """A 1.5 s, 4-camera session as PNG frames."""
    out = tmp_path_factory.mktemp("live") / "base"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "1.5", "--images", "--quiet",
                 "--seed", "1"]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("output"))
    return dst


def _reference_joints(root: Path) -> np.ndarray:
    """The graph frame by frame in this process (StageGraph.process, one pass)."""
    from blobmocap.body.model import BodyDims
    from blobmocap.io.inputs import load_inputs
    from blobmocap.io.summary import RunSummary
    from blobmocap.io.video import iter_frames
    from blobmocap.runtime.graph import GraphSettings, StageGraph

    inputs = load_inputs(root, RunSummary(echo=False))
    graph = StageGraph().open(inputs.rig, inputs.lut, inputs.backgrounds,
                              BodyDims.from_height(inputs.height_m, ratios="mocap"), inputs.height_m,
                              GraphSettings(fps=inputs.info.fps))
    frames = [list(iter_frames(p)) for p in inputs.videos]
    out = []
    for f, images in enumerate(zip(*frames)):
        out.append(graph.process(f, int(time_us(f, inputs.info.fps)), list(images)).pose.joints)
    graph.close()
    return np.array(out)


def _lossless(**kw) -> LiveConfig:
    base = dict(realtime=False, lossless=True, max_ahead=1, smooth=False, publish=None, status=False)
    base.update(kw)
    return LiveConfig(**base)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_live_gives_the_poses_of_the_graph_run_frame_by_frame_and_publishes_them(session, tmp_path):
    """Lossless, one frame in flight (each view tracked with the expectation of the frame
    before, as offline): the workers and the head in their processes give the joints of
    StageGraph.process exactly; every pose also goes out on the PUB socket."""
    import zmq

    root = _copy(session, tmp_path / "s")
    port = _free_port()
    received: list[dict] = []
    ctx = zmq.Context()
    sub = ctx.socket(zmq.SUB)
    sub.connect(f"tcp://127.0.0.1:{port}")
    sub.setsockopt(zmq.SUBSCRIBE, b"pose")
    sub.setsockopt(zmq.RCVTIMEO, 200)
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            try:
                topic, body = sub.recv_multipart()
            except zmq.Again:
                continue
            received.append(json.loads(body))

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    runner = LiveRunner(root, _lossless(publish=f"tcp://127.0.0.1:{port}"))
    summary = runner.run()
    time.sleep(0.3)
    stop.set()
    listener.join(2)
    sub.close()
    ctx.term()

    cols, joints = read_csv(root / "output" / "joints3d.csv")
    ref = _reference_joints(root)
    assert joints.shape[0] == ref.shape[0] == 45
    np.testing.assert_array_equal(joints[:, 0], np.arange(45))
    np.testing.assert_allclose(joints[:, 2:].reshape(45, -1, 3), ref, atol=2e-5)  # CSV's 5 decimals
    assert runner.stats.dropped == 0 and runner.stats.frame_sets == 45
    for name in ("blobs2d.csv", "blobs3d.csv", "cuffs3d.csv", "pose.csv", "motion.trc", "motion.bvh", "motion.c3d"):
        assert (root / "output" / name).stat().st_size > 0, name
    info = json.loads((root / "output" / "summary.json").read_text())
    assert info["live"]["frame_sets"] == 45 and info["live"]["latency_ms"]["p50"] > 0
    assert not [w for w in summary.warnings if "ended" in w]  # every camera ran to its end
    # the pose interface: most messages arrive (a SUB may miss the first ones while joining)
    assert len(received) >= 20
    msg = received[-1]
    assert set(msg) >= {"frame", "t_us", "joints", "blobs3d", "blobs2d", "latency_ms"}
    assert set(msg["joints"]) == set(JOINTS) and len(msg["blobs2d"]) == 4
    k = msg["frame"]
    np.testing.assert_allclose(msg["joints"]["head"], ref[k, JOINTS.index("head")], atol=1e-4)


def test_a_killed_worker_is_restarted_and_the_outputs_stay_whole(session, tmp_path):
    root = _copy(session, tmp_path / "s")
    killed = {}

    def on_pose(pf, _latency):
        if pf.frame == 15 and not killed:
            proc = runner.workers[0]
            killed["pid"] = proc.pid
            os.kill(proc.pid, signal.SIGKILL)

    runner = LiveRunner(root, _lossless(), on_pose=on_pose)
    summary = runner.run()
    assert killed and runner.stats.worker_restarts == 1
    assert summary.counts.get("worker_restarts") == 1
    assert any("restarted" in w for w in summary.warnings)
    cols, joints = read_csv(root / "output" / "joints3d.csv")
    # every frame is there once, in order, each row whole (the restarted worker resumed
    # where its cameras were)
    np.testing.assert_array_equal(joints[:, 0], np.arange(45))
    assert np.isfinite(joints[:, 2:]).mean() > 0.95
    ref = _reference_joints(root)
    # before the kill the poses are the undisturbed ones
    np.testing.assert_allclose(joints[:15, 2:].reshape(15, -1, 3), ref[:15], atol=2e-5)
    # after it the restarted 2DPMs start afresh; the poses come back to the undisturbed
    # ones within a few centimetres
    err = np.linalg.norm(joints[25:, 2:].reshape(20, -1, 3) - ref[25:], axis=-1)
    assert np.nanmedian(err) < 0.03
    _, b3 = read_csv(root / "output" / "blobs3d.csv")
    np.testing.assert_array_equal(b3[:, 0], np.arange(45))


def test_a_camera_that_ends_early_leaves_the_others_going(session, tmp_path):
    root = _copy(session, tmp_path / "s")
    cam = sorted(p.name for p in (root / "videos").iterdir())[1]
    for png in sorted((root / "videos" / cam).glob("*.png"))[20:]:
        png.unlink()
    runner = LiveRunner(root, _lossless(max_ahead=3))
    summary = runner.run()
    ended = [w for w in summary.warnings if "ended" in w]
    assert len(ended) == 1 and cam in ended[0]
    assert summary.counts.get(f"ended_early:{cam}") == 1
    _, joints = read_csv(root / "output" / "joints3d.csv")
    np.testing.assert_array_equal(joints[:, 0], np.arange(45))  # the others went on to the end
    _, b3 = read_csv(root / "output" / "blobs3d.csv")
    cols = read_csv(root / "output" / "blobs3d.csv")[0]
    mask = b3[:, cols.index("head_viewmask")].astype(int)
    c = sorted(p.name for p in (root / "videos").iterdir()).index(cam)
    assert not np.any(mask[25:] & (1 << c))  # its rays are gone after it ended


def test_sigterm_closes_every_output(session, tmp_path):
    root = _copy(session, tmp_path / "s")
    env = {k: v for k, v in os.environ.items() if k != "BLOBMOCAP_STRICT"}
    proc = subprocess.Popen([sys.executable, "-m", "blobmocap.cli", "live", str(root), "--publish", "none"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    joints = root / "output" / "joints3d.csv"
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        if joints.exists() and len(joints.read_text().splitlines()) > 10:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    lines = joints.read_text().splitlines()
    assert 10 < len(lines) <= 46
    assert all(len(ln.split(",")) == len(lines[0].split(",")) for ln in lines)
    info = json.loads((root / "output" / "summary.json").read_text())
    assert any("SIGTERM" in w for w in info["warnings"])
    assert info["frames"] == len(lines) - 1
    assert (root / "output" / "motion.c3d").stat().st_size > 0
    assert (root / "output" / "motion.bvh").read_text().count("\n") > 10


def test_a_live_camera_that_fails_is_warned_about_and_the_others_go_on(session, tmp_path):
    """Live devices through OpenCV: camera 0 an image sequence (OpenCV reads it as a
    device), camera 1 a device index that does not exist: one warning, the run goes on."""
    root = _copy(session, tmp_path / "s")
    names = sorted(p.name for p in (root / "videos").iterdir())
    devices = {names[0]: str(root / "videos" / names[0] / "%06d.png"), names[1]: 99}
    runner = LiveRunner(root, LiveConfig(devices=devices, smooth=True, publish=None, status=False, max_frames=15))
    summary = runner.run()
    assert runner.stats.frame_sets == 15
    # (camera 0's file, read as a device, ends and is reopened: it may be "lost" too)
    lost = [w for w in summary.warnings if "camera lost" in w and w.startswith(names[1])]
    assert len(lost) == 1
    _, b2 = read_csv(root / "output" / "blobs2d.csv")
    assert len(b2) >= 15


def test_live_streams_the_pose_over_vmc(session, tmp_path):
    """--vmc: every frame's bones reach an OSC receiver on loopback."""
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import ThreadingOSCUDPServer

    root = _copy(session, tmp_path / "s")
    bones: list[tuple] = []
    disp = Dispatcher()
    disp.map("/VMC/Ext/Bone/Pos", lambda addr, *args: bones.append(args))
    server = ThreadingOSCUDPServer(("127.0.0.1", 0), disp)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        runner = LiveRunner(root, _lossless(max_ahead=3, vmc=("127.0.0.1", server.server_address[1]), max_frames=20))
        runner.run()
        time.sleep(0.3)
    finally:
        server.shutdown()
    names = {b[0] for b in bones}
    assert {"Hips", "LeftUpperLeg", "RightLowerArm", "Head"} <= names
    assert all(len(b) == 8 and isinstance(b[0], str) for b in bones)
    assert len(bones) >= 10 * len(names)  # most frames arrived (UDP on loopback)
