"""The stage graph, declared once: what runs on each camera and what runs on the head.

    camera c:  source ─► capture ─► Track2D (2DPM) ─┐      (one chain per camera, on the
                                  ▲                 │       worker or node that owns it)
                                  │ priors          ▼
    head:                  Predict ◄── Fuse3D ◄── Associate ◄── ViewSet (matched by t_us)
                                         │
                                         ▼
                                     BlobRules ─► PoseStage ─► Smooth ─► Scene ─► outputs

Every node has the same contract: ``open(...)`` once with the session's inputs,
``process(packet) -> packet`` per frame, ``close()``; packets are the frozen dataclasses of
``types.py`` and carry the frame's number and capture time ``t_us``. A node holds no
maths: it hands its packet's fields to a stage (``stages/``) and packs the answer. The
runners own the order, the threads and processes, the files and the clocks:

* ``runtime/offline.py``: every frame, in order, deterministic, with the offline two-pass
  refinements (the subject measured over the whole session before the IK);
* ``runtime/live.py``: the camera chains in worker processes, the head in the main
  process, views matched by capture time with a deadline, one pass (the pose stage
  measures the subject over its first frames).

A Ray runner drives the same two halves: :func:`open_camera_chain` on the node that owns a
camera, :class:`Head` on the head node.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from blobmocap.conventions import BLOBS
from blobmocap.runtime.checks import SessionChecks
from blobmocap.types import Blobs3D, Expectation, Perceived, PoseFrame, ViewFrame, ViewSet

#: The nodes in order, for documentation, the status line and the per-stage timings.
CAMERA_CHAIN = ("capture", "track2d")
HEAD_CHAIN = ("associate", "fuse3d", "predict", "blob_rules", "pose", "smooth", "scene")


@dataclass(frozen=True)
class GraphSettings:
    """Settings of the graph's nodes that a runner chooses (the stages' own settings are
    their config dataclasses).

    fps : the session's frame rate (Hz), for the stages' windows in seconds.
    internal_width : px, the 2DPM's working width (the seed's 320).
    kernel : "numba", or "numpy" for the stages' reference paths.
    use_cuffs : the fused wrist/ankle cuff points go to the IK as hints.
    smooth : a One-Euro filter on the 3-D blobs and the pose (stages/smooth.py); on by
        default live, off offline.
    scene : the ball the avatar kicks (stages/scene.py, METHOD.md §6.2).
    """

    fps: float = 30.0
    internal_width: int = 320
    kernel: str = "numba"
    use_cuffs: bool = True
    smooth: bool = False
    #: the virtual space's ball (stages/scene.py) after the pose; on in live runs
    scene: bool = False
    #: PoseConfig settings over PoseConfig.for_images's, as (name, value) pairs: what
    #: SESSION/subject.toml fixes (runtime/subject.py, ``subject_for_run``)
    pose: tuple = ()


# --------------------------------------------------------------------------- camera side


class TrackNode:
    """Camera ``c``'s 2DPM: ``ViewFrame -> Tracked2D``."""

    def open(self, camera, lut, background, settings: GraphSettings) -> "TrackNode":
        from blobmocap.stages.track2d import Track2D, Track2DConfig  # noqa: PLC0415

        cfg = Track2DConfig(internal_width=settings.internal_width, kernel=settings.kernel)
        self.camera = camera
        # where each internal pixel's ray meets the floor: where the subject's shadows can be
        floor = camera.scaled(settings.internal_width / camera.size.width).floor_points()
        self.tracker = Track2D().open(camera.name, camera.size, lut, background, cfg, fps=settings.fps, floor_xy=floor)
        return self

    def process(self, view: ViewFrame):
        return self.tracker.process(view.frame, view.t_us, view.image, view.prior)

    def close(self) -> None:
        self.tracker.close()


def open_camera_chain(rig, c: int, lut, backgrounds, settings: GraphSettings) -> TrackNode:
    """The camera side of the graph for camera ``c`` of ``rig`` (the capture itself is the
    runner's: a source from io/sources.py)."""
    cam = rig[c]
    return TrackNode().open(cam, lut, backgrounds[cam.name], settings)


# --------------------------------------------------------------------------- head side


@dataclass(frozen=True, eq=False)
class _Associated:
    """The association node's packet: the ViewSet and what the association made of it."""

    views: ViewSet
    assoc: object  # stages.associate.Associated
    flags: tuple[str, ...]


class AssociateNode:
    """``ViewSet -> _Associated``: the torso and head fused as the views label them (the
    association's reach test needs the torso, the head rule the head), left/right decided
    in 3-D (stages/associate.py), then skin at the head that is not a hand dropped
    (``associate.clear_of_head``)."""

    def open(self, rig, height_m: float, settings: GraphSettings, dims=None) -> "AssociateNode":
        """dims: the subject's BodyDims, for the reach gates (None: the stature's)."""
        from blobmocap.stages.associate import Associate, AssociateConfig, body_reach  # noqa: PLC0415
        from blobmocap.stages.fuse3d import Fuse3D, Fuse3DConfig  # noqa: PLC0415

        self.height_m = height_m
        self.fuse_labels = Fuse3D().open(rig, Fuse3DConfig(kernel=settings.kernel))
        self.associate = Associate().open(rig, height_m=height_m, config=AssociateConfig(kernel=settings.kernel),
                                         fps=settings.fps, reach_m=None if dims is None else body_reach(dims))
        self.fps = settings.fps
        return self

    def process(self, vs: ViewSet) -> _Associated:
        from blobmocap.stages.associate import clear_of_head  # noqa: PLC0415

        views = vs.views
        flags: list[str] = [fl for v in views if v is not None for fl in v.blobs.flags]
        nb2 = np.full((2, 2), np.nan)
        uv = np.array([v.blobs.uv[:2] if v is not None else nb2 for v in views])
        rel = np.array([v.blobs.reliability[:2] if v is not None else np.zeros(2) for v in views])
        labelled = self.fuse_labels.process_stacked(vs.frame, vs.t_us, uv, rel)
        assoc = self.associate.process(list(views), labelled.xyz[0], vs.expect.xyz)
        flags.extend(assoc.flags)
        assoc, at_head = clear_of_head(assoc, labelled.xyz[1], vs.expect.last, self.height_m, fps=self.fps)
        flags.extend(at_head)
        return _Associated(vs, assoc, tuple(flags))

    def close(self) -> None:
        self.fuse_labels.close()
        self.associate.close()


@dataclass(frozen=True, eq=False)
class _Fused:
    associated: _Associated
    blobs3d: Blobs3D
    cuffs3d: Blobs3D
    view_mask: np.ndarray


class FuseNode:
    """``_Associated -> _Fused``: the 3DPM (stages/fuse3d.py) on the six blobs and the four
    cuff points at once, each the least-squares point of its selected rays.

    (The seed's eq. 4 puts the point on the most reliable ray, i.e. the view with the most
    pixels; for a cuff that is often the view whose ring also caught the other leg's
    trousers: the least-squares point measured better, README "How it works".)"""

    def open(self, rig, settings: GraphSettings) -> "FuseNode":
        from blobmocap.stages.fuse3d import Fuse3D, Fuse3DConfig  # noqa: PLC0415

        self.fuse = Fuse3D().open(rig, Fuse3DConfig(kernel=settings.kernel, method="lsq"))
        return self

    def process(self, a: _Associated) -> _Fused:
        from blobmocap.geometry.rays import reliability  # noqa: PLC0415

        vs, assoc = a.views, a.assoc
        nb = len(BLOBS)
        uv = np.concatenate([assoc.uv, assoc.cuffs_uv], axis=1)
        weight = np.concatenate([assoc.reliability, reliability(assoc.cuffs_count, 2)], axis=1)
        fused = self.fuse.process_stacked(vs.frame, vs.t_us, uv, weight, vs.expect.near)
        b3 = Blobs3D(vs.frame, vs.t_us, fused.xyz[:nb], fused.views[:nb], fused.held[:nb])
        cuffs = Blobs3D(vs.frame, vs.t_us, fused.xyz[nb:], fused.views[nb:], fused.held[nb:])
        return _Fused(a, b3, cuffs, self.fuse.last_mask[:nb].copy())

    def close(self) -> None:
        self.fuse.close()


class PredictNode:
    """``_Fused -> Expectation`` for the next frame (stages/predict.py); the runner hands
    it to the next ViewSet and to every camera's 2DPM."""

    def open(self, rig) -> "PredictNode":
        from blobmocap.stages.predict import Predict  # noqa: PLC0415

        self.predict = Predict().open(rig)
        return self

    def process(self, f: _Fused) -> Expectation:
        self.predict.process(f.blobs3d, f.cuffs3d)
        return self.predict.expect()

    def expect(self, frame: int | None = None) -> Expectation:
        return self.predict.expect(frame)

    def close(self) -> None:
        self.predict.close()


class BlobRulesNode:
    """``_Fused -> Perceived``: the rules that report a lost hand or foot where a merge
    says it is (stages/blob_rules.py), for the outputs only."""

    def open(self, height_m: float, settings: GraphSettings) -> "BlobRulesNode":
        from blobmocap.stages.blob_rules import BlobRules  # noqa: PLC0415

        self.rules = BlobRules().open(height_m)
        return self

    def process(self, f: _Fused) -> Perceived:
        a = f.associated
        vs = a.views
        b3, flags = self.rules.process(f.blobs3d)
        return Perceived(vs.frame, vs.t_us, vs.views, tuple(a.assoc.blobs), b3, f.cuffs3d, a.flags + flags,
                         f.view_mask, f.blobs3d, a.assoc.relabel)

    def close(self) -> None:
        self.rules.close()


def cuff_hints(cuffs: Blobs3D) -> np.ndarray:
    """(4, 3) wrist/ankle hints for the IK: the fused cuff points, NaN where held."""
    return np.where(cuffs.held[:, None], np.nan, cuffs.xyz)


class PoseNode:
    """``Perceived -> PoseFrame``: the analytic IK (stages/pose.py)."""

    def open(self, dims, settings: GraphSettings) -> "PoseNode":
        from blobmocap.stages.pose import PoseConfig, PoseStage  # noqa: PLC0415

        # blobs and cuffs measured in images: the shirt centroid, cuffs up the limbs, the
        # subject's proportions measured from the session (see PoseConfig.for_images)
        self.stage = PoseStage().open(dims, PoseConfig.for_images(**dict(settings.pose)), fps=settings.fps)
        self.use_cuffs = settings.use_cuffs
        return self

    def process(self, p: Perceived) -> PoseFrame:
        pose = self.stage.process(p.blobs3d, cuff_hints(p.cuffs3d) if self.use_cuffs else None)
        return PoseFrame(p.frame, p.t_us, p, pose, tuple(pose.flags))

    def close(self) -> None:
        self.stage.close()


class SmoothNode:
    """``PoseFrame -> PoseFrame``: the One-Euro filter (stages/smooth.py) on the pose's
    DOFs (its joints recomputed from them, with the body the pose stage fits now) and on
    the 3-D blobs shown with it. The IK gets the unfiltered blobs: filtering both would
    add the lag twice."""

    def open(self, pose_stage, settings: GraphSettings) -> "SmoothNode":
        from blobmocap.body.ik import pose_joints  # noqa: PLC0415
        from blobmocap.stages.smooth import SmoothBlobs, SmoothPose  # noqa: PLC0415

        self.blobs = SmoothBlobs().open()
        self.pose = SmoothPose().open(lambda dofs: pose_joints(dofs, pose_stage.dims))
        return self

    def smooth_pose(self, pose):
        return self.pose.process(pose)

    def process(self, pf: PoseFrame) -> PoseFrame:
        per = dataclasses.replace(pf.perceived, blobs3d=self.blobs.process(pf.perceived.blobs3d))
        return PoseFrame(pf.frame, pf.t_us, per, self.pose.process(pf.pose), pf.flags)

    def close(self) -> None:
        self.blobs.close()
        self.pose.close()


class SceneNode:
    """``PoseFrame -> SceneFrame``: the ball the avatar kicks (stages/scene.py)."""

    def open(self, settings: GraphSettings, config=None) -> "SceneNode":
        from blobmocap.stages.scene import Scene  # noqa: PLC0415

        self.scene = Scene().open(config, fps=settings.fps)
        return self

    def process(self, pf: PoseFrame):
        return self.scene.process(pf)

    def close(self) -> None:
        self.scene.close()


class Head:
    """The head side of the graph: a ViewSet in, a Perceived (and the next frame's
    Expectation) out; then the pose. One instance per session; frames in time order."""

    def open(self, rig, dims, height_m: float, settings: GraphSettings) -> "Head":
        self.rig = rig
        self.settings = settings
        self.associate = AssociateNode().open(rig, height_m, settings, dims)
        self.fuse = FuseNode().open(rig, settings)
        self.predict = PredictNode().open(rig)
        self.rules = BlobRulesNode().open(height_m, settings)
        self.pose = PoseNode().open(dims, settings)
        self.smooth = None
        if settings.smooth:
            self.smooth = SmoothNode().open(self.pose.stage, settings)
        self.scene = SceneNode().open(settings) if settings.scene else None
        self.expectation = self.predict.expect(0)
        # what the whole run saw, for its closing warnings (runtime/checks.py)
        self.checks = SessionChecks()
        return self

    def nodes(self) -> dict[str, object]:
        """The head's nodes by name (HEAD_CHAIN), for timing and status."""
        out = {"associate": self.associate, "fuse3d": self.fuse, "predict": self.predict,
               "blob_rules": self.rules, "pose": self.pose}
        if self.smooth is not None:
            out["smooth"] = self.smooth
        if self.scene is not None:
            out["scene"] = self.scene
        return out

    def perceive(self, vs: ViewSet) -> Perceived:
        """Association, fusion, prediction of the next frame, blob rules."""
        assoc = self.associate.process(vs)
        fused = self.fuse.process(assoc)
        self.expectation = self.predict.process(fused)
        per = self.rules.process(fused)
        self.checks.add(per, assoc.assoc.facing)
        return per

    def fit(self, p: Perceived) -> PoseFrame:
        out = self.pose.process(p)
        if self.smooth is not None:
            out = self.smooth.process(out)
        return out

    def expect(self, frame: int) -> Expectation:
        """The expectation for ``frame``: the one made after the last fused frame when it is
        for this frame, else a new one (a frame was dropped between)."""
        ex = self.expectation
        return ex if ex.frame == frame else self.predict.expect(frame)

    def play(self, pf: PoseFrame):
        """The scene's step for a pose (a SceneFrame), or None without a scene."""
        return None if self.scene is None else self.scene.process(pf)

    def close(self) -> None:
        for node in (self.associate, self.fuse, self.predict, self.rules, self.pose, self.smooth, self.scene):
            if node is not None:
                node.close()


class StageGraph:
    """The whole graph in one thread, one frame-set at a time: the offline runner's
    pipeline and the deterministic reference of the live one (same stages, same order,
    every frame; each view tracked with the expectation of the frame before)."""

    def open(self, rig, lut, backgrounds, dims, height_m: float, settings: GraphSettings = GraphSettings()) -> "StageGraph":
        self.rig = rig
        self.height_m = height_m
        self.cameras = [open_camera_chain(rig, c, lut, backgrounds, settings) for c in range(len(rig))]
        self.head = Head().open(rig, dims, height_m, settings)
        return self

    @property
    def pose(self):
        """The pose stage (offline: ``calibrate`` before the second pass)."""
        return self.head.pose.stage

    def track(self, frame: int, t_us: int, images: list) -> ViewSet:
        ex = self.head.expect(frame)
        views = tuple(node.process(ViewFrame(frame, t_us, c, img, ex.prior(c)))
                      for c, (node, img) in enumerate(zip(self.cameras, images)))
        return ViewSet(frame, t_us, views, ex)

    def perceive(self, frame: int, t_us: int, images: list) -> Perceived:
        return self.head.perceive(self.track(frame, t_us, images))

    def process(self, frame: int, t_us: int, images: list) -> PoseFrame:
        """One frame-set, online (the IK measures the subject over the first frames)."""
        return self.head.fit(self.perceive(frame, t_us, images))

    def close(self) -> None:
        for node in self.cameras:
            node.close()
        self.head.close()
