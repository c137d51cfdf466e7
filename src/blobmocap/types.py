"""Frozen dataclasses exchanged by the stages (ARCHITECTURE.md "The shape of the system").

Every array documents its shape, dtype and unit. NaN means "not seen".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class ImageSize(NamedTuple):
    """Image size in pixels, height first as numpy shapes are."""

    height: int
    width: int


@dataclass(frozen=True)
class FrameSet:
    """The images of all cameras at one capture instant (the ICM's output).

    images : tuple of C arrays, each (H, W, 3) uint8 BGR; None for a view with no frame.
    """

    frame: int
    t_us: int
    images: tuple[np.ndarray | None, ...]


@dataclass(frozen=True)
class Blobs2D:
    """2-D blobs of one view (the 2DPM's output, METHOD.md §3 and §4.1).

    uv : (B, 2) float64, px in the full-resolution image (NaN = not found).
    count : (B,) int64, pixels assigned to the blob (at the tracking resolution).
    reliability : (B,) float64, R of eq. 3 in [0, 1) (0 = not usable).
    """

    frame: int
    t_us: int
    camera: str
    uv: np.ndarray
    count: np.ndarray
    reliability: np.ndarray
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class Blobs3D:
    """Fused 3-D blobs (the 3DPM's output, METHOD.md §4).

    xyz : (B, 3) float64, m, world frame (NaN = never seen).
    views : (B,) int64, number of rays used (0 = held or unseen).
    held : (B,) bool, True where the position was held from the previous frame.
    """

    frame: int
    t_us: int
    xyz: np.ndarray
    views: np.ndarray
    held: np.ndarray


@dataclass(frozen=True)
class Pose:
    """A fitted body pose (the IK's output, METHOD.md §5).

    dofs : (23,) float64, the degrees of freedom in ``conventions.DOFS`` order
        (m and rad).
    joints : (J, 3) float64, m, world, in ``conventions.JOINTS`` order.
    """

    frame: int
    t_us: int
    dofs: np.ndarray
    joints: np.ndarray
    flags: tuple[str, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------- packets
# What flows between the nodes of the stage graph (runtime/graph.py). Every packet carries
# the frame's sequence number and its capture time ``t_us`` (int, microseconds).


@dataclass(frozen=True, eq=False)
class Expectation:
    """Where the blobs are expected on frame ``frame`` (stages/predict.py), from the 3DPM's
    own fused history; the seed's 3DPM sends it back to every 2DPM (METHOD.md §4.1).

    xyz : (B, 3) float64 m world, the predicted blobs (NaN where not expected), or None
        before the first fused frame.
    near : (B + 4, 3) float64 m, where the fusion's ties between view sets go (Fuse3D
        ``near``: the hands and the wrist cuffs), or None.
    priors : (C, B, 2) float64 px, ``xyz`` in every view, or None.
    last : the last fused blobs (before the blob rules), or None.
    """

    frame: int
    xyz: np.ndarray | None = None
    near: np.ndarray | None = None
    priors: np.ndarray | None = None
    last: Blobs3D | None = None

    def prior(self, camera: int) -> np.ndarray | None:
        """(B, 2) px, the predicted blobs in view ``camera`` (None without a prediction)."""
        return None if self.priors is None else self.priors[camera]


@dataclass(frozen=True, eq=False)
class ViewFrame:
    """One camera's image at one capture instant, with the blobs expected in it: the
    2DPM's input. image (H, W, 3) uint8 BGR, or None (no frame: missing or corrupt);
    prior (B, 2) float64 px or None."""

    frame: int
    t_us: int
    camera: int
    image: np.ndarray | None
    prior: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class ViewSet:
    """The 2DPM results of all cameras for one frame (None: a view that did not arrive
    by the deadline, or has no camera any more), with the expectation they were made
    with. views : C ``stages.track2d.Tracked2D`` or None."""

    frame: int
    t_us: int
    views: tuple
    expect: Expectation


@dataclass(frozen=True, eq=False)
class Perceived:
    """Everything before the IK for one frame: 2-D views, association, 3-D fusion and the
    blob rules.

    views : C Tracked2D or None; blobs2d : C associated Blobs2D or None; blobs3d and
    cuffs3d : the fused blobs (after the blob rules) and cuff points; view_mask : (B,)
    int64, bit c set when camera c's ray made the blob; fused : the fused blobs before
    the rules (what the predictions follow); relabel : ``Associated.relabel``, (pair, n)
    for a pair a side check swapped on this frame, whose labels were already wrong on the
    n frames before.
    """

    frame: int
    t_us: int
    views: tuple
    blobs2d: tuple
    blobs3d: Blobs3D
    cuffs3d: Blobs3D
    flags: tuple[str, ...]
    view_mask: np.ndarray
    fused: Blobs3D | None = None
    relabel: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True, eq=False)
class PoseFrame:
    """The IK's result with what it was made from: the graph's last packet."""

    frame: int
    t_us: int
    perceived: Perceived
    pose: Pose
    flags: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class BallState:
    """The virtual ball of the scene (METHOD.md §6.2), after one frame's step.

    xyz : (3,) float64 m world, its centre; vel : (3,) float64 m/s; radius_m : m;
    hit : the body part that touched it on this frame ("right_foot", "left_hand", ...),
    or None.
    """

    xyz: np.ndarray
    vel: np.ndarray
    radius_m: float
    hit: str | None = None


@dataclass(frozen=True, eq=False)
class SceneFrame:
    """The scene stage's packet: the pose and the ball at one frame (the RRM's input)."""

    frame: int
    t_us: int
    pose_frame: PoseFrame
    ball: BallState
