"""Benchmark: throughput of ``process`` on a 4-camera 640x480 session (issue 3 item 9).

Target: >= 250 frame-sets/s through the stages (StageGraph.process: Track2D x C,
Fuse3D, Associate, PoseStage), video decode EXCLUDED, on one core. The decode and the
whole ``process_session`` (decode, stages and writing the outputs) are timed too.

What it does:

1. renders a session with ``blobmocap synth`` (in-process, the shipped demo clip, 4 s,
   4 cameras) into a temporary folder, or reuses ``--session DIR`` (rendered there when
   DIR has no calibration.toml yet);
2. decodes every frame of every camera into memory (PyAV, ``io.video.iter_frames``),
   timed on its own;
3. times ``StageGraph.process`` over all frame-sets from memory (a fresh pipeline per
   repeat; the median of ``--repeats``), then once more with every stage's ``process``
   wrapped in a timer for the per-stage split (Track2D per camera summed, the three
   Fuse3D, Associate, PoseStage; "other" is the wiring between them);
4. times ``process_session`` (decode + stages + CSV/BVH/TRC/C3D writing), which writes
   DIR/output/ (of a reused session too); its fixed set-up (reading the calibration,
   learning the colour LUT and the background models: ``load_pipeline_inputs``) is
   timed on its own and reported beside it.

Single core: OMP / OpenBLAS / MKL / numexpr threads are set to 1 in the environment
before numpy is imported, ``cv2.setNumThreads(1)``, and the process is pinned to one CPU
(``os.sched_setaffinity``, Linux; ``--no-pin`` to skip) so that PyAV's decoder threads
share that core too. Prints the figures and writes bench/results/process_speed.json.

``--kernel numpy`` runs every stage that has a ``kernel`` setting (Track2D, Associate,
Fuse3D) on its numpy reference path instead of its numba kernels, to show the gain side
by side (the same results; the JSON records which ran, under "kernel").

    .venv/bin/python bench/process_speed.py [--session DIR] [--seconds 4] [--repeats 3] [--kernel numba|numpy]
"""

from __future__ import annotations

import os

# Before numpy / cv2 are imported: their thread pools read these once.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
TARGET_FPS = 250.0


def _render(session: Path, clip: Path, seconds: float, cameras: int) -> None:
    from blobmocap.cli import main as cli_main  # noqa: PLC0415

    rc = cli_main(["synth", "--bvh", str(clip), "--out", str(session), "--cameras", str(cameras),
                   "--seconds", str(seconds), "--quiet"])
    if rc != 0:
        raise SystemExit(f"process_speed: synth failed (exit code {rc})")


def _decode_all(sources, n_frames: int) -> list[list[np.ndarray]]:
    """frames[f][c]: every frame of every camera, in memory."""
    from blobmocap.io.video import iter_frames  # noqa: PLC0415

    per_cam = []
    for p in sources:
        frames = []
        for img in iter_frames(p):
            frames.append(img)
            if len(frames) == n_frames:
                break
        per_cam.append(frames)
    return [list(fs) for fs in zip(*per_cam)]


def _open_pipeline(inputs, height_m: float, kernel: str):
    from blobmocap.body.model import BodyDims  # noqa: PLC0415
    from blobmocap.runtime.graph import GraphSettings, StageGraph  # noqa: PLC0415

    _, rig, _, _, _, lut, backgrounds = inputs
    return StageGraph().open(rig, lut, backgrounds, BodyDims.from_height(height_m), height_m, GraphSettings(kernel=kernel))


def _run(pipe, frames, fps: float) -> float:
    t0 = time.perf_counter()
    for f, images in enumerate(frames):
        pipe.process(f, int(round(f * 1e6 / fps)), images)
    return time.perf_counter() - t0


class _Timer:
    """Wraps ``obj.process`` and, where it has one, ``obj.process_stacked`` (Fuse3D's
    entry point for camera-first arrays, which the pipeline calls) and sums their time
    (an instance attribute shadows the method)."""

    def __init__(self, obj) -> None:
        self.seconds = 0.0
        for name in ("process", "process_stacked"):
            if hasattr(obj, name):
                setattr(obj, name, self._timed(getattr(obj, name)))

    def _timed(self, inner):
        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                self.seconds += time.perf_counter() - t0

        return timed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", type=Path, default=None,
                    help="session folder to reuse (rendered there first when it has no calibration.toml); "
                         "default: a temporary render, removed afterwards")
    ap.add_argument("--clip", type=Path, default=DEMO, help="BVH clip to render (default: the shipped demo walk)")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds to render (default: 4)")
    ap.add_argument("--cameras", type=int, default=4, help="cameras to render (default: 4)")
    ap.add_argument("--repeats", type=int, default=3, help="timed repeats; medians are reported (default: 3)")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the process to one CPU")
    ap.add_argument("--kernel", choices=("numba", "numpy"), default="numba",
                    help="the stages' kernel setting: numba (default) or the numpy reference paths")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "process_speed.json",
                    help="result file (default: bench/results/process_speed.json)")
    args = ap.parse_args()

    cv2.setNumThreads(1)
    pinned = None
    if not args.no_pin and hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        pinned = cpu

    from blobmocap.io.session import read_session_info  # noqa: PLC0415
    from blobmocap.runtime.offline import ProcessConfig, RunSummary, load_pipeline_inputs, process_session  # noqa: PLC0415

    tmp = None
    if args.session is None:
        tmp = Path(tempfile.mkdtemp(prefix="blobmocap-process-speed-"))
        session = tmp / "session"
    else:
        session = args.session
    try:
        if not (session / "calibration.toml").exists():
            t0 = time.perf_counter()
            _render(session, args.clip, args.seconds, args.cameras)
            print(f"rendered {session} in {time.perf_counter() - t0:.1f} s")
        setup_s = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            inputs = load_pipeline_inputs(session, RunSummary())
            setup_s.append(time.perf_counter() - t0)
        paths, rig, info, sources, n_frames, lut, backgrounds = inputs
        height = info.height_m or 1.70
        fps = info.fps
        size = rig[0].size

        # -- decode ------------------------------------------------------------------
        decode_s = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            frames = _decode_all(sources, n_frames)
            decode_s.append(time.perf_counter() - t0)
        n = len(frames)

        # -- stages, from memory -------------------------------------------------------
        pipe = _open_pipeline(inputs, height, args.kernel)
        _run(pipe, frames[: min(10, n)], fps)  # warm-up (imports, first allocations)
        pipe.close()
        stage_s = []
        windowed = 0.0
        for _ in range(args.repeats):
            pipe = _open_pipeline(inputs, height, args.kernel)
            stage_s.append(_run(pipe, frames, fps))
            trackers = [node.tracker for node in pipe.cameras]
            windowed = sum(getattr(t, "windowed", 0) for t in trackers) / (n * len(trackers))
            pipe.close()

        # -- per stage (instrumented runs) ---------------------------------------------
        split_runs = []
        for _ in range(args.repeats):
            pipe = _open_pipeline(inputs, height, args.kernel)
            timers = {
                "track2d": [_Timer(node.tracker) for node in pipe.cameras],
                "fuse3d_labels": [_Timer(pipe.head.associate.fuse_labels)],
                "associate": [_Timer(pipe.head.associate.associate)],
                "fuse3d_blobs_and_cuffs": [_Timer(pipe.head.fuse.fuse)],
                "pose": [_Timer(pipe.head.pose.stage)],
            }
            total = _run(pipe, frames, fps)
            pipe.close()
            split = {k: sum(t.seconds for t in ts) for k, ts in timers.items()}
            split["other"] = total - sum(split.values())
            split_runs.append(split)
        per_stage_ms = {k: 1000 * statistics.median(r[k] for r in split_runs) / n for k in split_runs[0]}

        # -- the whole process_session ---------------------------------------------------
        session_s = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            process_session(session, ProcessConfig(progress=False, kernel=args.kernel))
            session_s.append(time.perf_counter() - t0)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    med_stage = statistics.median(stage_s)
    med_decode = statistics.median(decode_s)
    med_session = statistics.median(session_s)
    med_setup = statistics.median(setup_s)
    fps_stages = n / med_stage
    result = {
        "benchmark": "process_speed",
        "session": None if tmp is not None else str(session),
        "clip": args.clip.name if tmp is not None else read_session_info(session).__dict__.get("source"),
        "cameras": len(rig),
        "image_size": [size.width, size.height],
        "frame_sets": n,
        "repeats": args.repeats,
        "kernel": args.kernel,
        "single_core": {"pinned_cpu": pinned, "cv2_threads": cv2.getNumThreads(), "omp_openblas_threads": 1},
        "stages_s": stage_s,
        "decode_s": decode_s,
        "process_session_s": session_s,
        "setup_s": setup_s,
        "track2d_windowed_fraction": windowed,
        "frame_sets_per_s": {
            "stages_excluding_decode": fps_stages,
            "stages_plus_decode": n / (med_stage + med_decode),
            "decode_only": n / med_decode,
            "process_session": n / med_session,
            "process_session_without_setup": n / (med_session - med_setup),
        },
        "ms_per_frame_set": {
            "stages": 1000 * med_stage / n,
            "decode": 1000 * med_decode / n,
            "process_session": 1000 * med_session / n,
            "process_session_without_setup": 1000 * (med_session - med_setup) / n,
            "per_stage": per_stage_ms,
        },
        "target_frame_sets_per_s": TARGET_FPS,
        "meets_target": fps_stages >= TARGET_FPS,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count(),
                    "numpy": np.__version__, "opencv": cv2.__version__},
    }
    fs = result["frame_sets_per_s"]
    print(f"process speed: {len(rig)} cameras {size.width}x{size.height}, {n} frame-sets, median of {args.repeats}, "
          f"one core{'' if pinned is not None else ' (not pinned)'}, {args.kernel} kernels")
    print(f"  stages (decode excluded): {fs['stages_excluding_decode']:7.1f} frame-sets/s "
          f"({1000 * med_stage / n:.2f} ms each; target >= {TARGET_FPS:g}: {'met' if result['meets_target'] else 'NOT met'})")
    print(f"  decode only:              {fs['decode_only']:7.1f} frame-sets/s ({1000 * med_decode / n:.2f} ms each)")
    print(f"  stages + decode:          {fs['stages_plus_decode']:7.1f} frame-sets/s")
    print(f"  process_session (all):    {fs['process_session']:7.1f} frame-sets/s ({1000 * med_session / n:.2f} ms each; "
          f"{med_setup:.2f} s of it set-up, without it {fs['process_session_without_setup']:.1f} frame-sets/s)")
    print(f"  Track2D found the foreground in its window on {100 * windowed:.0f} % of views")
    print("  per stage, ms per frame-set:")
    for k, v in per_stage_ms.items():
        print(f"    {k:<14} {v:6.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
