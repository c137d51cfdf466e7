"""The live graph on a Ray cluster: each camera's capture and 2DPM on the node that owns the
camera, the association, 3DPM, pose and scene on the head (METHOD.md §1: the seed spread
its ICM/2DPM modules over PCs, one per camera, with one 3DPM and RRM).

    node "cam-a" (ray start --resources '{"camera:cam_1": 1, "camera:cam_2": 1}')
        actor: source ─► Track2D (cam_1, cam_2)  ─┐  2-D blobs (a few kB per view):
    node "cam-b"                                   │  images never cross the network
        actor: source ─► Track2D (cam_3, cam_4)  ─┤
                               ▲ predictions       ▼
    head (the driver):  match by capture time ─► Associate ─► Fuse3D ─► ... ─► outputs

:class:`RayLiveRunner` is :class:`~blobmocap.runtime.live.LiveRunner` with another
transport; everything else (matching by capture time with a deadline, latest wins, the
outputs flushed per frame, the status line, the publisher, the viewer) is the local
runner's own code, so the two cannot drift apart.

* **Binding cameras to nodes.** A node owns camera ``NAME`` when it declares the custom
  resource ``camera:NAME`` (``ray start --resources '{"camera:NAME": 1}'``). The head
  groups the cameras by owning node and starts one actor per CPU of that node (at most one
  per camera), each asking for a sliver of its cameras' resources, so Ray can place it
  nowhere else. Cameras no node declares (a recording replayed) go anywhere.
* **Pull, not push.** The head keeps a ``step`` call in flight per actor; a step reads and
  tracks one frame of each of the actor's cameras, with the head's newest predictions sent
  along, and returns the local worker's own messages. Lossless runs (the benchmark, a
  replay for its outputs) keep ``max_ahead`` steps in flight and send one more per
  frame-set fused: with ``max_ahead=1`` every 2DPM gets the predictions of the frame before
  it, and the joints are exactly those of the local runner.
* **One clock.** Capture times are in the head's monotonic clock: each actor's clock
  offset is measured at start (the midpoint of the fastest of a few round trips), and its
  times converted both ways (a paced file's frame 0 is the head's ``t0_us``).
* **Faults.** An actor whose node dies (``ActorDiedError``) takes its cameras out of the
  frame-sets with one warning that names them; the head goes on with the others and starts
  a new actor asking for the same resources, which Ray places when the node rejoins; its
  cameras are taken back (another warning) from the head's next frame. Actors are owned by
  the driver: when the head dies, Ray ends them, and the outputs written so far are whole
  (flushed per frame).
* **Addresses.** ``address="local"`` starts a one-machine cluster bound to 127.0.0.1
  (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` keeps Ray's node address and every listener on
  loopback); any other address joins that cluster. Ray >= 2.61 authenticates with a token
  (``RAY_AUTH_TOKEN`` or ``~/.ray/auth_token``) that every node and the head must share.

Why not Ray Compiled Graphs: a compiled graph's topology is fixed when it is compiled,
while the head must fuse a frame-set without a late view, drop cameras whose node died
and take them back; the blobs are a few kB per view, where a plain actor call costs about
a millisecond (docs/speed.md has the measured figures).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from blobmocap.io.sources import monotonic_us
from blobmocap.runtime.graph import open_camera_chain
from blobmocap.runtime.live import LiveConfig, LiveRunner, _make_source, _warm_up, due_cameras
from blobmocap.types import ViewFrame

#: the custom resource that binds camera NAME to the node declaring it
CAMERA_RESOURCE = "camera:{}"
#: how much of a camera's resource an actor asks for (several actors may share a node's)
_RESOURCE_SLIVER = 0.001
#: a run whose cameras all left waits this long for a node to rejoin before it ends
#: (recordings; live devices wait until Ctrl-C)
REJOIN_WAIT_S = 30.0


def connect(address: str):
    """Join the Ray cluster at ``address`` ("local": start one on this machine, bound to
    127.0.0.1). Returns the ``ray`` module; a driver already connected to that cluster (or,
    for "local", to any) is reused."""
    if address == "local":
        # Ray, left alone, takes the machine's external address and listens on every
        # interface; this keeps the node address and its listeners on loopback
        from blobmocap.runtime.loopback_cluster import loopback_env  # noqa: PLC0415

        loopback_env()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    import ray  # noqa: PLC0415

    if address != "local":
        _check_reachable(address)
        if ray.is_initialized() and ray.get_runtime_context().gcs_address != address:
            ray.shutdown()  # connected elsewhere: this run asked for that cluster
    if not ray.is_initialized():
        # the actors print nothing of their own; Ray's node logs stay in its session folder
        kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address == "local":
            ray.init(address="local", num_cpus=os.cpu_count() or 1, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    return ray


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """One line and exit 2 (InputError) when nothing listens at HOST:PORT, instead of
    ray.init's minutes of retries."""
    import socket  # noqa: PLC0415

    from blobmocap.errors import InputError  # noqa: PLC0415

    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "://" in address:
        return  # a form ray.init understands and we do not (ray://..., "auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise InputError(f"--ray {address}", f"no Ray cluster answers there ({exc.strerror or exc}); start its "
                         "head with `ray start --head --port PORT` (README, 'Several machines')") from None


class CameraChains:
    """A Ray actor: the camera chains (source, Track2D) of some cameras, on their node.

    The local worker process's loop (runtime/live.py ``_worker``) cut into ``step``
    calls: the head asks, the actor reads and tracks one frame of each of its cameras."""

    def __init__(self, inputs, cfg: LiveConfig, settings, cameras: tuple[int, ...]) -> None:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        import cv2  # noqa: PLC0415

        cv2.setNumThreads(1)
        self.inputs, self.cfg, self.cameras = inputs, cfg, tuple(cameras)
        self.nodes = {c: open_camera_chain(inputs.rig, c, inputs.lut, inputs.backgrounds, settings) for c in cameras}
        _warm_up(inputs, self.cameras, settings)
        # made now (a memory source decodes its video here), opened at go()
        self.sources = {c: _make_source(inputs, cfg, c, 0) for c in self.cameras}
        self.active: list[int] = []
        self.latest: dict = {}  # camera -> (frame, image) of its newest frame, for thumbnails
        self.warned: set[str] = set()

    def hello(self) -> dict:
        import socket  # noqa: PLC0415

        import ray  # noqa: PLC0415

        return {"host": socket.gethostname(), "pid": os.getpid(), "node_id": ray.get_runtime_context().get_node_id()}

    def clock(self) -> int:
        return monotonic_us()

    def go(self, t0_us: int, start_frames: dict) -> None:
        """Open the sources; a paced file's frame 0 is at ``t0_us`` (this node's clock)."""
        for c in self.cameras:
            if start_frames.get(c, 0):  # resuming: a source that starts there
                self.sources[c].close()
                self.sources[c] = _make_source(self.inputs, self.cfg, c, int(start_frames[c]))
            src = self.sources[c]
            if hasattr(src, "t0_us"):
                src.t0_us = t0_us
            src.open()
        self.active = list(self.cameras)

    def step(self, priors: dict, thumbnails: bool = False) -> list:
        """One frame of each active camera, tracked with ``priors`` (camera -> (B, 2) px
        or None). Returns the local worker's messages: ("view", ...) per camera,
        ("end", c, reason), ("warn", text), and ("thumb", c, frame, jpeg) when asked."""
        out: list = []
        for c in due_cameras(self.sources, self.active):
            src = self.sources[c]
            got = src.read()
            if got is None:
                self.active.remove(c)
                out.append(("end", c, "its input ended"))
                continue
            for text in getattr(src, "warnings", ()):
                if text not in self.warned:
                    self.warned.add(text)
                    out.append(("warn", text))
            read_us = monotonic_us()
            t0 = time.perf_counter()
            tracked = self.nodes[c].process(ViewFrame(got.frame, got.t_us, c, got.image, priors.get(c)))
            ms = 1000 * (time.perf_counter() - t0)
            out.append(("view", c, got.frame, got.t_us, tracked, ms, getattr(src, "connected", True), read_us,
                        getattr(src, "dropped", 0)))
            if got.image is not None:
                self.latest[c] = (got.frame, got.image)
        if thumbnails:
            import cv2  # noqa: PLC0415

            for c, (frame, image) in self.latest.items():
                small = cv2.resize(image, (160, 120), interpolation=cv2.INTER_AREA)
                ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 70])
                if ok:
                    out.append(("thumb", c, frame, jpeg.tobytes()))
        return out

    def close(self) -> None:
        for s in self.sources.values():
            s.close()
        for n in self.nodes.values():
            n.close()


@dataclass
class _Group:
    """One actor's cameras, where they must run, and the actor's state at the head."""

    cameras: tuple[int, ...]
    resources: dict
    node: str  # the owning node's address, or "any"
    actor: object = None
    ready_ref: object = None  # a starting actor's hello() (None once it has answered)
    offset_us: int = 0  # head clock - actor clock
    steps: list = field(default_factory=list)  # step calls in flight, oldest first
    credits: int = 0  # lossless: steps it may still be sent
    ended: bool = False  # every camera's input ended
    node_id: str = ""  # the Ray node its actor runs on
    lost_at: float | None = None  # monotonic s when its node was lost


class RayLiveRunner(LiveRunner):
    """Runs a session live with the camera chains on a Ray cluster (``cfg.ray``: the
    cluster's address, or "local")."""

    # -- the transport ----------------------------------------------------------------
    def _open_transport(self) -> None:
        self.ray = connect(self.cfg.ray)
        self._started_ray = self.cfg.ray == "local"
        self._stop = False
        self._t0 = 0
        self._priors = None
        self._thumbs: dict = {}
        self._last_thumb_ask = 0.0
        self._groups = self._plan_groups()
        self.groups = [g.cameras for g in self._groups]  # for the summary: actors, like workers
        self._inputs_ref = self.ray.put(self.inputs)

    def _plan_groups(self) -> list[_Group]:
        """The cameras grouped by the node that declares ``camera:NAME``, one actor per
        CPU of that node; cameras no node declares share actors placed anywhere."""
        rig = self.inputs.rig
        owner: dict[int, dict] = {}
        nodes = [n for n in self.ray.nodes() if n.get("Alive")]
        for c in self.cams:
            key = CAMERA_RESOURCE.format(rig[c].name)
            for n in nodes:
                if n["Resources"].get(key, 0) > 0:
                    owner[c] = n
                    break
        groups: list[_Group] = []
        by_node: dict[str | None, list[int]] = {}  # node id (None: no node owns them) -> cameras
        for c in self.cams:
            by_node.setdefault(owner[c]["NodeID"] if c in owner else None, []).append(c)
        for node_id, cams in by_node.items():
            node = next((n for n in nodes if n["NodeID"] == node_id), None)
            if node is None:
                cpus, where = sum(n["Resources"].get("CPU", 0) for n in nodes), "any"
            else:
                cpus, where = node["Resources"].get("CPU", 1), node["NodeManagerAddress"]
            k = self.cfg.workers or int(max(1, min(len(cams), cpus)))
            k = max(1, min(k, len(cams)))
            for w in range(k):
                part = tuple(cams[w::k])
                res = {} if node is None else {CAMERA_RESOURCE.format(rig[c].name): _RESOURCE_SLIVER for c in part}
                groups.append(_Group(part, res, where))
        unbound = by_node.get(None, [])
        if unbound and owner:
            self.summary.warn("no node declares camera:" + ", camera:".join(rig[c].name for c in unbound)
                              + "; those cameras run wherever Ray places them")
        return groups

    def _describe_cameras(self) -> str:
        where = "; ".join(f"{'+'.join(self.inputs.rig[c].name for c in g.cameras)} on {g.node}" for g in self._groups)
        return f"{len(self._groups)} camera actor(s) for {len(self.cams)} camera(s) on Ray ({where})"

    def _new_actor(self, g: _Group) -> None:
        cls = self.ray.remote(CameraChains)
        opts = {"num_cpus": 0, "max_restarts": 0, "max_concurrency": 1}
        if g.resources:
            opts["resources"] = g.resources
        g.actor = cls.options(**opts).remote(self._inputs_ref, self.cfg, self.settings, g.cameras)
        g.ready_ref = g.actor.hello.remote()
        g.steps, g.ended = [], False

    def _measure_offset(self, g: _Group, tries: int = 5) -> None:
        best = None
        for _ in range(tries):
            t_send = monotonic_us()
            remote = self.ray.get(g.actor.clock.remote())
            t_recv = monotonic_us()
            if best is None or t_recv - t_send < best[0]:
                best = (t_recv - t_send, (t_send + t_recv) // 2 - remote)
        g.offset_us = int(best[1])

    def _start_cameras(self) -> None:
        for g in self._groups:
            self._new_actor(g)
        deadline = time.monotonic() + 600.0
        for g in self._groups:
            left = max(1.0, deadline - time.monotonic())
            try:
                g.node_id = self.ray.get(g.ready_ref, timeout=left)["node_id"]
            except self.ray.exceptions.GetTimeoutError:
                names = ", ".join(self.inputs.rig[c].name for c in g.cameras)
                raise RuntimeError(f"the camera actor for {names} did not start in time "
                                   f"(is the node declaring {sorted(g.resources)} up?)") from None
            g.ready_ref = None
            self._measure_offset(g)

    def _go(self, t0_us: int) -> None:
        self._t0 = t0_us
        for g in self._groups:
            self.ray.get(g.actor.go.remote(t0_us - g.offset_us, {}))
            g.credits = self.cfg.max_ahead if self.cfg.lossless else 1
            self._send_steps(g)

    @property
    def t0_us(self) -> int:
        return self._t0

    def _request_stop(self) -> None:
        self._stop = True

    def _stopping(self) -> bool:
        return self._stop

    def _cameras_running(self) -> bool:
        if any(g.steps for g in self._groups):
            return True
        # cameras whose node left: wait for it (live devices until stopped; recordings a while)
        now = time.monotonic()
        return any(g.lost_at is not None and (self.cfg.devices is not None or now - g.lost_at < REJOIN_WAIT_S)
                   for g in self._groups)

    def _priors_for(self, g: _Group) -> dict:
        out = {}
        if self._priors is not None:
            for c in g.cameras:
                block = np.asarray(self._priors[c], dtype=np.float64)
                out[c] = None if np.isnan(block).all() else block
        return out

    def _send_steps(self, g: _Group) -> None:
        while g.credits > 0 and not g.ended and g.actor is not None and g.ready_ref is None:
            g.credits -= 1
            thumbs = False
            if self.viewer is not None and self.cfg.thumbnails_hz > 0:
                now = time.monotonic()
                if now - self._last_thumb_ask > 1.0 / self.cfg.thumbnails_hz:
                    self._last_thumb_ask, thumbs = now, True
            g.steps.append(g.actor.step.remote(self._priors_for(g), thumbs))

    def _receive(self, pending: dict, done: int, timeout_s: float) -> None:
        refs = [r for g in self._groups for r in g.steps]
        refs += [g.ready_ref for g in self._groups if g.ready_ref is not None]
        if not refs:
            time.sleep(timeout_s)
            return
        ready, rest = self.ray.wait(refs, num_returns=1, timeout=timeout_s)
        if ready and rest:
            more, _ = self.ray.wait(rest, num_returns=len(rest), timeout=0)
            ready += more
        ready = set(ready)
        for g in self._groups:
            if g.ready_ref is not None and g.ready_ref in ready:
                self._check_rejoined(g, done)
            while g.steps and g.steps[0] in ready:
                ref = g.steps.pop(0)
                try:
                    msgs = self.ray.get(ref)
                except (self.ray.exceptions.RayActorError, self.ray.exceptions.ActorUnavailableError) as exc:
                    self._lost_group(g, exc)
                    break
                if not msgs:
                    g.ended = True  # every camera of it has ended (each said so once)
                for msg in msgs:
                    self._convert_clock(g, msg, pending, done)
                if not self.cfg.lossless:
                    g.credits += 1
                    self._send_steps(g)

    def _convert_clock(self, g: _Group, msg, pending: dict, done: int) -> None:
        if msg[0] == "view":
            kind, c, frame, t_us, tracked, ms, connected, read_us, skipped = msg
            msg = (kind, c, frame, t_us + g.offset_us, tracked, ms, connected, read_us + g.offset_us, skipped)
        elif msg[0] == "thumb":
            self._thumbs[self.inputs.rig[msg[1]].name] = msg[3]
            return
        self._handle(msg, pending, done)

    def _lost_group(self, g: _Group, exc: Exception) -> None:
        names = ", ".join(self.inputs.rig[c].name for c in g.cameras)
        for c in g.cameras:
            self.active.discard(c)
        self.summary.count("camera_nodes_lost")
        self.summary.warn(f"{names}: left the run (their node at {g.node} is gone: {type(exc).__name__}); "
                          "the other cameras go on, and these are taken back when the node rejoins")
        g.lost_at = time.monotonic()
        self._new_actor(g)  # pending until a node with the cameras' resources is there

    def _check_rejoined(self, g: _Group, done: int) -> None:
        try:
            g.node_id = self.ray.get(g.ready_ref)["node_id"]
        except self.ray.exceptions.RayActorError:
            self._new_actor(g)  # its node went again while it started
            return
        g.ready_ref = None
        self._measure_offset(g)
        # resume at the head's next frame (a paced file skips to the frame due now)
        start = {c: max(self.last_frame[c] + 1, done + 1) for c in g.cameras}
        self.ray.get(g.actor.go.remote(self._t0 - g.offset_us, start))
        names = ", ".join(self.inputs.rig[c].name for c in g.cameras)
        self.summary.warn(f"{names}: back in the run from frame {min(start.values())} "
                          f"(node rejoined after {time.monotonic() - g.lost_at:.1f} s)")
        g.lost_at = None
        for c in g.cameras:
            self.active.add(c)
        g.credits = self.cfg.max_ahead if self.cfg.lossless else 1
        self._send_steps(g)

    def _send_expectation(self, frame: int, nxt) -> None:
        self._priors = None if nxt.priors is None else np.array(nxt.priors, dtype=np.float64)
        if self.cfg.lossless:
            for g in self._groups:
                g.credits += 1
                self._send_steps(g)

    def _thumbnails(self, frame: int) -> dict:
        out, self._thumbs = self._thumbs, {}
        return out

    def _close_transport(self) -> None:
        self._stop = True
        for g in getattr(self, "_groups", []):
            if g.actor is None:
                continue
            try:
                if g.ready_ref is None:
                    self.ray.get(g.actor.close.remote(), timeout=5.0)
            except Exception:  # noqa: BLE001 - a node already gone: nothing to close there
                pass
            self.ray.kill(g.actor)
            g.actor = None

    def _transport_info(self) -> dict:
        rig = self.inputs.rig
        return {"runner": "ray", "ray_address": self.cfg.ray,
                "placement": {rig[c].name: g.node_id for g in self._groups for c in g.cameras}}

    def _free_transport(self) -> None:
        if getattr(self, "_started_ray", False) and getattr(self, "ray", None) is not None:
            self.ray.shutdown()
            self._started_ray = False


# --------------------------------------------------------------------------- batches


def _process_task(root: str, config):
    from blobmocap.runtime.offline import process_session  # noqa: PLC0415

    return process_session(Path(root), config)


def process_on_ray(roots, address: str, config) -> list:
    """``process`` for several sessions at once, one Ray task (one CPU) per session, on
    whichever node has a CPU free: every node must see the session folders at the same
    paths (shared storage). Returns [(root, RunSummary)] in the order given; a session whose
    input is bad raises its InputError here, as ``process`` would."""
    ray = connect(address)
    task = ray.remote(num_cpus=1, max_retries=1)(_process_task)
    refs = [task.remote(str(Path(r).resolve()), config) for r in roots]
    out = []
    try:
        for root, ref in zip(roots, refs):
            out.append((root, ray.get(ref)))
    except ray.exceptions.RayTaskError as exc:
        # the task's own exception (an InputError: one line and exit 2, as locally)
        raise (exc.cause if isinstance(exc.cause, Exception) else exc) from None
    finally:
        if address == "local":
            ray.shutdown()
    return out
