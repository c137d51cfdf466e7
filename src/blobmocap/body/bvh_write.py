"""BVH export of the 23-DOF body model (METHOD.md §5.1 skeleton, §5.3 kinematics).

The file holds our skeleton with rest offsets from a :class:`~blobmocap.body.model.BodyDims`
and, per frame, the local joint rotations taken from the model's segment frames
(:func:`~blobmocap.body.model.segment_rotations`), so that any BVH reader reproduces
:func:`~blobmocap.body.model.forward_kinematics` (to the file's 6 decimals).

Hierarchy (joint names are those of ``conventions.JOINTS``, plus ``spine``)::

    pelvis (ROOT, 6 channels)
      spine                      mid-torso, rigid with the pelvis (rotation always 0)
        neck                     carries the neck pitch
          head                   End Site = head_top
        left_shoulder -> left_elbow -> left_wrist    End Site = left_hand_tip
        right_shoulder -> right_elbow -> right_wrist End Site = right_hand_tip
      left_hip -> left_knee -> left_ankle            End Site = left_toe
      right_hip -> right_knee -> right_ankle         End Site = right_toe

*Convention.* Axes: Y up, as BVH tools expect. A world point (x, y, z) (z up, metres) is
written as ``units_per_m * (x, z, -y)``; that map is a proper rotation (−90° about x,
determinant +1), and Blender's default BVH import (forward −Z, up Y) maps it straight back to
our world axes. Units: centimetres by default (``units_per_m = 100``; BVH has no unit field,
so import with scale 0.01 to get metres). The rest pose (all rotations zero) is the model's
:data:`~blobmocap.body.model.REST_DOFS` T-pose, facing +X of the file. Rotation channels are
``Zrotation Xrotation Yrotation`` in degrees, i.e. ``local = Rz(z) @ Rx(x) @ Ry(y)`` applied to
column vectors (intrinsic Z, then X, then Y), the order Blender and bvhio read; the root has
``Xposition Yposition Zposition`` first. Angles are kept continuous from frame to frame
(nearest of the two Euler solutions, unwrapped by 360°), so curves do not flip.

Writing incrementally: :class:`BvhWriter` writes the header on open and one line per frame.
The ``Frames:`` count sits in a fixed-width field (10 characters, space padded) that is
rewritten in place after each flushed frame and on close. A writer killed mid-session
(live capture) therefore leaves complete frame lines and a count equal to the lines on disk,
or at worst one short (killed between the frame line and the count update); frames are
written with one ``write`` each, so a process kill does not leave a partial line (a power
cut may; no fsync is done). Parsers that read exactly ``Frames`` lines (bvhio — which hangs
on a count larger than the lines present) read the file; those that read to the end of the
file (the PyPI ``bvh`` package, Blender's importer) read every line.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Final

import numpy as np

from blobmocap.body.model import (
    N_DOFS,
    PART_INDEX,
    REST_DOFS,
    BodyDims,
    forward_kinematics,
    segment_rotations,
)
from blobmocap.conventions import JOINT_INDEX

__all__ = ["BVH_JOINTS", "BVH_FROM_WORLD", "BvhWriter", "write_bvh"]

#: BVH joints in file (depth-first) order: (name, parent, model part whose frame the
#: joint carries, end-site joint of ``conventions.JOINTS`` or None).
BVH_JOINTS: Final[tuple[tuple[str, str | None, str, str | None], ...]] = (
    ("pelvis", None, "torso", None),
    ("spine", "pelvis", "torso", None),
    ("neck", "spine", "head", None),
    ("head", "neck", "head", "head_top"),
    ("left_shoulder", "spine", "left_upper_arm", None),
    ("left_elbow", "left_shoulder", "left_forearm", None),
    ("left_wrist", "left_elbow", "left_hand", "left_hand_tip"),
    ("right_shoulder", "spine", "right_upper_arm", None),
    ("right_elbow", "right_shoulder", "right_forearm", None),
    ("right_wrist", "right_elbow", "right_hand", "right_hand_tip"),
    ("left_hip", "pelvis", "left_thigh", None),
    ("left_knee", "left_hip", "left_shank", None),
    ("left_ankle", "left_knee", "left_foot", "left_toe"),
    ("right_hip", "pelvis", "right_thigh", None),
    ("right_knee", "right_hip", "right_shank", None),
    ("right_ankle", "right_knee", "right_foot", "right_toe"),
)
_BVH_INDEX: Final[dict[str, int]] = {j[0]: i for i, j in enumerate(BVH_JOINTS)}
_PARENT: Final[np.ndarray] = np.array([-1 if p is None else _BVH_INDEX[p] for _, p, _, _ in BVH_JOINTS])
_PART: Final[np.ndarray] = np.array([PART_INDEX[part] for _, _, part, _ in BVH_JOINTS])

#: (3, 3) rotation taking world (z up) to BVH file axes (y up): (x, y, z) -> (x, z, -y).
BVH_FROM_WORLD: Final[np.ndarray] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BVH_FROM_WORLD.flags.writeable = False

_ROT_CHANNELS: Final[str] = "Zrotation Xrotation Yrotation"
_COUNT_WIDTH: Final[int] = 10
_FMT: Final[str] = "{:.6f}"


def _rest_positions(dims: BodyDims) -> dict[str, np.ndarray]:
    """Rest-pose position (3,) m, body frame, of every joint, end site and ``spine``."""
    rest = forward_kinematics(REST_DOFS, dims)
    pos = {name: rest[JOINT_INDEX[name]] for name in JOINT_INDEX}
    pos["spine"] = np.array([0.0, 0.0, 0.5 * dims.neck_height])
    return pos


def _euler_zxy(m: np.ndarray) -> np.ndarray:
    """Intrinsic ZXY angles (..., 3) = (z, x, y) rad with ``m = Rz(z) Rx(x) Ry(y)``."""
    cx = np.hypot(m[..., 2, 0], m[..., 2, 2])
    x = np.arctan2(m[..., 2, 1], cx)
    locked = cx < 1e-12  # x = ±90°: only z ± y is defined; take y = 0
    y = np.where(locked, 0.0, np.arctan2(-m[..., 2, 0], m[..., 2, 2]))
    z = np.where(locked, np.arctan2(m[..., 1, 0], m[..., 0, 0]), np.arctan2(-m[..., 0, 1], m[..., 1, 1]))
    return np.stack([z, x, y], axis=-1)


def _continuous(angles: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Pick, per joint, the Euler solution nearest ``previous`` (both (N, 3) degrees)."""
    if previous is None:
        return angles
    z, x, y = angles[:, 0], angles[:, 1], angles[:, 2]
    candidates = np.stack([angles, np.stack([z + 180.0, 180.0 - x, y + 180.0], axis=-1)])
    candidates = candidates - 360.0 * np.round((candidates - previous) / 360.0)
    cost = np.abs(candidates - previous).sum(axis=-1)  # (2, N)
    pick = np.argmin(cost, axis=0)
    return candidates[pick, np.arange(angles.shape[0])]


class BvhWriter:
    """Writes a BVH file of the body model frame by frame (see the module docstring).

    path : file to create (overwritten).
    dims : link lengths; fixes the skeleton's offsets.
    fps : frames per second (> 0); written as ``Frame Time: 1/fps``.
    units_per_m : file units per metre (100 = centimetres).
    flush : if True (live capture), each frame is flushed to the OS and the ``Frames:``
        count updated, so a killed process leaves a readable file; if False, the count is
        written on :meth:`close` only (faster for one-shot export).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        path: str | Path,
        dims: BodyDims,
        fps: float,
        *,
        units_per_m: float = 100.0,
        flush: bool = True,
    ) -> None:
        if not (math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"fps: expected a finite rate > 0, got {fps!r}")
        if not (math.isfinite(units_per_m) and units_per_m > 0.0):
            raise ValueError(f"units_per_m: expected a finite scale > 0, got {units_per_m!r}")
        self.path = Path(path)
        self.dims = dims
        self.fps = float(fps)
        self.units_per_m = float(units_per_m)
        self._flush = flush
        self._frames = 0
        self._previous: np.ndarray | None = None  # last written Euler angles, (N, 3) deg
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._count_offset = 0
        self._write_header()

    @property
    def frames(self) -> int:
        """Number of frames written so far."""
        return self._frames

    @property
    def closed(self) -> bool:
        return self._file.closed

    def _write_header(self) -> None:
        rest = _rest_positions(self.dims)
        lines = ["HIERARCHY"]
        children: dict[str | None, list[int]] = {}
        for i, (_, parent, _, _) in enumerate(BVH_JOINTS):
            children.setdefault(parent, []).append(i)

        def offset(a: str, b: str | None) -> str:
            vec = BVH_FROM_WORLD @ (rest[a] - (rest[b] if b is not None else 0.0)) * self.units_per_m
            return " ".join(_FMT.format(v) for v in np.round(vec, 6) + 0.0)  # no "-0.000000"

        def emit(i: int, depth: int) -> None:
            name, parent, _, end_site = BVH_JOINTS[i]
            pad = "  " * depth
            if parent is None:
                lines.append(f"{pad}ROOT {name}")
                lines.append(f"{pad}{{")
                lines.append(f"{pad}  OFFSET 0.000000 0.000000 0.000000")
                lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {_ROT_CHANNELS}")
            else:
                lines.append(f"{pad}JOINT {name}")
                lines.append(f"{pad}{{")
                lines.append(f"{pad}  OFFSET {offset(name, parent)}")
                lines.append(f"{pad}  CHANNELS 3 {_ROT_CHANNELS}")
            for child in children.get(name, []):
                emit(child, depth + 1)
            if end_site is not None:
                lines.append(f"{pad}  End Site")
                lines.append(f"{pad}  {{")
                lines.append(f"{pad}    OFFSET {offset(end_site, name)}")
                lines.append(f"{pad}  }}")
            lines.append(f"{pad}}}")

        emit(0, 0)
        lines.append("MOTION")
        head = ("\n".join(lines) + "\nFrames: ").encode("ascii")
        self._count_offset = len(head)
        tail = f"{self._frames:<{_COUNT_WIDTH}d}\nFrame Time: {1.0 / self.fps:.8f}\n".encode("ascii")
        self._file.write(head + tail)
        self._file.flush()

    def _frame_values(self, dofs: np.ndarray) -> np.ndarray:
        """Channel values of one frame, (6 + 3 N,) in file order: cm (or units) and degrees."""
        world = segment_rotations(dofs, self.dims)[_PART]  # (N, 3, 3) world_from_segment
        parent = np.where(_PARENT[:, None, None] >= 0, world[np.maximum(_PARENT, 0)], np.eye(3))
        local = np.swapaxes(parent, -1, -2) @ world
        local[0] = world[0]  # the root's parent is the world itself
        local_file = BVH_FROM_WORLD @ local @ BVH_FROM_WORLD.T
        angles = np.degrees(_euler_zxy(local_file))
        angles = _continuous(angles, self._previous)
        self._previous = angles
        position = BVH_FROM_WORLD @ dofs[0:3] * self.units_per_m
        return np.concatenate([position, angles.ravel()])

    def write_frame(self, dofs: np.ndarray) -> None:
        """Append one frame.

        dofs : (23,) float, ``conventions.DOFS`` order (m, rad); must be finite (hold the
            last pose yourself for frames without one).
        """
        if self.closed:
            raise ValueError(f"{self.path}: write_frame on a closed BvhWriter")
        dofs = np.asarray(dofs, dtype=np.float64)
        if dofs.shape != (N_DOFS,):
            raise ValueError(f"dofs: expected ({N_DOFS},), got {dofs.shape}")
        if not np.all(np.isfinite(dofs)):
            raise ValueError("dofs: expected finite values, got NaN or inf")
        values = self._frame_values(dofs)
        values = np.round(values, 6) + 0.0  # + 0.0 turns -0.0 into 0.0: no "-0.000000"
        line = " ".join(_FMT.format(v) for v in values) + "\n"
        self._file.write(line.encode("ascii"))
        self._frames += 1
        if self._flush:
            self.flush()

    def write_frames(self, dofs: np.ndarray) -> None:
        """Append frames. dofs : (F, 23) float, ``conventions.DOFS`` order (m, rad)."""
        dofs = np.asarray(dofs, dtype=np.float64)
        if dofs.ndim != 2 or dofs.shape[1] != N_DOFS:
            raise ValueError(f"dofs: expected (F, {N_DOFS}), got {dofs.shape}")
        for row in dofs:
            self.write_frame(row)

    def flush(self) -> None:
        """Push the written frames to the OS, then update the ``Frames:`` count in place."""
        self._file.flush()
        end = self._file.tell()
        self._file.seek(self._count_offset)
        self._file.write(f"{self._frames:<{_COUNT_WIDTH}d}".encode("ascii"))
        self._file.seek(end)
        self._file.flush()

    def close(self) -> None:
        """Write the final frame count and close the file (idempotent)."""
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self._file.close()

    def __enter__(self) -> BvhWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_bvh(
    path: str | Path,
    dofs: np.ndarray,
    dims: BodyDims,
    fps: float,
    *,
    units_per_m: float = 100.0,
) -> None:
    """Write a whole motion as a BVH file (see the module docstring for axes and units).

    path : file to create (overwritten).
    dofs : (F, 23) float, ``conventions.DOFS`` order (m, rad), finite.
    dims : the subject's link lengths.
    fps : frames per second.
    """
    dofs = np.asarray(dofs, dtype=np.float64)
    if dofs.ndim != 2 or dofs.shape[1] != N_DOFS:
        raise ValueError(f"dofs: expected (F, {N_DOFS}), got {dofs.shape}")
    with BvhWriter(path, dims, fps, units_per_m=units_per_m, flush=False) as writer:
        writer.write_frames(dofs)
