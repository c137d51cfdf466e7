"""Benchmark: the live pipeline's throughput and latency, with its peers side by side
(issue 12, deliverable 8): ``blobmocap bench pipeline``.

For each camera count (``--cameras 4 8 16``; default 4 only, the quick run) and each source
(``--source memory mp4``; default memory):

1. **a synthetic session**: ``synth`` of the shipped real walk (CMU 131_01, 640x480 H.264,
   30 fps, ``--seconds`` of it, 6 s = the whole clip by default), rendered once into
   ``--work`` (default ``~/.cache/blobmocap/bench``) and reused while its settings match
   (``bench-render.json`` in the session; a render is written under ``*.partial`` and
   renamed when complete);
2. **unpaced throughput**: the live runner (runtime/live.py, ``--runner local``: camera
   chains in worker processes, the head in this one) as fast as it goes, every frame
   processed (``realtime=False, lossless=True``; no outputs, no publisher, One-Euro
   smoothing on, as live), over ``--frame-sets`` frame-sets (default 360). ``memory``:
   the workers decode the videos before the clock starts and replay them ``loops`` times
   (the walk restarts at each loop: the trackers re-initialise, as after a lost subject);
   ``mp4``: the workers decode the files as they go (decode included), the run repeated
   until enough frame-sets are in. frame-sets/s = frame-sets / the runner's loop time
   (``LiveStats.seconds``: set-up, i.e. starting the workers, loading numba's cached kernels
   and the memory preload, is excluded and reported on its own as ``setup_s``);
3. **paced at the session's 30 fps** for ``--paced-seconds`` (default 10; the same
   source, looped or repeated): the capture -> pose latency of every frame-set (from the
   frame's capture time to the pose leaving the head; ``latency_ms`` p50 / p95 / max)
   and the frame-sets dropped by latest-wins (``dropped``), with the runner's defaults
   otherwise (``deadline_s`` 0.03, one worker per CPU at most one per camera unless
   ``--workers``).

Then, unless ``--no-peers``, the peers on the same inputs (benchmarks/peers.py): the 3-D
fusion against aniposelib's per-frame ``CameraGroup.triangulate`` on the 4-camera
session's rig (the studio's 4-camera rig of that seed when 4 is not measured), and the
analytic IK against scipy's ``least_squares`` on the same chain and goals; it prints both
ratios.

Targets (issue 12; this 2-core machine): 4 cameras >= 500 frame-sets/s unpaced from
memory, >= 150 from mp4 (decode included), paced latency p95 <= 10 ms (either source);
16 cameras >= 60 frame-sets/s (read as unpaced from memory); fusion >= 30x faster than
aniposelib at equal or lower error; IK >= 100x faster than the numerical one. Each is
printed as met / NOT met with the shortfall. The per-stage medians come from the runner
(``LiveStats.stage_ms``): ``track2d`` per camera and frame (in the workers), the head's
nodes per frame-set; ``head`` is their sum, and the ceilings those imply are printed
beside the measured rate (the head alone: 1000 / head ms; the workers: 1000 / (track2d ms x
cameras / workers); neither counts decode, the copy into the rings or the pipes).

**CPU accounting** (:class:`CpuProbe`, Linux): on a shared machine the rates above say as
much about the neighbours as about us, so each measurement also records the CPU time the
head and the workers spent per frame-set in its steady part (from the 5th pose on), the
share of a core the head got, and the machine's idle, steal (a VM's host) and other
processes' share meanwhile; ``cpu_bound_fps`` is what those CPU costs alone would allow on
free cores (the head serial, the total spread over the CPUs): an estimate, printed as
one, beside the measured rate.

``--json FILE`` writes everything: per (cameras, source) an entry with ``cameras``,
``runner``, ``source``, ``unpaced_fps``, ``latency_ms`` {p50, p95, max}, ``dropped`` and the
details, the peers' dicts, the ratios, the machine (CPUs, load average, versions) and the
targets with their verdicts. Exit code 0 (a missed target is a figure, not an error); 2 on
bad arguments.

    blobmocap bench pipeline                                   # 4 cameras, memory, peers
    blobmocap bench pipeline --cameras 4 8 16 --source memory mp4 --json bench/results/pipeline.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

#: --runner choices: "ray" runs the Ray runner on a two-node loopback cluster beside the local one.
RUNNERS = ("local", "ray")
SOURCES = ("memory", "mp4")
DEFAULT_CAMERAS = (4,)
DEFAULT_SOURCES = ("memory",)
CLIP_NAME = "cmu_131_01_walk_30fps.bvh"
#: The session's rendered settings; a session is reused while they match.
RENDER_MARK = "bench-render.json"
#: The rig the fusion peer runs on (issue 12: "the same rig as the 4-camera session").
PEER_CAMERAS = 4
#: The camera chain's node in LiveStats.stage_ms (in the workers); every other node is the head's.
CAMERA_NODES = ("track2d",)


@dataclass(frozen=True)
class Target:
    """One of the issue's targets: ``metric op value`` for ``cameras`` (and ``source``,
    None = either)."""

    metric: str  # "unpaced_fps" or "latency_p95_ms"
    op: str  # ">=" or "<="
    value: float
    cameras: int
    source: str | None = None
    runner: str = "local"

    def label(self) -> str:
        what = {"unpaced_fps": "unpaced frame-sets/s", "latency_p95_ms": "paced latency p95 ms"}[self.metric]
        where = f"{self.runner}, {self.cameras} cameras" + (f", {self.source}" if self.source else "")
        return f"{where}: {what} {self.op} {self.value:g}"

    def applies(self, entry: dict) -> bool:
        return (entry["cameras"] == self.cameras and self.source in (None, entry["source"])
                and entry["runner"] == self.runner)

    def verdict(self, value: float | None) -> dict:
        """``met`` and the shortfall (``off_by``: how far from the target, a fraction of it)."""
        if value is None or not math.isfinite(value):
            return {"target": self.label(), "value": None, "met": False, "off_by": None}
        met = value >= self.value if self.op == ">=" else value <= self.value
        off = 0.0 if met else abs(value - self.value) / self.value
        return {"target": self.label(), "value": float(value), "met": bool(met), "off_by": round(off, 4)}


TARGETS = (
    Target("unpaced_fps", ">=", 500.0, 4, "memory"),
    Target("unpaced_fps", ">=", 150.0, 4, "mp4"),
    Target("latency_p95_ms", "<=", 10.0, 4),
    Target("unpaced_fps", ">=", 60.0, 16, "memory"),
    # issue 15: the camera chains on a two-node cluster (here both nodes on this machine)
    Target("latency_p95_ms", "<=", 20.0, 4, runner="ray"),
    Target("unpaced_fps", ">=", 60.0, 16, "memory", runner="ray"),
)


# --------------------------------------------------------------------------- arguments
def _count(text: str) -> int:
    from blobmocap.cli import _positive_int  # noqa: PLC0415  (the CLI's one parser of counts)

    return _positive_int(text)


def _seconds(text: str) -> float:
    from blobmocap.cli import _positive_float  # noqa: PLC0415

    return _positive_float(text)


def default_work_dir() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "blobmocap" / "bench"


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``blobmocap bench pipeline`` (also ``python -m blobmocap.benchmarks.pipeline``)."""
    p.add_argument("--cameras", type=_count, nargs="+", action="extend", metavar="N",
                   help="camera counts to measure, e.g. --cameras 4 8 16 (or the flag repeated; default: 4)")
    p.add_argument("--runner", choices=RUNNERS, default="local",
                   help="local = worker processes on this machine; ray = also the Ray runner on a two-node "
                        "cluster of this machine (every node on 127.0.0.1, the cameras split between the nodes), "
                        "measured beside the local runner (default: local)")
    p.add_argument("--source", choices=SOURCES, nargs="+", action="extend",
                   help="where the frames come from: memory (decoded before the clock starts) and/or mp4 "
                        "(decoded as they come); e.g. --source memory mp4 (default: memory)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write every figure to FILE (default: none)")
    p.add_argument("--frame-sets", type=_count, default=360,
                   help="frame-sets of each unpaced measurement (default: 360)")
    p.add_argument("--paced-seconds", type=_seconds, default=10.0,
                   help="seconds of each paced (30 fps) latency measurement (default: 10)")
    p.add_argument("--seconds", type=_seconds, default=6.0,
                   help="seconds of the walk rendered per session (default: 6, the whole clip: 180 frames)")
    p.add_argument("--seed", type=int, default=0, help="seed of the studio's camera placement and noise (default: 0)")
    p.add_argument("--workers", type=_count, default=None,
                   help="worker processes for the camera chains (default: the runner's, one per CPU, at most one "
                        "per camera)")
    p.add_argument("--work", type=Path, default=None,
                   help="folder of the rendered sessions, reused between runs (default: ~/.cache/blobmocap/bench)")
    p.add_argument("--no-peers", action="store_true", help="skip the fusion and IK peer comparisons (default: run them)")
    p.add_argument("--peer-frames", type=_count, default=None,
                   help="frames of the peer comparisons (default: 300 fusion frames, 200 IK frames)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


# --------------------------------------------------------------------------- sessions
def _log(args, text: str) -> None:
    if not args.quiet:
        sys.stderr.write(f"blobmocap bench: {text}\n")
        sys.stderr.flush()


def session_for(work: Path, cameras: int, seconds: float, seed: int, *, quiet: bool = True) -> tuple[Path, float]:
    """The synthetic session of ``cameras`` cameras (the shipped walk, ``seconds`` of it):
    reused from ``work`` when its settings match, else rendered. Returns its folder and
    the render's seconds (0 when reused)."""
    from importlib import resources  # noqa: PLC0415

    from blobmocap.body.retarget import load_motion  # noqa: PLC0415
    from blobmocap.studio.synth import SynthConfig, synth_session  # noqa: PLC0415

    import blobmocap  # noqa: PLC0415

    want = {"clip": CLIP_NAME, "cameras": int(cameras), "seconds": float(seconds), "seed": int(seed),
            "fps": 30.0, "height_m": 1.70, "blobmocap": getattr(blobmocap, "__version__", "0")}
    root = Path(work) / f"walk_{cameras}cam_{seconds:g}s_seed{seed}"
    mark = root / RENDER_MARK
    if mark.is_file():
        try:
            if json.loads(mark.read_text()).get("settings") == want:
                return root, 0.0
        except (OSError, ValueError):
            pass
    t0 = time.perf_counter()
    partial = root.with_name(root.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    partial.parent.mkdir(parents=True, exist_ok=True)
    with resources.as_file(resources.files("blobmocap") / "data" / CLIP_NAME) as bvh:
        motion = load_motion(Path(bvh), height_m=want["height_m"]).resample(want["fps"])
    motion = motion.window(0.0, seconds)
    cfg = SynthConfig(n_cameras=cameras, seed=seed, fps=want["fps"], height_m=want["height_m"])
    summary = synth_session(motion.joints, partial, cfg, source=CLIP_NAME, progress=not quiet)
    (partial / RENDER_MARK).write_text(json.dumps({"settings": want, "frames": int(summary["frames"])}, indent=1) + "\n")
    shutil.rmtree(root, ignore_errors=True)
    partial.rename(root)
    return root, time.perf_counter() - t0


def session_frames(root: Path) -> int:
    return int(json.loads((Path(root) / RENDER_MARK).read_text())["frames"])


# --------------------------------------------------------------------------- measuring
class CpuProbe:
    """CPU time spent by the head (this process) and by the camera workers (its children),
    and the machine's idle and steal time, between the ``skip``-th pose of a run and its
    last one sampled (every ``every`` poses): what a frame-set costs, whatever else the
    machine runs. Linux (/proc); on other systems it measures nothing. Pass it as the
    runner's ``on_pose``."""

    def __init__(self, skip: int = 5, every: int = 8) -> None:
        self.skip, self.every = skip, every
        self.count = 0
        self.first = self.last = None
        self._tck = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def _children(self) -> dict[int, float]:
        import multiprocessing as mp  # noqa: PLC0415

        out = {}
        for proc in mp.active_children():
            try:
                with open(f"/proc/{proc.pid}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
                out[proc.pid] = (int(f[11]) + int(f[12])) / self._tck  # utime + stime
            except (OSError, IndexError, ValueError):
                pass
        return out

    def _machine(self) -> tuple[float, float, float] | None:
        try:
            with open("/proc/stat") as fh:
                v = [int(x) for x in fh.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        # user nice system idle iowait irq softirq steal ...: idle + iowait, steal, all
        return (v[3] + v[4]) / self._tck, (v[7] if len(v) > 7 else 0) / self._tck, sum(v[:8]) / self._tck

    def _snap(self) -> tuple:
        return (self.count, time.perf_counter(), time.process_time(), self._children(), self._machine())

    def __call__(self, _pose_frame=None, _latency_ms=None) -> None:
        self.count += 1
        if self.count == self.skip:
            self.first = self._snap()
        elif self.count > self.skip and self.count % self.every == 0:
            self.last = self._snap()

    def totals(self) -> dict | None:
        """frame_sets, seconds, head_cpu_s, workers_cpu_s, idle_s, steal_s, machine_s of the
        window (None when it is too short or nothing could be read)."""
        if self.first is None or self.last is None or not self.first[3]:
            return None
        (n0, w0, h0, c0, m0), (n1, w1, h1, c1, m1) = self.first, self.last
        common = [pid for pid in c1 if pid in c0]
        out = {"frame_sets": n1 - n0, "seconds": w1 - w0, "head_cpu_s": h1 - h0,
               "workers_cpu_s": sum(c1[pid] - c0[pid] for pid in common), "workers": len(common)}
        if m0 is not None and m1 is not None:
            out.update(idle_s=m1[0] - m0[0], steal_s=m1[1] - m0[1], machine_s=m1[2] - m0[2])
        return out


def cpu_report(totals: list[dict]) -> dict | None:
    """The pooled :meth:`CpuProbe.totals` of a measurement's runs: CPU ms per frame-set
    (head, all workers), the fraction of a core each side used, and the machine's idle and
    steal fractions (of all its CPUs) meanwhile; ``cpu_bound_fps``: the rate the CPU costs
    alone would allow on ``cpus`` free cores (the head's share serial, the rest in
    parallel): an estimate for a machine that runs nothing else, not a measurement."""
    totals = [t for t in totals if t and t["frame_sets"] > 0 and t["seconds"] > 0]
    if not totals:
        return None
    n = sum(t["frame_sets"] for t in totals)
    sec = sum(t["seconds"] for t in totals)
    head, workers = sum(t["head_cpu_s"] for t in totals), sum(t["workers_cpu_s"] for t in totals)
    head_ms, workers_ms = 1000.0 * head / n, 1000.0 * workers / n
    cpus = os.cpu_count() or 1
    out = {"frame_sets": n, "seconds": round(sec, 3),
           "head_ms_per_frame_set": round(head_ms, 3), "workers_ms_per_frame_set": round(workers_ms, 3),
           "head_core_fraction": round(head / sec, 3), "workers_core_fraction": round(workers / sec, 3),
           "cpu_bound_fps": round(min(1000.0 / head_ms if head_ms > 0 else math.inf,
                                      1000.0 * cpus / (head_ms + workers_ms)), 1) if head_ms + workers_ms > 0 else None}
    if all("machine_s" in t for t in totals):
        ms = sum(t["machine_s"] for t in totals)
        if ms > 0:
            out["machine_idle_fraction"] = round(sum(t["idle_s"] for t in totals) / ms, 3)
            out["machine_steal_fraction"] = round(sum(t["steal_s"] for t in totals) / ms, 3)
            # the rest of the machine's busy time: other processes
            ours = (head + workers) / ms
            out["others_fraction"] = round(max(0.0, 1.0 - out["machine_idle_fraction"]
                                               - out["machine_steal_fraction"] - ours), 3)
            out["ours_fraction"] = round(ours, 3)
    return out


class _Merged:
    """LiveStats of several runs of the same setting, pooled."""

    def __init__(self) -> None:
        self.runs = 0
        self.frame_sets = 0
        self.seconds = 0.0
        self.wall_s = 0.0
        self.dropped = 0
        self.late_views = 0
        self.stale_views = 0
        self.worker_restarts = 0
        self.latency_ms: list[float] = []
        self.stage_ms: dict[str, list[float]] = {}
        self.warnings: list[str] = []
        self.cpu: list[dict] = []

    def add(self, summary, stats, wall_s: float, cpu: dict | None = None) -> None:
        self.runs += 1
        if cpu is not None:
            self.cpu.append(cpu)
        self.frame_sets += stats.frame_sets
        self.seconds += stats.seconds
        self.wall_s += wall_s
        self.dropped += stats.dropped
        self.late_views += stats.late_views
        self.stale_views += stats.stale_views
        self.worker_restarts += stats.worker_restarts
        self.latency_ms.extend(stats.latency_ms)
        for k, v in stats.stage_ms.items():
            self.stage_ms.setdefault(k, []).extend(v)
        self.warnings.extend(w for w in getattr(summary, "warnings", []) if w not in self.warnings)

    def fps(self) -> float:
        return self.frame_sets / self.seconds if self.seconds > 0 else 0.0

    def latency(self) -> dict:
        import numpy as np  # noqa: PLC0415

        lat = np.asarray(self.latency_ms, dtype=float)
        if lat.size == 0:
            return {"p50": None, "p95": None, "max": None}
        return {"p50": round(float(np.percentile(lat, 50)), 3), "p95": round(float(np.percentile(lat, 95)), 3),
                "max": round(float(lat.max()), 3)}

    def stage_medians(self) -> dict:
        import numpy as np  # noqa: PLC0415

        return {k: round(float(np.median(v)), 4) for k, v in self.stage_ms.items() if v}

    def stage_tails(self) -> dict:
        """Per node: p95 and max ms (a slow call is what a latency's tail is made of)."""
        import numpy as np  # noqa: PLC0415

        return {k: {"p95": round(float(np.percentile(v, 95)), 4), "max": round(float(np.max(v)), 4)}
                for k, v in self.stage_ms.items() if v}


def _live_config(source: str, *, paced: bool, loops: int, max_frames: int | None, workers: int | None,
                 ray: str | None = None):
    from blobmocap.runtime.live import LiveConfig  # noqa: PLC0415

    return LiveConfig(source="memory" if source == "memory" else "files", realtime=paced, lossless=not paced,
                      outputs=False, publish=None, status=False, smooth=True, loops=loops, max_frames=max_frames,
                      workers=workers, ray=ray)


def measure(root: Path, source: str, frame_sets: int, *, paced: bool, workers: int | None = None,
            runner: str = "local", ray_address: str | None = None) -> _Merged:
    """``frame_sets`` frame-sets of session ``root`` through the live runner, unpaced
    (lossless) or paced at the session's rate: one looped run from memory, as many runs
    of the files as it takes from mp4. ``runner="ray"``: the Ray runner on the cluster at
    ``ray_address``."""
    if runner not in RUNNERS:
        raise ValueError(f"runner: expected one of {RUNNERS}, got {runner!r}")
    if runner == "ray" and ray_address is None:
        raise ValueError("runner 'ray' needs ray_address")
    from blobmocap.runtime.live import run_live  # noqa: PLC0415

    n = session_frames(root)
    merged = _Merged()
    if source == "memory":
        plan = [(math.ceil(frame_sets / n), frame_sets)]
    else:
        runs = math.ceil(frame_sets / n)
        plan = [(1, None)] * (runs - 1) + [(1, frame_sets - (runs - 1) * n)]
    for loops, max_frames in plan:
        cfg = _live_config(source, paced=paced, loops=loops, max_frames=max_frames, workers=workers,
                           ray=ray_address if runner == "ray" else None)
        probe = CpuProbe()
        t0 = time.perf_counter()
        summary, stats = run_live(root, cfg, on_pose=probe)
        merged.add(summary, stats, time.perf_counter() - t0, probe.totals())
    return merged


def _ceilings(stages: dict, cameras: int, workers: int) -> dict:
    """frame-sets/s the per-stage medians allow: the head alone, the workers alone."""
    head = sum(v for k, v in stages.items() if k not in CAMERA_NODES)
    track = stages.get("track2d")
    return {
        "head_ms": round(head, 4),
        "head_bound_fps": round(1000.0 / head, 1) if head > 0 else None,
        "workers_bound_fps": round(1000.0 / (track * cameras / workers), 1) if track else None,
    }


def bench_entry(root: Path, cameras: int, source: str, args, runner: str = "local",
                ray_address: str | None = None) -> dict:
    """The figures of one (cameras, source, runner): unpaced, then paced."""
    workers = args.workers or min(cameras, os.cpu_count() or 1)
    workers = max(1, min(workers, cameras))
    where = f"{cameras} cameras, {source}, {runner}"
    _log(args, f"{where}: unpaced, {args.frame_sets} frame-sets ...")
    un = measure(root, source, args.frame_sets, paced=False, workers=args.workers, runner=runner,
                 ray_address=ray_address)
    fps = 30.0
    paced_frames = max(1, round(args.paced_seconds * fps))
    _log(args, f"{where}: {un.fps():.1f} frame-sets/s; paced at {fps:g} fps, {paced_frames} frames ...")
    pa = measure(root, source, paced_frames, paced=True, workers=args.workers, runner=runner, ray_address=ray_address)
    un_stages, pa_stages = un.stage_medians(), pa.stage_medians()
    entry = {
        "cameras": int(cameras),
        "runner": runner,
        "source": source,
        "unpaced_fps": round(un.fps(), 2),
        "latency_ms": pa.latency(),
        "dropped": int(pa.dropped),
        "workers": workers,
        "session": str(root),
        "session_frames": session_frames(root),
        "image_size": [640, 480],
        "unpaced": {
            "frame_sets": un.frame_sets, "seconds": round(un.seconds, 3), "runs": un.runs,
            "setup_s": round(un.wall_s - un.seconds, 2), "late_views": un.late_views,
            "worker_restarts": un.worker_restarts,
            # queueing in a lossless run, not the live latency: for reference only
            "latency_ms": un.latency(),
            "stage_ms_median": un_stages,
            "stage_ms_tail": un.stage_tails(),
            "ceilings": _ceilings(un_stages, cameras, workers),
            "cpu": cpu_report(un.cpu),
        },
        "paced": {
            "fps": fps, "frame_sets": pa.frame_sets, "seconds": round(pa.seconds, 3), "runs": pa.runs,
            "achieved_fps": round(pa.fps(), 2), "dropped": pa.dropped,
            "dropped_fraction": round(pa.dropped / max(1, pa.dropped + pa.frame_sets), 4),
            "late_views": pa.late_views, "stale_views": pa.stale_views, "worker_restarts": pa.worker_restarts,
            "setup_s": round(pa.wall_s - pa.seconds, 2), "stage_ms_median": pa_stages,
            "stage_ms_tail": pa.stage_tails(),
            "cpu": cpu_report(pa.cpu),
        },
        "warnings": un.warnings + [w for w in pa.warnings if w not in un.warnings],
    }
    entry["targets"] = [t.verdict(entry["unpaced_fps"] if t.metric == "unpaced_fps" else entry["latency_ms"]["p95"])
                        for t in TARGETS if t.applies(entry)]
    return entry


def failed_entry(cameras: int, source: str, args, exc: BaseException, runner: str = "local") -> dict:
    """The entry of a setting the runner could not run: no figures, the error, and its
    targets NOT met."""
    entry = {"cameras": int(cameras), "runner": runner, "source": source, "unpaced_fps": None,
             "latency_ms": {"p50": None, "p95": None, "max": None}, "dropped": None,
             "error": f"{type(exc).__name__}: {exc}".splitlines()[0]}
    entry["targets"] = [t.verdict(None) for t in TARGETS if t.applies(entry)]
    return entry


def machine_info() -> dict:
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    info = {"cpu_count": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
            "opencv": cv2.__version__, "platform": platform.platform()}
    try:
        info["cpus_usable"] = len(os.sched_getaffinity(0))
    except AttributeError:
        pass
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    for mod in ("numba", "av", "scipy"):
        try:
            info[mod] = __import__(mod).__version__
        except ImportError:
            info[mod] = None
    try:
        info["loadavg_at_start"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


def run_peers(entries_rigs: dict, args) -> dict:
    """The fusion and IK peers (benchmarks/peers.py) on the 4-camera rig."""
    from blobmocap.benchmarks.peers import fusion_vs_aniposelib, ik_vs_numerical  # noqa: PLC0415
    from blobmocap.calib.rig import Rig, load_rig  # noqa: PLC0415
    from blobmocap.studio.cameras import studio_cameras  # noqa: PLC0415

    if PEER_CAMERAS in entries_rigs:
        root = entries_rigs[PEER_CAMERAS]
        rig, where = load_rig(root / "calibration.toml"), f"the {PEER_CAMERAS}-camera session's ({root})"
    else:
        rig = Rig(tuple(studio_cameras(PEER_CAMERAS, seed=args.seed)))
        where = f"the studio's {PEER_CAMERAS}-camera rig, seed {args.seed}"
    _log(args, f"peers: fusion vs aniposelib on {where} rig ...")
    fusion = fusion_vs_aniposelib(rig, args.peer_frames or 300, args.seed)
    fusion["rig"] = where
    _log(args, "peers: analytic IK vs least_squares ...")
    ik = ik_vs_numerical(args.peer_frames or 200, args.seed)
    return {"fusion_vs_aniposelib": fusion, "ik_vs_numerical": ik}


# --------------------------------------------------------------------------- report
def _f(x, digits: int = 1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _verdict_text(v: dict) -> str:
    if v["met"]:
        return "met"
    if v["value"] is None:
        return "NOT met (no figure)"
    return f"NOT met ({100 * v['off_by']:.0f} % off)"


#: The CPU rows of the report: label, key of cpu_report's dict, scale, digits.
_CPU_ROWS = (
    ("head CPU ms/frame-set", "head_ms_per_frame_set", 1.0, 2),
    ("workers CPU ms/f-set", "workers_ms_per_frame_set", 1.0, 2),
    ("head: % of a core", "head_core_fraction", 100.0, 0),
    ("machine: ours %", "ours_fraction", 100.0, 0),
    ("machine: others %", "others_fraction", 100.0, 0),
    ("machine: idle %", "machine_idle_fraction", 100.0, 0),
    ("machine: steal %", "machine_steal_fraction", 100.0, 0),
    ("CPU-bound fps (est.)", "cpu_bound_fps", 1.0, 0),
)


def format_report(doc: dict) -> str:
    m = doc["machine"]
    rows = [f"blobmocap bench pipeline: runner {doc['runner']}, {m['cpu_count']} CPUs"
            + (f" ({m['cpu_model']})" if m.get("cpu_model") else "")
            + f", load {m.get('loadavg_at_start', '?')} at start; synthetic 640x480, 30 fps walk", ""]
    rows.append(f"{'cameras':>7} {'source':<7} {'runner':<6} {'workers':>7} {'unpaced fps':>11}   "
                f"{'paced 30 fps: p50':>17} {'p95':>6} {'max ms':>7} {'dropped':>9} {'late views':>10}")
    ran = [e for e in doc["results"] if "error" not in e]
    for e in doc["results"]:
        if "error" in e:
            rows.append(f"{e['cameras']:>7} {e['source']:<7} {e['runner']:<6} FAILED: {e['error']}")
            continue
        lat, pa = e["latency_ms"], e["paced"]
        rows.append(f"{e['cameras']:>7} {e['source']:<7} {e['runner']:<6} {e['workers']:>7} {e['unpaced_fps']:>11.1f}   "
                    f"{_f(lat['p50'], 2):>17} {_f(lat['p95'], 2):>6} {_f(lat['max'], 2):>7} "
                    f"{str(e['dropped']) + '/' + str(pa['frame_sets'] + pa['dropped']):>9} {pa['late_views']:>10}")
    if ran:
        rows += ["", "per-stage ms, median of the unpaced run (track2d per camera and frame, in the workers; the head's "
                 "nodes per frame-set)"]
        stages = []
        for e in ran:
            stages += [k for k in e["unpaced"]["stage_ms_median"] if k not in stages]
        cols = [f"{e['cameras']}/{e['source']}" + ("/ray" if e["runner"] == "ray" else "") for e in ran]
        rows.append(f"  {'stage':<22}" + "".join(f"{c:>12}" for c in cols))
        for k in stages:
            rows.append(f"  {k:<22}" + "".join(f"{_f(e['unpaced']['stage_ms_median'].get(k), 3):>12}"
                                               for e in ran))
        for label, key, d in (("head (sum)", "head_ms", 3), ("head-bound fps", "head_bound_fps", 0),
                              ("workers-bound fps", "workers_bound_fps", 0)):
            rows.append(f"  {label:<22}" + "".join(f"{_f(e['unpaced']['ceilings'][key], d):>12}" for e in ran))
        rows.append(f"  {'measured fps':<22}" + "".join(f"{e['unpaced_fps']:>12.0f}" for e in ran))
        rows.append("  CPU, measured (whatever else the machine runs):")
        for label, key, scale, digits in _CPU_ROWS:
            vals = [(e["unpaced"].get("cpu") or {}).get(key) for e in ran]
            rows.append(f"  {label:<22}" + "".join(f"{_f(None if v is None else scale * v, digits):>12}" for v in vals))
        rows.append(f"  {'set-up s (excluded)':<22}" + "".join(f"{e['unpaced']['setup_s'] / e['unpaced']['runs']:>12.1f}"
                                                          for e in ran))
    verdicts = [v for e in doc["results"] for v in e["targets"]]
    if verdicts:
        rows += ["", "targets"]
        for v in verdicts:
            rows.append(f"  {v['target']:<52} {_f(v['value'], 2):>9}  {_verdict_text(v)}")
    peers = doc.get("peers")
    if peers:
        from blobmocap.benchmarks.peers import format_table  # noqa: PLC0415

        rows += ["", "peers, side by side on the same inputs", format_table(peers["fusion_vs_aniposelib"],
                                                                             peers["ik_vs_numerical"])]
        r = doc["ratios"]
        fus = ("aniposelib not installed" if r["fusion"] is None
               else f"{r['fusion']:.1f}x faster than aniposelib (target >= 30x at equal or lower error: "
                    f"{'met' if r['fusion_pass'] else 'NOT met'})")
        rows += ["", f"ratios: fusion {fus}; IK {r['ik']:.1f}x faster than least_squares (target >= 100x: "
                     f"{'met' if r['ik_pass'] else 'NOT met'})"]
    for e in ran:
        for w in e["warnings"]:
            rows.append(f"warning ({e['cameras']}/{e['source']}): {w}")
    return "\n".join(rows)


def _run_entries(args, cameras, sources, runners, work, results: list, roots: dict, cluster) -> None:
    """Every (cameras, source, runner) entry into ``results``; the sessions into ``roots``."""
    for n in cameras:
        t0 = time.perf_counter()
        _log(args, f"{n} cameras: session in {work} ...")
        root, render_s = session_for(work, n, args.seconds, args.seed, quiet=args.quiet)
        if render_s:
            _log(args, f"{n} cameras: rendered in {render_s:.0f} s")
        roots[n] = root
        for source in sources:
            for runner in runners:
                try:
                    entry = bench_entry(root, n, source, args, runner,
                                        cluster.address if cluster is not None else None)
                except Exception as exc:  # noqa: BLE001 - one failed setting is a figure too; the others go on
                    if os.environ.get("BLOBMOCAP_STRICT") == "1":
                        raise
                    entry = failed_entry(n, source, args, exc, runner)
                    _log(args, f"{n} cameras, {source}, {runner}: FAILED: {entry['error']}")
                entry["render_s"] = round(render_s, 1)
                results.append(entry)
        _log(args, f"{n} cameras: done in {time.perf_counter() - t0:.0f} s")


def run(args) -> int:
    """``blobmocap bench pipeline`` with parsed ``args`` (:func:`add_arguments`)."""
    cameras = list(dict.fromkeys(args.cameras or DEFAULT_CAMERAS))
    sources = list(dict.fromkeys(args.source or DEFAULT_SOURCES))
    work = args.work or default_work_dir()
    doc: dict = {"benchmark": "pipeline", "runner": args.runner, "machine": machine_info(),
                 "settings": {"cameras": cameras, "sources": sources, "frame_sets": args.frame_sets,
                              "paced_seconds": args.paced_seconds, "paced_fps": 30.0, "seconds": args.seconds,
                              "seed": args.seed, "workers": args.workers, "work": str(work),
                              "clip": CLIP_NAME, "image_size": [640, 480]},
                 "targets": [t.label() for t in TARGETS]}
    results, roots = [], {}
    runners = ["local"] + (["ray"] if args.runner == "ray" else [])
    cluster = None
    if "ray" in runners:
        from blobmocap.runtime.loopback_cluster import LoopbackCluster, loopback_env  # noqa: PLC0415

        loopback_env()  # before ray is imported
        names = [f"cam{i}" for i in range(max(cameras))]
        _log(args, "starting a two-node Ray cluster on 127.0.0.1 (even cameras on the head, odd on the second node) ...")
        # one CPU each: the two nodes share this machine's cores
        cluster = LoopbackCluster(head_cameras=names[0::2], node_cameras=[names[1::2]],
                                  cpus_per_node=max(1, (os.cpu_count() or 2) // 2))
        doc["ray"] = {"nodes": 2, "address": cluster.address, "head_cameras": "even", "node_cameras": "odd"}
    try:
        _run_entries(args, cameras, sources, runners, work, results, roots, cluster)
    finally:
        if cluster is not None:
            cluster.shutdown()
    doc["results"] = results
    if not args.no_peers:
        from blobmocap.benchmarks.peers import TARGET_FUSION_RATIO, TARGET_IK_RATIO  # noqa: PLC0415

        doc["peers"] = run_peers(roots, args)
        fus, ik = doc["peers"]["fusion_vs_aniposelib"], doc["peers"]["ik_vs_numerical"]
        doc["ratios"] = {"fusion": fus.get("speed_ratio"), "fusion_pass": fus.get("pass"),
                         "fusion_target": f">= {TARGET_FUSION_RATIO:g}x at equal or lower error",
                         "ik": ik["speed_ratio"], "ik_pass": ik["pass"], "ik_target": f">= {TARGET_IK_RATIO:g}x"}
    print(format_report(doc))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m blobmocap.benchmarks.pipeline",
                                description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":  # the live runner spawns its workers: this guard is required
    sys.exit(main())
