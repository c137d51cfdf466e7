"""Acclaim ASF/AMC reader (METHOD.md §5.1: body model data), as used by the CMU database.

The ASF file holds the skeleton (bones with a rest direction, a length, an ``axis``
frame and rotational degrees of freedom); the AMC file one block per frame with each
bone's dof values. CMU's only kicking clip (11_01, soccer kick) exists in this format.

The skeleton is returned as a :class:`~blobmocap.body.bvh_read.BvhClip`, so that the
same forward kinematics and :func:`blobmocap.body.retarget.retarget` serve both
formats: one joint per bone, placed at the bone's *start* and named after it, like the
CMU BVH conversions (``lfemur`` = the hip joint, ``ltibia`` = the knee); a leaf bone's
end is an End Site ``<bone>_end``.

Convention (Acclaim, as in CMU's own player):
    Each bone b has ``C_b`` from its ``axis`` angles and ``M_b`` from the AMC values,
    both rotations applied in the listed order about fixed axes (``axis 0 0 20 XYZ``
    gives ``C = Rz(20) @ Ry(0) @ Rx(0)``). Its world rotation is
    ``W_b = W_parent @ C_b @ M_b @ C_b^-1`` and its end is
    ``start_b + W_b @ (direction_b * length_b)``; the root's start is the AMC
    translation plus the ASF ``position``. As a BVH joint, bone b therefore has OFFSET
    ``direction_parent * length_parent`` and local rotation ``C_b M_b C_b^-1``, which
    is stored as exact ``Zrotation Yrotation Xrotation`` channel values.
Units stay the file's (CMU: ``length 0.45`` units, 1 unit = 1/0.45 inch); AMC files
carry no frame rate (CMU: 120 Hz).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from blobmocap.body.bvh_read import BvhClip
from blobmocap.errors import InputError

#: CMU's capture rate; AMC files do not store one.
CMU_FPS = 120.0

_ROT_DOFS = ("rx", "ry", "rz")
_ROOT_TOKENS = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass
class _Bone:
    name: str
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "xyz"
    dofs: tuple[str, ...] = ()


@dataclass
class _Asf:
    path: Path
    angles_in_degrees: bool
    root_order: tuple[str, ...]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, _Bone]
    children: dict[str, list[str]]


def _read_lines(path: Path) -> list[str]:
    if not path.is_file():
        raise InputError(path, "file not found" if not path.exists() else "not a file")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    return text.splitlines()


def _floats(path: Path, line_no: int, words: list[str], n: int, what: str) -> np.ndarray:
    if len(words) < n:
        raise InputError(path, f"line {line_no}: {what}: expected {n} numbers, got {len(words)}")
    try:
        values = np.array([float(w) for w in words[:n]])
    except ValueError:
        shown = " ".join(words[:n])
        raise InputError(path, f"line {line_no}: {what}: not a number in {shown!r}") from None
    if not np.isfinite(values).all():
        raise InputError(path, f"line {line_no}: {what}: non-finite value")
    return values


def read_asf(path: str | Path) -> _Asf:
    """Parse an ASF skeleton (raises InputError naming the line on malformed input)."""
    path = Path(path)
    lines = _read_lines(path)
    section = ""
    degrees = True
    root_order: tuple[str, ...] = _ROOT_TOKENS
    root_axis = "xyz"
    root_pos = np.zeros(3)
    root_ori = np.zeros(3)
    bones: dict[str, _Bone] = {}
    children: dict[str, list[str]] = {"root": []}
    bone: _Bone | None = None
    saw_bonedata = False
    for i, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        key = words[0].lower()
        if key.startswith(":"):
            section = key
            saw_bonedata |= section == ":bonedata"
            continue
        if section == ":units":
            if key == "angle":
                degrees = len(words) < 2 or words[1].lower().startswith("deg")
        elif section == ":root":
            if key == "order":
                root_order = tuple(w.lower() for w in words[1:])
                if sorted(root_order) != sorted(_ROOT_TOKENS):
                    shown = " ".join(words[1:])
                    raise InputError(path, f"line {i}: unsupported root order {shown!r}")
            elif key == "axis":
                root_axis = words[1].lower() if len(words) > 1 else "xyz"
            elif key == "position":
                root_pos = _floats(path, i, words[1:], 3, "root position")
            elif key == "orientation":
                root_ori = _floats(path, i, words[1:], 3, "root orientation")
        elif section == ":bonedata":
            if key == "begin":
                bone = _Bone(name="")
            elif key == "end":
                if bone is None or not bone.name:
                    raise InputError(path, f"line {i}: bone without a name")
                bones[bone.name] = bone
                bone = None
            elif bone is None:
                raise InputError(path, f"line {i}: {words[0]!r} outside a bone's begin/end")
            elif key == "name":
                bone.name = words[1] if len(words) > 1 else ""
            elif key == "direction":
                bone.direction = _floats(path, i, words[1:], 3, "direction")
            elif key == "length":
                bone.length = float(_floats(path, i, words[1:], 1, "length")[0])
            elif key == "axis":
                bone.axis = _floats(path, i, words[1:], 3, "axis")
                bone.axis_order = words[4].lower() if len(words) > 4 else "xyz"
            elif key == "dof":
                dofs = tuple(w.lower() for w in words[1:])
                bad = [d for d in dofs if d not in _ROT_DOFS]
                if bad:
                    raise InputError(path, f"line {i}: unsupported dof {bad[0]!r} (only rx ry rz)")
                bone.dofs = dofs
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                continue
            children.setdefault(words[0], []).extend(words[1:])
    if not saw_bonedata or not bones:
        raise InputError(path, "not an ASF skeleton: no :bonedata")
    for parent, kids in children.items():
        for name in [parent, *kids]:
            if name != "root" and name not in bones:
                raise InputError(path, f"hierarchy names an unknown bone {name!r}")
    return _Asf(path, degrees, root_order, root_axis, root_pos, root_ori, bones, children)


def _read_amc(path: Path, asf: _Asf) -> tuple[dict[str, np.ndarray], int]:
    """Per bone (and "root"), (F, n_values) float64 AMC values; and F."""
    lines = _read_lines(path)
    expected = {"root": len(asf.root_order)} | {b.name: len(b.dofs) for b in asf.bones.values()}
    rows: dict[str, list[np.ndarray]] = {name: [] for name, n in expected.items() if n}
    frame_no: int | None = None
    seen: set[str] = set()
    n_frames = 0
    degrees = asf.angles_in_degrees

    def close_frame(line_no: int) -> None:
        missing = [name for name in rows if name not in seen]
        if missing:
            shown = ", ".join(missing[:5])
            raise InputError(path, f"line {line_no}: frame {frame_no} has no values for {shown}")

    for i, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            if line.lower().startswith(":rad"):
                degrees = False
            elif line.lower().startswith(":deg"):
                degrees = True
            continue
        words = line.split()
        if len(words) == 1 and words[0].isdigit():
            if frame_no is not None:
                close_frame(i)
            frame_no = int(words[0])
            seen = set()
            n_frames += 1
            continue
        if frame_no is None:
            raise InputError(path, f"line {i}: values before the first frame number")
        name = words[0]
        if name not in expected:
            raise InputError(path, f"line {i}: bone {name!r} is not in {asf.path.name}")
        n = expected[name]
        if len(words) - 1 != n:
            raise InputError(path, f"line {i}: {name}: {len(words) - 1} values, expected {n}")
        if n:
            rows[name].append(_floats(path, i, words[1:], n, name))
            seen.add(name)
    if frame_no is None:
        raise InputError(path, "no frames (not an AMC file?)")
    close_frame(len(lines))
    out = {name: np.array(vals).reshape(n_frames, -1) for name, vals in rows.items()}
    if not degrees:
        out = {name: _to_degrees(name, v, asf) for name, v in out.items()}
    return out, n_frames


def _to_degrees(name: str, values: np.ndarray, asf: _Asf) -> np.ndarray:
    """AMC rotation values in radians -> degrees (the root's translations untouched)."""
    values = values.copy()
    if name == "root":
        cols = [k for k, t in enumerate(asf.root_order) if t.startswith("r")]
        values[:, cols] = np.rad2deg(values[:, cols])
        return values
    return np.rad2deg(values)


def _fixed_axes(order: str, angles: np.ndarray, degrees: bool) -> Rotation:
    """Rotations about fixed axes in ``order`` (``"xyz"``: x first), angles (..., 3)."""
    return Rotation.from_euler(order.lower(), angles, degrees=degrees)


def read_asf_amc(asf_path: str | Path, amc_path: str | Path, *, fps: float = CMU_FPS) -> BvhClip:
    """Read an ASF skeleton and an AMC motion into a :class:`BvhClip`.

    Parameters
    ----------
    asf_path, amc_path : the two files.
    fps : frame rate, Hz (AMC files do not store one; CMU captured at 120 Hz).

    Returns
    -------
    BvhClip whose joints are ``root`` and the ASF bones (at each bone's start), End
    Sites ``<leaf bone>_end``, positions in ASF length units, Y up for CMU.
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected > 0, got {fps}")
    asf = read_asf(asf_path)
    amc_path = Path(amc_path)
    values, n_frames = _read_amc(amc_path, asf)
    deg = asf.angles_in_degrees

    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    channels: list[tuple[str, ...]] = []
    columns: list[np.ndarray] = []
    end_parents: list[int] = []
    end_offsets: list[np.ndarray] = []

    # Root: translation + rotation C M C^-1 (C from the ASF orientation).
    order = asf.root_order
    root_vals = values["root"]
    trans = np.stack([root_vals[:, order.index(t)] for t in ("tx", "ty", "tz")], axis=1)
    trans = trans + asf.root_position
    rot_tokens = [t for t in order if t.startswith("r")]
    rot_values = root_vals[:, [order.index(t) for t in rot_tokens]]
    m_root = _fixed_axes("".join(t[1] for t in rot_tokens), rot_values, True)
    c_root = _fixed_axes(asf.root_axis_order, asf.root_orientation, deg)
    local = c_root * m_root * c_root.inv()
    names.append("root")
    parents.append(-1)
    offsets.append(np.zeros(3))
    channels.append(("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"))
    columns.append(np.concatenate([trans, _zyx_degrees(local)], axis=1))

    def visit(bone_name: str, parent_index: int, parent_vector: np.ndarray) -> None:
        bone = asf.bones[bone_name]
        index = len(names)
        names.append(bone_name)
        parents.append(parent_index)
        offsets.append(parent_vector)
        if bone.dofs:
            c = _fixed_axes(bone.axis_order, bone.axis, deg)
            m = _fixed_axes("".join(d[1] for d in bone.dofs), values[bone_name], True)
            channels.append(("Zrotation", "Yrotation", "Xrotation"))
            columns.append(_zyx_degrees(c * m * c.inv()))
        else:
            channels.append(())
        vector = bone.direction * bone.length
        kids = asf.children.get(bone_name, [])
        for kid in kids:
            visit(kid, index, vector)
        if not kids:
            end_parents.append(index)
            end_offsets.append(vector)

    for kid in asf.children.get("root", []):
        visit(kid, 0, np.zeros(3))

    return BvhClip(
        source=str(amc_path),
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64),
        channels=tuple(channels),
        end_site_parents=np.array(end_parents, dtype=np.int64),
        end_site_offsets=np.array(end_offsets, dtype=np.float64).reshape(-1, 3),
        frame_time=1.0 / fps,
        motion=np.concatenate(columns, axis=1),
    )


def _zyx_degrees(rotation: Rotation) -> np.ndarray:
    """(F, 3) intrinsic Z, Y, X angles in degrees (BVH ``Zrotation Yrotation Xrotation``)."""
    with warnings.catch_warnings():
        # At gimbal lock scipy picks one of the equivalent angle sets: still exact.
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        return np.atleast_2d(rotation.as_euler("ZYX", degrees=True))


def find_asf(amc_path: str | Path) -> Path:
    """The ASF beside an AMC: ``<subject>.asf`` for ``<subject>_<trial>.amc``, else the
    only ``.asf`` in the folder (InputError when there is none or several)."""
    amc_path = Path(amc_path)
    subject = amc_path.stem.split("_")[0]
    candidate = amc_path.with_name(f"{subject}.asf")
    if candidate.is_file():
        return candidate
    found = sorted(amc_path.parent.glob("*.asf"))
    if len(found) == 1:
        return found[0]
    if not found:
        problem = "no .asf skeleton beside it"
    else:
        problem = f"{len(found)} .asf files beside it, none named {subject}.asf"
    raise InputError(amc_path, problem)


def read_amc_with_asf(amc_path: str | Path, *, fps: float = CMU_FPS) -> BvhClip:
    """:func:`read_asf_amc` with the skeleton found by :func:`find_asf`."""
    return read_asf_amc(find_asf(amc_path), amc_path, fps=fps)
