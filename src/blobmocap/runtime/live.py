"""The live runner: the stage graph (runtime/graph.py) running concurrently on one machine,
as the seed's system ran on its PC cluster (METHOD.md §1: an ICM and a 2DPM per camera,
one 3DPM, one RRM, with a synchronisation mechanism and error handling).

    worker process 0:  source ─► ring ─► Track2D   (cameras 0, 2, ...)  ─┐  2-D blobs
    worker process 1:  source ─► ring ─► Track2D   (cameras 1, 3, ...)  ─┤  (a few kB)
                                   ▲ priors (shared memory)             ▼
    main process (the head):  match by capture time ─► Associate ─► Fuse3D ─► Predict
                              ─► BlobRules ─► PoseStage ─► Smooth ─► outputs, publisher

* **Camera chains in worker processes.** Each camera's capture and 2DPM share a process
  (the capture's images never cross a process boundary by pickling); every frame is also
  copied into that camera's shared-memory ring (``ring_slots`` images), where the head and
  the viewer read it without a copy through a pipe. Only the 2DPM's result travels to the
  head. The predictions go back the other way through one shared-memory array: a worker
  takes the newest one there, never waits for it.
* **Matching by capture time, with a deadline.** A frame-set is fused when every active
  camera has sent its view of that frame, or ``deadline_s`` after its first view arrived:
  a late or missing view is fused without (its slot None) and counted, never waited for.
* **Latest wins.** When the head falls behind, the older complete frame-sets are dropped
  and counted (``dropped``), so the pose shown is always the newest. ``lossless`` (the
  benchmark's unpaced run, a recording replayed for its outputs) processes every frame
  instead, and the workers wait when they are ``max_ahead`` frames ahead of the head.
* **Faults.** A camera whose source ends (a file that ends early) leaves the set with one
  warning; a live device that fails delivers empty frames while it is retried, and rejoins
  (one warning each way). A worker that dies is restarted, resuming where it was, and
  counted (``worker_restarts``). SIGINT and SIGTERM stop the run and close every output.
* **Outputs** are those of ``process`` (io/outputs.py), one flushed row per frame, written
  in one pass: the pose stage measures the subject over its first frames (the BVH, whose
  skeleton must be final, is written at the end; joints3d.csv, pose.csv and motion.trc as
  the frames come). Each pose is published on a ZeroMQ PUB socket (io/publish.py).

The numba kernels are compiled (or loaded from numba's cache) in every worker and in the
head before the first frame, with a message: a user never waits a silent minute.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from multiprocessing import connection, shared_memory
from pathlib import Path

import numpy as np

from blobmocap.conventions import BLOBS
from blobmocap.io.sources import monotonic_us
from blobmocap.io.summary import RunSummary
from blobmocap.runtime.graph import CAMERA_CHAIN, HEAD_CHAIN, GraphSettings, Head, open_camera_chain
from blobmocap.types import ViewFrame, ViewSet

_NB = len(BLOBS)


@dataclass(frozen=True)
class LiveConfig:
    """Settings of a live run (times in seconds).

    devices : camera name -> OpenCV device index or URL, for live cameras; None replays
        the session's own videos (the synthetic studio as a live source).
    source : "files" (decode the videos as they come) or "memory" (decode them all first,
        in the workers: the benchmark's source).
    realtime : pace the files at their frame rate (False: as fast as the pipeline goes).
    lossless : every frame processed, none dropped (workers wait for the head instead).
    workers : processes for the camera chains (default: one per CPU, at most one per camera).
    deadline_s : how long after a frame's first view the head waits for the others.
    max_ahead : frames a worker may run ahead of the head in lossless runs.
    loops : memory source only: how many times the frames are replayed.
    smooth : the One-Euro filter on the 3-D blobs and the pose (on by default live).
    publish : ZeroMQ address the poses are published on (None: no publisher).
    outputs : write SESSION/output/ (the benchmark turns it off).
    status : print the live status line on stderr.
    max_frames : stop after this many frame-sets (None: until the end of input or Ctrl-C).
    ring_slots : images kept per camera in its shared-memory ring.
    """

    devices: dict | None = None
    source: str = "files"
    realtime: bool = True
    lossless: bool = False
    workers: int | None = None
    deadline_s: float = 0.030
    max_ahead: int = 3
    loops: int = 1
    smooth: bool = True
    #: the ball the avatar kicks (stages/scene.py); ``ball_at``: where it starts, (3,) m
    scene: bool = True
    ball_at: tuple | None = None
    #: (point (3,), vel (3,), limb): put the ball where that limb will kick it
    #: (``Scene.place_for_kick``; the demo finds the kick in its session's truth)
    kick: tuple | None = None
    publish: str | None = "tcp://127.0.0.1:5557"
    #: (host, port) the pose is streamed to as the VMC protocol over OSC (io/vmc.py), or None
    vmc: tuple | None = None
    #: the web viewer (viewer/server.py): (host, port) or None; a host other than loopback
    #: gets a token, printed in the URL
    viewer: tuple | None = None
    #: seconds to wait for the first viewer to connect before the run starts (the demo)
    wait_viewer_s: float = 0.0
    #: thumbnails of the cameras' images sent to the viewer, per second (0: none)
    thumbnails_hz: float = 4.0
    outputs: bool = True
    status: bool = True
    max_frames: int | None = None
    ring_slots: int = 4
    internal_width: int = 320
    kernel: str = "numba"
    #: the camera chains on a Ray cluster at this address ("local": one on this machine,
    #: on loopback) instead of local worker processes (runtime/ray_runner.py)
    ray: str | None = None


@dataclass
class LiveStats:
    """What a live run measured: frames, drops, latency and per-stage time."""

    frame_sets: int = 0
    dropped: int = 0
    late_views: int = 0
    stale_views: int = 0
    worker_restarts: int = 0
    #: per camera, frames its paced source skipped to keep up (latest wins at the capture)
    source_dropped: dict = field(default_factory=dict)
    #: capture -> pose (published) latency of every frame-set, ms
    latency_ms: list = field(default_factory=list)
    #: per node, ms of every call (track2d: per view)
    stage_ms: dict = field(default_factory=dict)
    seconds: float = 0.0
    started: float = 0.0

    def add_stage(self, name: str, ms: float) -> None:
        self.stage_ms.setdefault(name, deque(maxlen=5000)).append(ms)

    def latency(self) -> dict:
        lat = np.asarray(self.latency_ms, dtype=float)
        if lat.size == 0:
            return {"p50": None, "p95": None, "max": None}
        return {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)), "max": float(lat.max())}

    def fps(self) -> float:
        return self.frame_sets / self.seconds if self.seconds > 0 else 0.0

    def as_dict(self) -> dict:
        return {"frame_sets": self.frame_sets, "fps": round(self.fps(), 2), "dropped": self.dropped,
                "capture_dropped": int(sum(self.source_dropped.values())),
                "late_views": self.late_views, "stale_views": self.stale_views,
                "worker_restarts": self.worker_restarts,
                "latency_ms": {k: (None if v is None else round(v, 3)) for k, v in self.latency().items()},
                "stage_ms": {k: round(float(np.median(v)), 4) for k, v in self.stage_ms.items() if v}}


# --------------------------------------------------------------------------- shared memory


class _Shared:
    """The shared-memory blocks of a run: one image ring per camera, the predictions
    (``priors``: frame number + (C, B, 2) px), and the head's progress."""

    def __init__(self, rig, slots: int, ctx) -> None:
        self.slots = slots
        self.shapes = [(slots, c.size.height, c.size.width, 3) for c in rig]
        self.rings = [shared_memory.SharedMemory(create=True, size=int(np.prod(s))) for s in self.shapes]
        self.prior_block = shared_memory.SharedMemory(create=True, size=8 * (1 + len(rig) * _NB * 2))
        self.lock = ctx.Lock()
        self.head_done = ctx.Value("q", -1, lock=False)
        self.t0_us = ctx.Value("q", 0, lock=False)  # the paced sources' common start
        self.go = ctx.Event()  # set once every worker is ready
        self.stop = ctx.Event()
        self.attach()
        self.priors[0] = -1
        self.priors[1:] = np.nan

    def __getstate__(self) -> dict:
        # to a worker: the blocks by name (SharedMemory pickles so), not the numpy views
        return {k: v for k, v in self.__dict__.items() if k not in ("images", "priors")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def attach(self) -> None:
        """The numpy views on the blocks (in the head, and in each worker once started)."""
        self.images = [np.ndarray(s, np.uint8, buffer=r.buf) for s, r in zip(self.shapes, self.rings)]
        self.priors = np.ndarray(1 + (len(self.shapes) * _NB * 2), np.float64, buffer=self.prior_block.buf)

    def put_priors(self, frame: int, priors: np.ndarray | None) -> None:
        with self.lock:
            self.priors[0] = frame
            self.priors[1:] = np.nan if priors is None else priors.ravel()

    def get_prior(self, c: int) -> tuple[int, np.ndarray | None]:
        with self.lock:
            frame = int(self.priors[0])
            block = self.priors[1:].reshape(len(self.shapes), _NB, 2)[c].copy()
        return frame, (None if frame < 0 or np.isnan(block).all() else block)

    def image(self, c: int, frame: int) -> np.ndarray:
        """Camera c's image of ``frame`` in its ring (valid until ``slots`` frames later)."""
        return self.images[c][frame % self.slots]

    def close(self) -> None:
        self.images, self.priors = [], None
        for block in (*self.rings, self.prior_block):
            block.close()
            try:
                block.unlink()
            except FileNotFoundError:
                pass


# --------------------------------------------------------------------------- workers


@dataclass(frozen=True)
class _WorkerPlan:
    """What one worker runs: cameras (indices into the rig) and where each one resumes."""

    wid: int
    cameras: tuple[int, ...]
    start_frames: tuple[int, ...]


def _make_source(inputs, cfg: LiveConfig, c: int, start_frame: int):
    """Camera c's source (not opened: its start time is set when every worker is ready)."""
    from blobmocap.io.sources import DeviceSource, FileSource, MemorySource  # noqa: PLC0415
    from blobmocap.io.video import iter_frames  # noqa: PLC0415

    cam = inputs.rig[c]
    fps = inputs.info.fps
    if cfg.devices is not None:
        return DeviceSource(cfg.devices[cam.name], cam.name, size=cam.size)
    path = inputs.videos[c]
    if cfg.source == "memory":
        images = list(iter_frames(path))
        return MemorySource(images, cam.name, fps, realtime=cfg.realtime, loops=cfg.loops, start_frame=start_frame)
    return FileSource(path, cam.name, fps, realtime=cfg.realtime, start_frame=start_frame)


def _worker(plan: _WorkerPlan, inputs, cfg: LiveConfig, settings: GraphSettings, shared: _Shared, conn,
            credits=None) -> None:
    """One worker process: the camera chains of ``plan.cameras``, until its sources end or
    the run stops. Messages to the head: ("ready", wid); ("view", c, frame, t_us, tracked,
    track_ms, connected, read_us, skipped) per frame and camera; ("end", c, reason) when a
    camera's input ends; ("warn", text)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the head handles Ctrl-C and stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import cv2  # noqa: PLC0415

    cv2.setNumThreads(1)
    shared.attach()
    parent = os.getppid()
    nodes = {c: open_camera_chain(inputs.rig, c, inputs.lut, inputs.backgrounds, settings) for c in plan.cameras}
    _warm_up(inputs, plan.cameras, settings)
    sources = {c: _make_source(inputs, cfg, c, s) for c, s in zip(plan.cameras, plan.start_frames)}
    conn.send(("ready", plan.wid))
    while not shared.go.wait(0.1):
        if shared.stop.is_set():
            return
    for c, src in sources.items():
        if hasattr(src, "t0_us"):
            src.t0_us = shared.t0_us.value
        src.open()
    warned: set[str] = set()
    try:
        active = list(plan.cameras)
        while active and not shared.stop.is_set():
            for c in due_cameras(sources, active):
                got = sources[c].read()
                if got is None:
                    active.remove(c)
                    conn.send(("end", c, "its input ended"))
                    continue
                if os.getppid() != parent:  # the head is gone: nothing to send to
                    return
                for text in getattr(sources[c], "warnings", ()):
                    if text not in warned:
                        warned.add(text)
                        conn.send(("warn", text))
                if credits is not None and c == active[0]:
                    # lossless: one credit per frame (the head returns one per frame-set it
                    # finished), so this worker runs at most max_ahead frames ahead
                    while not credits.acquire(timeout=0.1):
                        if shared.stop.is_set():
                            return
                image = got.image
                if image is not None and image.shape == shared.images[c].shape[1:]:
                    slot = shared.images[c][got.frame % shared.slots]
                    slot[...] = image
                    image = slot
                read_us = monotonic_us()
                _, prior = shared.get_prior(c)
                t0 = time.perf_counter()
                tracked = nodes[c].process(ViewFrame(got.frame, got.t_us, c, image, prior))
                ms = 1000 * (time.perf_counter() - t0)
                conn.send(("view", c, got.frame, got.t_us, tracked, ms, getattr(sources[c], "connected", True),
                           read_us, getattr(sources[c], "dropped", 0)))
    except (BrokenPipeError, EOFError):
        pass
    finally:
        for s in sources.values():
            s.close()
        for n in nodes.values():
            n.close()


def due_cameras(sources: dict, active: list) -> list:
    """The cameras to read now, in ``active``'s order: those of paced sources whose next
    frame is released within half a frame period of the earliest one (a camera already a
    frame ahead of the others waits its turn, so one loop over the cameras reads one
    frame-set and the cameras stay in phase); every camera when none is paced."""
    due = {c: getattr(sources[c], "next_due_us", lambda: None)() for c in active}
    paced = [t for t in due.values() if t is not None]
    if not paced:
        return list(active)
    first = min(paced)
    half = min(0.5e6 / sources[c].fps for c in active if due[c] is not None)
    return [c for c in active if due[c] is None or due[c] <= first + half]


def _warm_up(inputs, cameras, settings: GraphSettings) -> None:
    """Run each kernel once on a throw-away 2DPM (numba compiles on first call, or loads
    its cache); the real trackers keep no trace of it."""
    for c in cameras[:1]:
        node = open_camera_chain(inputs.rig, c, inputs.lut, inputs.backgrounds, settings)
        cam = inputs.rig[c]
        blank = np.zeros((cam.size.height, cam.size.width, 3), np.uint8)
        node.process(ViewFrame(0, 0, c, blank, None))
        node.close()


# --------------------------------------------------------------------------- the head


class LiveRunner:
    """Runs a session live: ``run()`` until the end of input, ``max_frames`` or a signal.

    ``on_pose(pose_frame, latency_ms)`` and ``on_scene(scene_frame, latency_ms)``
    (optional) are called in the head after each pose and each step of the ball, for the
    viewer, the demo and the benchmark."""

    def __init__(self, root: Path, cfg: LiveConfig = LiveConfig(), on_pose=None, on_scene=None) -> None:
        self.root = Path(root)
        self.cfg = cfg
        self.on_pose = on_pose
        self.on_scene = on_scene
        self.summary = RunSummary()
        self.stats = LiveStats()
        self._tty = sys.stderr.isatty()

    # -- set-up -----------------------------------------------------------------------
    def _open(self) -> None:
        from blobmocap.io.inputs import load_inputs  # noqa: PLC0415

        cfg = self.cfg
        self.inputs = load_inputs(self.root, self.summary, cfg.internal_width, videos=cfg.devices is None,
                                  same_length=False)
        rig = self.inputs.rig
        if cfg.devices is not None:
            missing = [n for n in cfg.devices if n not in rig.names]
            if missing:
                from blobmocap.errors import InputError  # noqa: PLC0415

                raise InputError(self.inputs.paths.calibration, f"no calibration entry for camera(s) {missing}")
        self.summary.cameras = list(rig.names)
        self.fps = self.inputs.info.fps
        self.settings = GraphSettings(fps=self.fps, internal_width=cfg.internal_width, kernel=cfg.kernel,
                                      smooth=cfg.smooth, scene=cfg.scene)
        self.cams = [c for c in range(len(rig)) if cfg.devices is None or rig[c].name in cfg.devices]
        self._open_transport()
        self.last_frame = {c: -1 for c in self.cams}  # the last frame each camera sent
        self.active = set(self.cams)
        self.connected = {c: True for c in self.cams}
        height, dims = self._subject()
        self.head = Head().open(rig, dims, height, self.settings)
        if self.head.scene is not None and cfg.ball_at is not None:
            self.head.scene.scene.reset(np.asarray(cfg.ball_at, dtype=float))
        if self.head.scene is not None and cfg.kick is not None:
            point, vel, limb = cfg.kick
            self.head.scene.scene.place_for_kick(point, vel, limb=limb)
        self._timed_head()
        self.writers = None
        if cfg.outputs:
            from blobmocap.io.outputs import PerceptionWriter, PoseWriter  # noqa: PLC0415

            out = self.inputs.paths.output
            out.mkdir(parents=True, exist_ok=True)
            # the BVH's skeleton is the subject the IK measured: known at the end (io/outputs.py)
            self.writers = (PerceptionWriter(out, self.fps, keep=False), PoseWriter(out, self.fps, bvh_at_close=True))
        self.publisher = None
        if cfg.publish:
            from blobmocap.io.publish import PosePublisher  # noqa: PLC0415

            self.publisher = PosePublisher(cfg.publish, list(rig.names))
        self.viewer = None
        if cfg.viewer is not None:
            from blobmocap.viewer.server import ViewerServer, hello_message  # noqa: PLC0415

            radius = self.head.scene.scene.config.radius_m if self.head.scene is not None else 0.11
            self.viewer = ViewerServer(cfg.viewer[0], cfg.viewer[1], scene_info=hello_message(rig, radius)).start()
            # always printed (also when quiet): with a token, the URL is the only place it is shown
            sys.stderr.write(f"blobmocap live: viewer at {self.viewer.url}\n")
        self._last_thumb = 0.0
        self.vmc = None
        if cfg.vmc is not None:
            from blobmocap.io.vmc import VmcSender  # noqa: PLC0415

            self.vmc = VmcSender(cfg.vmc[0], cfg.vmc[1], self.head.pose.stage.dims)

    def _subject(self) -> tuple:
        """The stature and BodyDims the head opens with: session.toml's height or else
        SESSION/subject.toml's (``blobmocap subject``), whose lengths replace the prior's
        (and fix the pose stage's arms: self.settings.pose); summary.json says which."""
        import dataclasses  # noqa: PLC0415

        from blobmocap.io.subject_file import read_subject  # noqa: PLC0415
        from blobmocap.runtime.subject import subject_for_run  # noqa: PLC0415

        doc = read_subject(self.inputs.paths.root)
        height, source = self.inputs.height_m, "session.toml" if self.inputs.info.height_m is not None else "default"
        if source == "default" and doc and "stature_m" in doc:
            height, source = doc["stature_m"]["value"], "subject.toml"
        dims, overrides, used = subject_for_run(height, doc)
        self.settings = dataclasses.replace(self.settings, pose=overrides)
        self.summary.subject.update({"stature_m": round(float(height), 4), "stature_from": source})
        if used:
            self.summary.subject["from_subject_toml"] = {k: v["value"] for k, v in used.items()}
        return height, dims

    # -- the transport between the camera chains and the head ------------------------
    # (the local one: worker processes and shared memory; runtime/ray_live.py overrides
    # these for camera chains on the nodes of a Ray cluster)
    def _open_transport(self) -> None:
        cfg = self.cfg
        n_workers = cfg.workers or min(len(self.cams), os.cpu_count() or 1)
        n_workers = max(1, min(n_workers, len(self.cams)))
        self.groups = [tuple(self.cams[w::n_workers]) for w in range(n_workers)]
        # spawn, not fork: the head has decoder and OpenCV threads running by now, and a
        # forked child inherits their locks (PyAV's decode then hangs in the worker)
        self.ctx = mp.get_context("spawn")
        self.shared = _Shared(self.inputs.rig, cfg.ring_slots, self.ctx)
        self.workers: list = [None] * n_workers
        self.conns: list = [None] * n_workers
        self.credits: list = [None] * n_workers

    def _describe_cameras(self) -> str:
        return f"{len(self.groups)} camera worker(s) for {len(self.cams)} camera(s)"

    def _start_cameras(self) -> None:
        """Start the camera chains; return once every one is ready for its first frame."""
        for w in range(len(self.groups)):
            self._start_worker(w, tuple(0 for _ in self.groups[w]))
        self._wait_ready()

    def _go(self, t0_us: int) -> None:
        """Every camera starts: the paced sources' frame 0 is at ``t0_us``."""
        self.shared.t0_us.value = t0_us
        self.shared.go.set()

    @property
    def t0_us(self) -> int:
        return self.shared.t0_us.value

    def _request_stop(self) -> None:
        self.shared.stop.set()

    def _stopping(self) -> bool:
        return self.shared.stop.is_set()

    def _cameras_running(self) -> bool:
        return any(c is not None for c in self.conns)

    def _receive(self, pending: dict, done: int, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the camera chains' messages and handle them; then
        look after the workers (a crashed one is restarted)."""
        live_conns = [c for c in self.conns if c is not None]
        for conn in connection.wait(live_conns, timeout=timeout_s) if live_conns else []:
            try:
                while True:
                    self._handle(conn.recv(), pending, done)
                    if not conn.poll():
                        break
            except (EOFError, OSError):
                self._lost(conn)
        self._check_workers()

    def _send_expectation(self, frame: int, nxt) -> None:
        """The predictions for the next frame, to every camera's 2DPM, after ``frame``."""
        self.shared.put_priors(nxt.frame, nxt.priors)
        self.shared.head_done.value = frame
        for credits in self.credits:
            if credits is not None:
                credits.release()

    def _thumbnails(self, frame: int) -> dict:
        """camera name -> a small JPEG of its image of ``frame`` (for the viewer)."""
        import cv2  # noqa: PLC0415

        out = {}
        for c in self.cams:
            small = cv2.resize(self.shared.image(c, frame), (160, 120), interpolation=cv2.INTER_AREA)
            ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 70])
            if ok:
                out[self.inputs.rig[c].name] = jpeg.tobytes()
        return out

    def _close_transport(self) -> None:
        self.shared.stop.set()
        for proc in self.workers:
            if proc is not None:
                proc.join(timeout=3.0)
                if proc.is_alive():
                    proc.terminate()
                    proc.join(timeout=2.0)
        for conn in self.conns:
            if conn is not None:
                conn.close()

    def _transport_info(self) -> dict:
        """What summary.json's ``live`` says about where the camera chains ran."""
        return {"runner": "local"}

    def _free_transport(self) -> None:
        """What the transport holds that outlives the process (shared memory)."""
        if getattr(self, "shared", None) is not None:
            self.shared.close()
            self.shared = None

    def _timed_head(self) -> None:
        """Each head node's ``process`` timed into the stats (per-stage ms)."""
        for name, node in self.head.nodes().items():
            inner = node.process

            def timed(packet, _inner=inner, _name=name):
                t0 = time.perf_counter()
                try:
                    return _inner(packet)
                finally:
                    self.stats.add_stage(_name, 1000 * (time.perf_counter() - t0))

            node.process = timed

    def _start_worker(self, w: int, start_frames: tuple[int, ...]) -> None:
        recv, send = self.ctx.Pipe(duplex=False)
        plan = _WorkerPlan(w, self.groups[w], start_frames)
        credits = self.ctx.Semaphore(self.cfg.max_ahead) if self.cfg.lossless else None
        self.credits[w] = credits
        proc = self.ctx.Process(target=_worker, name=f"blobmocap-cameras-{w}",
                                args=(plan, self.inputs, self.cfg, self.settings, self.shared, send, credits),
                                daemon=True)
        proc.start()
        send.close()
        self.workers[w], self.conns[w] = proc, recv

    def _wait_ready(self, timeout_s: float = 600.0) -> None:
        waiting = {self.conns[w]: w for w in range(len(self.workers))}
        t_end = time.monotonic() + timeout_s
        while waiting and time.monotonic() < t_end:
            for conn in connection.wait(list(waiting), timeout=0.5):
                try:
                    msg = conn.recv()
                except EOFError:
                    raise RuntimeError(f"camera worker {waiting[conn]} died while starting") from None
                if msg[0] == "ready":
                    del waiting[conn]
                elif msg[0] == "warn":
                    self.summary.warn(msg[1])
        if waiting:
            raise RuntimeError("camera workers did not start in time")

    # -- the run ----------------------------------------------------------------------
    def run(self) -> RunSummary:
        """Run until the end of input, ``max_frames``, or SIGINT / SIGTERM."""
        t_setup = time.perf_counter()
        try:
            self._open()
        except BaseException:
            # nothing ran: give back what was made (shared memory, sockets, the viewer)
            for name in ("publisher", "viewer", "vmc"):
                res = getattr(self, name, None)
                if res is not None:
                    (res.stop if name == "viewer" else res.close)()
            self._free_transport()
            raise
        stop = {"signal": None}

        def on_signal(signum, _frame):
            stop["signal"] = signum
            self._request_stop()

        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._say(f"starting {self._describe_cameras()}; "
                      "compiling the kernels (loaded from numba's cache after the first run) ...")
            self._warm_head()
            self._start_cameras()
            if self.viewer is not None and self.cfg.wait_viewer_s > 0 and not self.viewer.clients:
                self._say(f"waiting up to {self.cfg.wait_viewer_s:g} s for a viewer at {self.viewer.url} ...")
                t_end = time.monotonic() + self.cfg.wait_viewer_s
                while not self.viewer.clients and time.monotonic() < t_end and not self._stopping():
                    time.sleep(0.1)
            # one start time for every camera's paced source, a moment ahead of now
            self._go(monotonic_us() + 50_000)
            self._say(f"ready in {time.perf_counter() - t_setup:.1f} s; running "
                      f"({'paced at %g fps' % self.fps if self.cfg.realtime else 'unpaced'}; Ctrl-C stops)")
            self.stats.started = time.perf_counter()
            self._loop()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            if stop["signal"] is not None:
                self.summary.warn(f"stopped by {signal.Signals(stop['signal']).name}; every output closed")
            self._close()
        return self.summary

    def _warm_head(self) -> None:
        """The head's kernels compiled before the first frame: one frame of empty views
        through a throw-away head."""
        from blobmocap.body.model import BodyDims  # noqa: PLC0415

        head = Head().open(self.inputs.rig, BodyDims.from_height(self.inputs.height_m), self.inputs.height_m,
                           self.settings)
        node = open_camera_chain(self.inputs.rig, self.cams[0], self.inputs.lut, self.inputs.backgrounds, self.settings)
        cam = self.inputs.rig[self.cams[0]]
        blank = np.zeros((cam.size.height, cam.size.width, 3), np.uint8)
        views = [None] * len(self.inputs.rig)
        views[self.cams[0]] = node.process(ViewFrame(0, 0, self.cams[0], blank, None))
        per = head.perceive(ViewSet(0, 0, tuple(views), head.expectation))
        head.play(head.fit(per))
        head.close()
        node.close()

    def _say(self, text: str) -> None:
        if self.cfg.status:
            sys.stderr.write(f"blobmocap live: {text}\n")
            sys.stderr.flush()

    def _loop(self) -> None:
        cfg = self.cfg
        pending: dict[int, dict] = {}  # frame -> {"t_us", "first" (monotonic s), "views": {c: tracked}}
        done = -1
        last_status = time.monotonic()
        while not self._stopping():
            if cfg.max_frames is not None and self.stats.frame_sets >= cfg.max_frames:
                break
            if not self._cameras_running() and not pending:
                break
            self._receive(pending, done, 0.005)
            ready = self._ready_frames(pending, done)
            if ready:
                if not cfg.lossless and len(ready) > 1:
                    # latest wins: the older frame-sets are stale by now
                    for f in ready[:-1]:
                        pending.pop(f)
                        self.stats.dropped += 1
                    ready = ready[-1:]
                for f in ready:
                    if cfg.max_frames is not None and self.stats.frame_sets >= cfg.max_frames:
                        break
                    entry = pending.pop(f)
                    self._process(f, entry)
                    done = f
                    for old in [g for g in pending if g < done]:
                        pending.pop(old)
                        self.stats.dropped += 1
            if cfg.status and time.monotonic() - last_status > (0.5 if self._tty else 5.0):
                last_status = time.monotonic()
                self._status_line()
        self.stats.seconds = time.perf_counter() - self.stats.started
        if cfg.status:
            self._status_line(final=True)

    def _handle(self, msg, pending: dict, done: int) -> None:
        kind = msg[0]
        if kind == "view":
            _, c, frame, t_us, tracked, ms, connected, read_us, skipped = msg
            self.stats.source_dropped[c] = skipped
            self.last_frame[c] = max(self.last_frame[c], frame)
            if connected != self.connected[c]:
                self.connected[c] = connected
                name = self.inputs.rig[c].name
                self.summary.warn(f"{name}: camera {'back' if connected else 'lost'} at frame {frame}"
                                  + ("" if connected else "; retrying, the other cameras go on"))
            self.stats.add_stage("track2d", ms)
            # views are matched by capture time: the frame-set is the capture's slot of
            # the session's frame period since the common start (a file's frame f is slot
            # f; independent live cameras land in the slot of their grab time)
            frame = round((t_us - self.t0_us) * self.fps / 1e6)
            if frame <= done:
                self.stats.stale_views += 1
                return
            # latency from the capture: the frame's capture time (a paced file, a device),
            # or when the worker read it (unpaced files run ahead of their nominal times)
            entry = pending.setdefault(frame, {"t_us": t_us, "first": time.monotonic(), "views": {},
                                               "captured_us": {}})
            entry["captured_us"][c] = min(t_us, read_us)
            if c in entry["views"]:
                self.stats.stale_views += 1  # a camera faster than the session's rate: latest wins
            entry["views"][c] = tracked
        elif kind == "end":
            _, c, reason = msg
            if c in self.active:
                self.active.discard(c)
                if self.last_frame[c] + 1 < self._expected_frames():
                    self.summary.count(f"ended_early:{self.inputs.rig[c].name}")
                    self.summary.warn(f"{self.inputs.rig[c].name}: {reason} after frame {self.last_frame[c]}; "
                                      "the other cameras go on")
        elif kind == "warn":
            self.summary.warn(msg[1])

    def _expected_frames(self) -> int:
        """Frames a camera's input should give: a session's video length (times the memory
        source's loops), unbounded for live devices."""
        if self.cfg.devices is not None:
            return 1 << 62
        return self.inputs.n_frames * (self.cfg.loops if self.cfg.source == "memory" else 1)

    def _ready_frames(self, pending: dict, done: int) -> list[int]:
        """Frames (ascending) whose views are all in, or whose deadline has passed; in
        lossless runs only a prefix in order."""
        now = time.monotonic()
        out = []
        for f in sorted(pending):
            entry = pending[f]
            complete = self.active <= set(entry["views"])
            # lossless runs wait for every camera still running (a crashed worker's views
            # come once it is restarted); live runs fuse a late view's frame without it
            late = not self.cfg.lossless and now - entry["first"] > self.cfg.deadline_s
            if complete or late or not self.active:
                out.append(f)
            elif self.cfg.lossless:
                break
        return out

    def _process(self, frame: int, entry: dict) -> None:
        views = [None] * len(self.inputs.rig)
        for c, tracked in entry["views"].items():
            views[c] = tracked
        missing = self.active - set(entry["views"])
        if missing:
            self.stats.late_views += len(missing)
        t_us = entry["t_us"]
        per = self.head.perceive(ViewSet(frame, t_us, tuple(views), self.head.expect(frame)))
        out = self.head.fit(per)
        scene = self.head.play(out)
        if scene is not None and scene.ball.hit:
            self.summary.count("ball_hits")
        # the predictions for the next frame, to every camera's 2DPM
        self._send_expectation(frame, self.head.expectation)
        for fl in out.perceived.flags + out.flags:
            self.summary.count(fl.split(":")[0])
        if self.writers is not None:
            self.writers[0].add(per)
            self.writers[1].write(frame, out.pose)
        latency_ms = (monotonic_us() - min(entry["captured_us"].values())) / 1000.0
        if self.publisher is not None:
            self.publisher.send(out, latency_ms, scene.ball if scene is not None else None)
        if self.vmc is not None:
            self.vmc.send(out.pose, frame / self.fps)
        if self.viewer is not None and scene is not None:
            self._to_viewer(scene, latency_ms)
        self.stats.latency_ms.append(latency_ms)
        self.stats.frame_sets += 1
        self.summary.frames = self.stats.frame_sets
        if self.on_pose is not None:
            self.on_pose(out, latency_ms)
        if self.on_scene is not None and scene is not None:
            self.on_scene(scene, latency_ms)

    def _to_viewer(self, scene, latency_ms: float) -> None:
        from blobmocap.viewer.server import frame_message  # noqa: PLC0415

        st = self.stats
        fps = st.frame_sets / max(time.perf_counter() - st.started, 1e-9)
        hud = {"fps": round(fps, 1), "latency_ms": round(latency_ms, 1), "dropped": st.dropped}
        self.viewer.publish(frame_message(scene, self.inputs.rig.names, hud))
        now = time.monotonic()
        if self.cfg.thumbnails_hz > 0 and now - self._last_thumb > 1.0 / self.cfg.thumbnails_hz:
            self._last_thumb = now
            for name, jpeg in self._thumbnails(scene.frame).items():
                self.viewer.publish_thumbnail(name, jpeg)

    # -- faults -----------------------------------------------------------------------
    def _lost(self, conn) -> None:
        w = self.conns.index(conn)
        self.conns[w] = None

    def _check_workers(self) -> None:
        for w, proc in enumerate(self.workers):
            if proc is None or proc.is_alive():
                continue
            code = proc.exitcode
            conn = self.conns[w]
            if conn is not None:  # drain what it sent before it ended
                try:
                    while conn.poll():
                        msg = conn.recv()
                        if msg[0] == "end":
                            self._handle(msg, {}, 10**18)
                except (EOFError, OSError):
                    pass
            self.workers[w], self.conns[w] = None, None
            group = [c for c in self.groups[w] if c in self.active]
            if code == 0 or not group or self.shared.stop.is_set():
                continue
            # it crashed: start it again where its cameras were
            self.stats.worker_restarts += 1
            self.summary.count("worker_restarts")
            names = ", ".join(self.inputs.rig[c].name for c in group)
            self.summary.warn(f"camera worker {w} ({names}) ended with code {code}; restarted")
            self.groups[w] = tuple(group)
            self._start_worker(w, tuple(self.last_frame[c] + 1 for c in group))

    # -- status -----------------------------------------------------------------------
    def _status_line(self, final: bool = False) -> None:
        st = self.stats
        if not final:
            st.seconds = time.perf_counter() - st.started
        lat = st.latency()
        stages = " ".join(f"{k} {np.median(v):.2f}" for k, v in st.stage_ms.items() if v)
        p50 = "-" if lat["p50"] is None else f"{lat['p50']:.1f}"
        p95 = "-" if lat["p95"] is None else f"{lat['p95']:.1f}"
        line = (f"{st.frame_sets} frame-sets {st.fps():.1f} fps | ms {stages} | latency p50 {p50} p95 {p95} ms | "
                f"dropped {st.dropped} (capture {sum(st.source_dropped.values())}) late views {st.late_views}")
        if st.worker_restarts:
            line += f" | restarts {st.worker_restarts}"
        if self._tty:
            sys.stderr.write(("\r" + line + "\x1b[K") + ("\n" if final else ""))
        else:
            sys.stderr.write(f"blobmocap live: {line}\n")
        sys.stderr.flush()

    def _close(self) -> None:
        self._close_transport()
        if self.writers is not None:
            per_w, pose_w = self.writers
            per_w.close()
            pose_w.close(dims=self.head.pose.stage.dims)
        if self.publisher is not None:
            self.publisher.close()
        if self.viewer is not None:
            self.viewer.stop()
        if self.vmc is not None:
            self.vmc.close()
            if self.vmc.errors:
                self.summary.warn(f"VMC: {self.vmc.errors} frame(s) could not be sent ({self.vmc.last_error})")
        self.head.close()
        self._free_transport()
        from blobmocap.runtime.checks import warn_session  # noqa: PLC0415

        # blobs never found, the facing never measured, a stature the head contradicts, hands
        # or feet lost before a background that dims to their colour
        warn_session(self.summary, self.head.checks, self.inputs.paths.root / "session.toml", self.inputs.info.height_m,
                     self.inputs.backgrounds, self.inputs.lut)
        self.summary.live = {**self.stats.as_dict(), "cameras": len(self.cams), "workers": len(self.groups),
                             "graph": {"camera": list(CAMERA_CHAIN), "head": list(HEAD_CHAIN)},
                             **self._transport_info()}
        self.summary.seconds = self.stats.seconds
        if self.writers is not None:
            self.summary.write(self.inputs.paths.output / "summary.json")


def run_live(root: Path, cfg: LiveConfig = LiveConfig(), on_pose=None) -> tuple[RunSummary, LiveStats]:
    """Run session ``root`` live; returns the summary and the measured stats."""
    if cfg.ray is not None:
        from blobmocap.runtime.ray_runner import RayLiveRunner  # noqa: PLC0415

        runner = RayLiveRunner(root, cfg, on_pose)
    else:
        runner = LiveRunner(root, cfg, on_pose)
    summary = runner.run()
    return summary, runner.stats
