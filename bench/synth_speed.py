"""Benchmark: how long the studio takes to render a 10-second 4-camera session.

Target (issue 2): under a minute on the 2-core development machine, videos included.
Prints the figures and writes bench/results/synth_speed.json.

    .venv/bin/python bench/synth_speed.py [--seconds 10] [--cameras 4]
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from blobmocap.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
SHARED_CLIP = ROOT.parent / "shared" / "data" / "cmu_mocap" / "bvh" / "131_02.bvh"  # 10.4 s walk


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", type=Path, default=SHARED_CLIP if SHARED_CLIP.exists() else DEMO,
                    help="BVH clip (default: CMU 131_02 from ../shared, else the 6 s demo clip)")
    ap.add_argument("--seconds", type=float, default=None, help="seconds of motion per run (default: 10, or the clip's length)")
    ap.add_argument("--target-seconds", type=float, default=10.0, help="session length the target is for (default: 10)")
    ap.add_argument("--cameras", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3, help="runs; the median is reported (default: 3)")
    args = ap.parse_args()
    if args.seconds is None:
        args.seconds = 10.0 if args.clip == SHARED_CLIP else 6.0
    walls = []
    for _ in range(args.repeats):
        out = Path(tempfile.mkdtemp(prefix="blobmocap-bench-"))
        t0 = time.perf_counter()
        rc = cli_main(["synth", "--bvh", str(args.clip), "--out", str(out), "--cameras", str(args.cameras), "--seconds", str(args.seconds), "--quiet"])
        walls.append(time.perf_counter() - t0)
        shutil.rmtree(out, ignore_errors=True)
        if rc != 0:
            return rc
    walls.sort()
    med = walls[len(walls) // 2]
    frames = round(args.seconds * 30)
    per_frameset = med / frames
    projected = per_frameset * args.target_seconds * 30
    result = {
        "benchmark": "synth_speed",
        "clip": args.clip.name,
        "cameras": args.cameras,
        "seconds_rendered": args.seconds,
        "runs_s": walls,
        "median_s": med,
        "ms_per_frameset": per_frameset * 1000,
        "projected_s_for_target": projected,
        "target_seconds": args.target_seconds,
        "target_s": 60.0,
        "meets_target": projected < 60.0,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": __import__("os").cpu_count()},
    }
    print(f"synth: {args.cameras} cameras, {args.seconds:g} s of motion: median {med:.1f} s over {args.repeats} runs "
          f"({per_frameset * 1000:.0f} ms per frame-set) -> {projected:.1f} s for {args.target_seconds:g} s (target < 60 s)")
    res = ROOT / "bench" / "results"
    res.mkdir(parents=True, exist_ok=True)
    (res / "synth_speed.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {res / 'synth_speed.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
