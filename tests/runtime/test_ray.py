"""The live graph on a Ray cluster (runtime/ray_runner.py), on a real two-node cluster of
this machine (a head and a second node, each a raylet with its own object store and
workers), every node on 127.0.0.1:

* the same joints as the local runner, each camera's chain on the node declaring it;
* every listener the cluster opened is on loopback (``ss -ltnp``);
* a node that dies mid-run: the head goes on with the other cameras, says which left,
  and takes them back when the node rejoins;
* a head killed mid-run leaves whole outputs, up to the last frame written;
* ``process --ray`` runs sessions as tasks and writes what ``process`` writes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from blobmocap.runtime.loopback_cluster import loopback_env  # noqa: E402

loopback_env()  # before ray is imported: Ray reads it once, at import
pytest.importorskip("ray", reason="ray[default] is in the test extras; pip install -e '.[test]'")

from blobmocap.cli import main  # noqa: E402
from blobmocap.runtime.live import LiveConfig, LiveRunner  # noqa: E402

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """A 1.5 s, 4-camera session (cam0..cam3) as PNG frames."""
    out = tmp_path_factory.mktemp("ray") / "base"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "1.5", "--images", "--quiet",
                 "--seed", "1"]) == 0
    return out


@pytest.fixture(scope="module")
def cluster():
    """The head declares cam0 and cam1, a second node cam2 and cam3."""
    from blobmocap.runtime.loopback_cluster import LoopbackCluster

    before = _listeners()
    cl = LoopbackCluster(head_cameras=["cam0", "cam1"], node_cameras=[["cam2", "cam3"]])
    cl.listeners_before = before
    yield cl
    cl.shutdown()


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("output"))
    return dst


def _lossless(**kw) -> LiveConfig:
    base = dict(realtime=False, lossless=True, max_ahead=1, smooth=False, publish=None, status=False)
    base.update(kw)
    return LiveConfig(**base)


def _listeners() -> list[tuple[str, int]]:
    """(local address, pid) of every listening TCP socket, from ``ss -ltnp``."""
    out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) < 4:
            continue
        for pid in re.findall(r"pid=(\d+)", line) or ["0"]:
            rows.append((parts[3], int(pid)))
    return rows


def _descendants(pid: int) -> set[int]:
    import psutil  # a dependency of ray

    return {p.pid for p in psutil.Process(pid).children(recursive=True)} | {pid}


def _on_loopback(address: str) -> bool:
    host = address.rsplit(":", 1)[0].strip("[]")
    return host in ("127.0.0.1", "::1", "::ffff:127.0.0.1") or host.startswith("127.")


def test_ray_gives_the_joints_of_the_local_runner_with_each_camera_on_its_node(session, cluster, tmp_path):
    local = _copy(session, tmp_path / "local")
    LiveRunner(local, _lossless()).run()
    remote = _copy(session, tmp_path / "ray")
    seen = {}

    def on_pose(out, latency_ms):
        if out.frame == 10:  # the cluster and its actors are all up: every listener is open
            seen["listeners"] = _listeners()

    from blobmocap.runtime.ray_runner import RayLiveRunner

    summary = RayLiveRunner(remote, _lossless(ray=cluster.address), on_pose=on_pose).run()
    # the same joints, byte for byte, and the same outputs
    assert (remote / "output" / "joints3d.csv").read_bytes() == (local / "output" / "joints3d.csv").read_bytes()
    for name in ("blobs2d.csv", "blobs3d.csv", "pose.csv", "motion.trc", "motion.bvh", "motion.c3d"):
        assert (remote / "output" / name).stat().st_size > 0, name
    info = json.loads((remote / "output" / "summary.json").read_text())
    assert info["live"]["runner"] == "ray" and info["live"]["frame_sets"] == 45
    assert not summary.warnings
    # each camera ran on the node declaring camera:NAME
    import ray

    nodes = {n["NodeID"]: n["Resources"] for n in ray.nodes() if n["Alive"]}
    for cam, node_id in info["live"]["placement"].items():
        assert nodes[node_id].get(f"camera:{cam}", 0) > 0, (cam, node_id)
    assert len(set(info["live"]["placement"].values())) == 2
    # every listener this test's processes opened (the cluster's raylets, GCS, workers,
    # the driver) is on loopback
    ours = _descendants(os.getpid())
    opened = [(a, p) for a, p in seen["listeners"] if p in ours and (a, p) not in cluster.listeners_before]
    assert len(opened) >= 6, opened  # GCS, 2 raylets (2 ports each), object managers, workers
    assert all(_on_loopback(a) for a, _ in opened), [x for x in opened if not _on_loopback(x[0])]


def test_a_node_that_dies_leaves_the_run_and_its_cameras_come_back_when_it_rejoins(session, cluster, tmp_path):
    """Paced replay (memory source, looped): the second node is killed mid-run; the head
    goes on with cam0 and cam1, says cam2 and cam3 left, and takes them back once a node
    declaring them joins again."""
    from blobmocap.runtime.ray_runner import RayLiveRunner

    root = _copy(session, tmp_path / "s")
    cfg = LiveConfig(realtime=True, lossless=False, source="memory", loops=60, smooth=False, publish=None,
                     status=False, ray=cluster.address)
    state = {"killed_at": None, "alone": 0, "back_at": None, "after": 0, "views_after": set()}
    runner = RayLiveRunner(root, cfg)

    def on_pose(out, latency_ms):
        views = {c for c, v in enumerate(out.perceived.views) if v is not None}
        if state["killed_at"] is None and out.frame >= 20:
            state["killed_at"] = out.frame
            cluster.remove_node(cluster.nodes[0])
        elif state["killed_at"] is not None and state["back_at"] is None:
            gone = any("left the run" in w for w in runner.summary.warnings)
            if gone and views == {0, 1}:
                state["alone"] += 1
                if state["alone"] == 30:
                    # the node rejoins (Ray starts a node from the main thread only, so
                    # the head waits here the few seconds that takes)
                    cluster.nodes[0] = cluster.add_node(["cam2", "cam3"])
            if any("back in the run" in w for w in runner.summary.warnings) and {2, 3} <= views:
                state["back_at"] = out.frame
        elif state["back_at"] is not None:
            state["after"] += 1
            state["views_after"] |= views
            if state["after"] >= 30:
                runner._request_stop()

    runner.on_pose = on_pose
    guard = threading.Timer(150.0, runner._request_stop)  # never hang the suite
    guard.start()
    try:
        summary = runner.run()
    finally:
        guard.cancel()
    left = [w for w in summary.warnings if "left the run" in w]
    back = [w for w in summary.warnings if "back in the run" in w]
    assert left and "cam2, cam3" in left[0], summary.warnings
    assert back and "cam2, cam3" in back[0], summary.warnings
    assert state["alone"] >= 30  # the head went on with the cameras it still had
    assert state["back_at"] is not None and state["views_after"] == {0, 1, 2, 3}
    info = json.loads((root / "output" / "summary.json").read_text())
    assert info["counts"].get("camera_nodes_lost") == 1


def test_a_killed_head_leaves_every_output_whole_up_to_its_last_frame(session, cluster, tmp_path):
    root = _copy(session, tmp_path / "s")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "blobmocap.cli", "live", str(root), "--ray", cluster.address,
                             "--publish", "none", "--quiet"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)
    joints = root / "output" / "joints3d.csv"
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and proc.poll() is None:
            if joints.exists() and len(joints.read_text().splitlines()) > 15:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    from blobmocap.io.csvio import read_csv

    for name in ("joints3d.csv", "blobs3d.csv", "pose.csv"):
        cols, rows = read_csv(root / "output" / name)  # every row whole: it parses
        assert rows.shape[0] >= 15 and rows.shape[1] == len(cols), name
    n = read_csv(joints)[1].shape[0]
    frames = read_csv(root / "output" / "blobs3d.csv")[1][:, 0]
    assert abs(len(frames) - n) <= 1  # flushed together, frame by frame


def test_process_runs_sessions_as_ray_tasks(session, cluster, tmp_path, capsys):
    a, b = _copy(session, tmp_path / "a"), _copy(session, tmp_path / "b")
    local = _copy(session, tmp_path / "local")
    assert main(["process", str(local), "--quiet"]) == 0
    assert main(["process", str(a), str(b), "--ray", cluster.address, "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert printed.count("processed 45 frames") == 3
    for root in (a, b):
        assert (root / "output" / "joints3d.csv").read_bytes() == (local / "output" / "joints3d.csv").read_bytes()


def test_a_ray_address_nobody_answers_is_one_line_and_exit_2(session, tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    root = _copy(session, tmp_path / "s")
    assert main(["live", str(root), "--ray", f"127.0.0.1:{port}", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--ray 127.0.0.1:{port}" in err[0] and "no Ray cluster answers" in err[0]


def test_process_on_ray_reports_a_bad_session_as_one_line_and_exit_2(session, cluster, tmp_path, capsys):
    bad = tmp_path / "empty"
    bad.mkdir()
    assert main(["process", str(bad), "--ray", cluster.address, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "calibration.toml" in err[0] and "not found" in err[0]
