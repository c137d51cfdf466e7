"""`blobmocap demo` (what `make demo` runs): the shipped CMU kick rendered once, captured
live through the pipeline with the viewer served, the ball kicked, the accuracy printed;
a second run reuses the session."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_demo_captures_the_kick_live_and_prints_its_accuracy(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "blobmocap.cli", "demo", "--out", str(out), "--headless", "--port",
           str(_free_port()), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    for rel in ("calibration.toml", "videos/cam0.mp4", "truth/joints3d.csv", "output/joints3d.csv",
                "output/motion.bvh", "output/motion.c3d", "output/summary.json"):
        assert (out / rel).exists(), rel
    m = re.search(r"MPJPE (\d+\.\d) cm", p.stdout)
    assert m and float(m.group(1)) < 10.0, p.stdout
    assert "rendered 150 frames" in p.stderr
    # the kick lands; a run that dropped frame-sets (a loaded machine) swept the foot over
    # fewer, longer steps and may miss: it is run again (reusing the rendered session), and
    # a run that kept up must not miss
    runs = [p]
    while True:
        out_text = runs[-1].stdout
        hits = re.search(r"ball touched on (\d+) frame", out_text)
        dropped = re.search(r"dropped (\d+);", out_text)
        assert hits and dropped, out_text
        if int(hits.group(1)) >= 1:
            break
        assert int(dropped.group(1)) > 0, f"the kick missed the ball in a run that kept up:\n{out_text}"
        assert len(runs) < 3, f"the kick missed the ball in {len(runs)} runs, each dropping frame-sets:\n{out_text}"
        runs.append(subprocess.run(cmd, capture_output=True, text=True, timeout=600))
        assert runs[-1].returncode == 0, runs[-1].stderr[-3000:]
    # a second run reuses the rendered session
    p2 = subprocess.run(cmd[:-1] + ["--quiet"], capture_output=True, text=True, timeout=600)
    assert p2.returncode == 0 and "reusing the session" in p2.stderr, p2.stderr[-2000:]
