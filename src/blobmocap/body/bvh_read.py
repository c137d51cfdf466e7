"""BVH reader and vectorised forward kinematics (METHOD.md §5.1: body model data).

Real motion capture arrives as BVH: a joint hierarchy (OFFSETs, per-joint CHANNELS,
End Sites) followed by a MOTION block of one line of channel values per frame. This
module reads such a file into a :class:`BvhClip` and computes world positions of every
joint and end site for all frames at once. It knows nothing about our joint names;
:mod:`blobmocap.body.retarget` maps a clip onto ``conventions.JOINTS``.

Convention (BVH, as written by MotionBuilder, 3ds Max, Maya and the CMU/Bandai files):

* A joint's local transform is a rotation and a translation. The translation is the
  joint's OFFSET, with each component that has a position channel replaced by that
  channel's value (Bandai files carry ``Xposition Yposition Zposition`` on every joint;
  the root's position channels carry the trajectory).
* The rotation channels are intrinsic rotations applied in the order listed: channels
  ``c1 c2 c3`` give ``R = R_c1 @ R_c2 @ R_c3`` (angles in degrees in the file).
* World: ``R_world[j] = R_world[parent] @ R[j]`` and
  ``p_world[j] = p_world[parent] + R_world[parent] @ t[j]``; an End Site is the point
  ``p_world[j] + R_world[j] @ offset``.

Positions stay in the file's own units and axes (usually Y up); converting to metres
and z up is the retargeter's job.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from blobmocap.errors import InputError

#: Canonical channel names; a file's spelling is matched case-insensitively.
CHANNEL_NAMES: tuple[str, ...] = (
    "Xposition",
    "Yposition",
    "Zposition",
    "Xrotation",
    "Yrotation",
    "Zrotation",
)
_CANONICAL = {name.lower(): name for name in CHANNEL_NAMES}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

#: Suffix that names an End Site after its parent joint: ``LeftToeBase_end``.
END_SITE_SUFFIX = "_end"


@dataclass(frozen=True, eq=False)
class BvhClip:
    """One BVH file: skeleton and motion, in the file's own units and axes.

    source : path of the file read.
    joint_names : J names in file order (a parent always comes before its children).
    parents : (J,) int64, index of each joint's parent, -1 for a root.
    offsets : (J, 3) float64, file units, each joint's OFFSET in its parent's frame.
    channels : J tuples of canonical channel names (``"Zrotation"``, ...), file order.
    end_site_parents : (E,) int64, joint index owning each End Site.
    end_site_offsets : (E, 3) float64, file units, End Site OFFSETs in the owner's frame.
    frame_time : seconds per frame (``Frame Time:``).
    motion : (F, n_channels) float64, the MOTION values (degrees for rotations, file
        units for positions), columns in the order the joints list their channels.
    """

    source: str
    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site_parents: np.ndarray
    end_site_offsets: np.ndarray
    frame_time: float
    motion: np.ndarray

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        """F, the number of frames."""
        return int(self.motion.shape[0])

    @property
    def n_joints(self) -> int:
        """J, the number of joints (End Sites not counted)."""
        return len(self.joint_names)

    @property
    def end_site_names(self) -> tuple[str, ...]:
        """E names ``<parent>_end`` (``<parent>_end2``, ... when a joint has several)."""
        names: list[str] = []
        seen: dict[int, int] = {}
        for p in self.end_site_parents.tolist():
            seen[p] = seen.get(p, 0) + 1
            suffix = END_SITE_SUFFIX if seen[p] == 1 else f"{END_SITE_SUFFIX}{seen[p]}"
            names.append(self.joint_names[p] + suffix)
        return tuple(names)

    @property
    def point_names(self) -> tuple[str, ...]:
        """Names of the J + E points of :meth:`positions`: joints, then End Sites."""
        return self.joint_names + self.end_site_names

    @property
    def channel_start(self) -> np.ndarray:
        """(J,) int64, the first ``motion`` column of each joint's channels."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    def index(self, name: str) -> int:
        """Index of joint or End Site ``name`` in :attr:`point_names` (KeyError if absent)."""
        try:
            return self.point_names.index(name)
        except ValueError:
            raise KeyError(f"{self.source}: no joint named {name!r}") from None

    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions and rotations of every joint, all frames at once.

        Returns
        -------
        positions : (F, J + E, 3) float64, file units and axes; joints in file order,
            then End Sites (names in :attr:`point_names`).
        rotations : (F, J, 3, 3) float64, each joint's world rotation (world_from_joint).
        """
        n_frames, n_joints = self.n_frames, self.n_joints
        pos = np.empty((n_joints, n_frames, 3))
        rot = np.empty((n_joints, n_frames, 3, 3))
        starts = self.channel_start
        for j in range(n_joints):
            local_t = np.repeat(self.offsets[j][None, :], n_frames, axis=0)
            rot_axes: list[str] = []
            rot_cols: list[int] = []
            for k, channel in enumerate(self.channels[j]):
                col = int(starts[j]) + k
                axis = channel[0]
                if channel.endswith("position"):
                    local_t[:, _AXIS[axis]] = self.motion[:, col]
                else:
                    rot_axes.append(axis)
                    rot_cols.append(col)
            local_r = _intrinsic_rotation(rot_axes, self.motion[:, rot_cols])
            parent = int(self.parents[j])
            if parent < 0:
                pos[j] = local_t
                rot[j] = local_r if local_r is not None else np.eye(3)
            else:
                pos[j] = pos[parent] + np.einsum("fik,fk->fi", rot[parent], local_t)
                rot[j] = rot[parent] @ local_r if local_r is not None else rot[parent]
        ends = pos[self.end_site_parents] + np.einsum(
            "efik,ek->efi", rot[self.end_site_parents], self.end_site_offsets
        )
        positions = np.concatenate([pos, ends], axis=0).transpose(1, 0, 2)
        return np.ascontiguousarray(positions), np.ascontiguousarray(rot.transpose(1, 0, 2, 3))

    def positions(self) -> np.ndarray:
        """(F, J + E, 3) float64 world positions in file units and axes.

        Joints in file order, then End Sites; names in :attr:`point_names`.
        """
        return self.forward_kinematics()[0]


def _intrinsic_rotation(axes: list[str], angles_deg: np.ndarray) -> np.ndarray | None:
    """(F, 3, 3) rotation ``R_a1 @ R_a2 @ ...`` for rotation channels ``axes`` (None if none).

    angles_deg : (F, len(axes)) float64, degrees.
    """
    if not axes:
        return None
    seq = "".join(axes)
    if len(seq) <= 3 and all(a != b for a, b in zip(seq, seq[1:], strict=False)):
        # Upper-case sequence = intrinsic rotations in scipy.
        return Rotation.from_euler(seq, angles_deg, degrees=True).as_matrix()
    # Unusual channel lists (repeated axes, more than three): compose one by one.
    out = None
    for k, axis in enumerate(axes):
        r = Rotation.from_euler(axis, angles_deg[:, k], degrees=True).as_matrix()
        out = r if out is None else out @ r
    return out


class _Tokens:
    """The hierarchy's whitespace-separated tokens with their 1-based line numbers."""

    def __init__(self, path: Path, lines: list[str], start: int) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.pos = 0
        self.end_line = len(lines)
        for i in range(start, len(lines)):
            words = lines[i].split()
            if words and words[0].upper() == "MOTION":
                self.end_line = i
                break
            self.items.extend((w, i + 1) for w in words)

    def error(self, problem: str, line: int | None = None) -> InputError:
        if line is None:
            line = self.items[self.pos][1] if self.pos < len(self.items) else self.end_line
        return InputError(self.path, f"line {line}: {problem}")

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def take(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"hierarchy ends early: expected {what}")
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> None:
        tok, line = self.take(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, got {tok!r}", line)

    def number(self, what: str) -> float:
        tok, line = self.take(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"{what}: not a number: {tok!r}", line) from None
        if not math.isfinite(value):
            raise self.error(f"{what}: not finite: {tok!r}", line)
        return value

    def rest_of_line(self, line: int) -> list[str]:
        """Tokens left on line ``line`` (used for joint names with spaces)."""
        words = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line:
            if self.items[self.pos][0] == "{":
                break
            words.append(self.items[self.pos][0])
            self.pos += 1
        return words


class _Skeleton:
    """Mutable accumulator used while parsing the hierarchy."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple[float, float, float]] = []
        self.channels: list[tuple[str, ...]] = []
        self.end_parents: list[int] = []
        self.end_offsets: list[tuple[float, float, float]] = []


def _parse_offset(tokens: _Tokens) -> tuple[float, float, float]:
    tokens.expect("OFFSET")
    return (tokens.number("OFFSET x"), tokens.number("OFFSET y"), tokens.number("OFFSET z"))


def _parse_joint(tokens: _Tokens, skel: _Skeleton, parent: int) -> None:
    """Parse ``<name> { OFFSET .. CHANNELS .. (JOINT|End Site)* }`` after ROOT/JOINT."""
    name_tok, name_line = tokens.take("a joint name")
    name = " ".join([name_tok, *tokens.rest_of_line(name_line)])
    if name in skel.names:
        raise tokens.error(f"joint {name!r} defined twice", name_line)
    tokens.expect("{")
    index = len(skel.names)
    skel.names.append(name)
    skel.parents.append(parent)
    skel.offsets.append(_parse_offset(tokens))
    channels: tuple[str, ...] = ()
    if (tokens.peek() or "").upper() == "CHANNELS":
        tokens.take("CHANNELS")
        count_tok, line = tokens.take("the channel count")
        if not count_tok.isdigit():
            raise tokens.error(f"CHANNELS: bad channel count {count_tok!r}", line)
        names = []
        for _ in range(int(count_tok)):
            tok, line = tokens.take(f"{count_tok} channel names")
            canonical = _CANONICAL.get(tok.lower())
            if canonical is None:
                raise tokens.error(f"unknown channel {tok!r} for joint {name!r}", line)
            names.append(canonical)
        channels = tuple(names)
    skel.channels.append(channels)
    while True:
        tok, line = tokens.take("JOINT, End Site or '}'")
        word = tok.upper()
        if word == "}":
            return
        if word == "JOINT":
            _parse_joint(tokens, skel, index)
        elif word == "END":
            tokens.expect("Site")
            tokens.expect("{")
            skel.end_parents.append(index)
            skel.end_offsets.append(_parse_offset(tokens))
            tokens.expect("}")
        else:
            problem = f"expected JOINT, End Site or '}}' in joint {name!r}, got {tok!r}"
            raise tokens.error(problem, line)


def _header_value(path: Path, lines: list[str], i: int, key: str) -> tuple[str, int]:
    """The value after ``key`` (e.g. ``"Frames:"``) on the next non-blank line from ``i``."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise InputError(path, f"truncated MOTION: no {key!r} line")
    line = lines[i].strip()
    if not line.lower().startswith(key.lower()):
        raise InputError(path, f"line {i + 1}: expected {key!r}, got {line[:40]!r}")
    return line[len(key) :].strip(), i + 1


def read_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file (any mix of CRLF/LF line ends).

    Parameters
    ----------
    path : the ``.bvh`` file.

    Returns
    -------
    BvhClip with the skeleton, ``frame_time`` (s) and ``motion (F, n_channels)``.

    Raises
    ------
    InputError(path, problem) : missing or unreadable file, no HIERARCHY, malformed
        hierarchy, truncated MOTION, a frame line with the wrong number of values, or
        non-numeric / non-finite values. The problem names the line.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found" if not path.exists() else "not a file")
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror or exc}") from None
    lines = text.lstrip("\ufeff").splitlines()  # splitlines handles CRLF, LF and CR mixed

    first = next((i for i, line in enumerate(lines) if line.strip()), None)
    if first is None or lines[first].split()[0].upper() != "HIERARCHY":
        seen = "an empty file" if first is None else repr(lines[first].strip()[:40])
        raise InputError(path, f"not a BVH file: no HIERARCHY (found {seen})")

    tokens = _Tokens(path, lines, first + 1)
    skel = _Skeleton()
    if (tokens.peek() or "").upper() != "ROOT":
        raise tokens.error(f"expected ROOT, got {tokens.peek()!r}")
    while (tokens.peek() or "").upper() == "ROOT":
        tokens.take("ROOT")
        _parse_joint(tokens, skel, -1)
    if tokens.peek() is not None:
        raise tokens.error(f"unexpected {tokens.peek()!r} after the hierarchy")
    if tokens.end_line >= len(lines):
        raise InputError(path, "truncated file: no MOTION section")

    n_channels = sum(len(c) for c in skel.channels)
    frames_text, i = _header_value(path, lines, tokens.end_line + 1, "Frames:")
    if not frames_text.isdigit():
        raise InputError(path, f"line {i}: bad frame count {frames_text!r}")
    n_frames = int(frames_text)
    time_text, i = _header_value(path, lines, i, "Frame Time:")
    try:
        frame_time = float(time_text)
    except ValueError:
        raise InputError(path, f"line {i}: bad Frame Time {time_text!r}") from None
    if not (math.isfinite(frame_time) and frame_time > 0.0):
        raise InputError(path, f"line {i}: Frame Time must be > 0 s, got {time_text!r}")

    motion = _parse_motion(path, lines, i, n_frames, n_channels)
    return BvhClip(
        source=str(path),
        joint_names=tuple(skel.names),
        parents=np.array(skel.parents, dtype=np.int64),
        offsets=np.array(skel.offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(skel.channels),
        end_site_parents=np.array(skel.end_parents, dtype=np.int64),
        end_site_offsets=np.array(skel.end_offsets, dtype=np.float64).reshape(-1, 3),
        frame_time=frame_time,
        motion=motion,
    )


def _parse_motion(
    path: Path, lines: list[str], first: int, n_frames: int, n_channels: int
) -> np.ndarray:
    """(n_frames, n_channels) float64 from the frame lines starting at index ``first``."""
    rows = [(k + 1, line) for k, line in enumerate(lines[first:], start=first) if line.strip()]
    if len(rows) < n_frames:
        raise InputError(
            path, f"truncated MOTION: 'Frames: {n_frames}' but only {len(rows)} frame lines"
        )
    if len(rows) > n_frames:
        raise InputError(
            path,
            f"line {rows[n_frames][0]}: more frame lines ({len(rows)}) than 'Frames: {n_frames}'",
        )
    words: list[str] = []
    for line_no, line in rows:
        values = line.split()
        if len(values) != n_channels:
            raise InputError(
                path,
                f"line {line_no}: {len(values)} values in a frame line, "
                f"expected {n_channels} (one per channel)",
            )
        words.extend(values)
    try:
        motion = np.array(words, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        raise _bad_value(path, rows, float_ok=False) from None
    if not np.isfinite(motion).all():
        raise _bad_value(path, rows, float_ok=True)
    return motion


def _bad_value(path: Path, rows: list[tuple[int, str]], *, float_ok: bool) -> InputError:
    """The error naming the first non-numeric (or non-finite) value in the frame lines."""
    for line_no, line in rows:
        for word in line.split():
            try:
                value = float(word)
            except ValueError:
                return InputError(path, f"line {line_no}: non-numeric value {word!r}")
            if float_ok and not math.isfinite(value):
                return InputError(path, f"line {line_no}: non-finite value {word!r}")
    return InputError(path, "MOTION: unreadable values")
