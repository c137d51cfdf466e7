"""Camera rigs and their calibration files (METHOD.md §2 "cameras", §4 "Rays").

A :class:`Rig` is the ordered set of calibrated cameras of one session. This module reads
the calibration TOML files of the tools around us and writes one format back:

* anipose ``calibration.toml``: ``[cam_N]`` tables, ``rotation`` a Rodrigues (3,),
  translation in ``[metadata] units`` (metres without the key);
* Pose2Sim ``Calib*.toml``: tables named after the cameras, Rodrigues rotation, 4
  distortion coefficients, metres, float sizes and a ``fisheye`` flag (only false is
  accepted);
* FreeMoCap ``*_camera_calibration.toml``: the anipose layout in millimetres;
* caliscope ``camera_array.toml``: ``[cameras.N]`` tables, ``rotation`` a (3, 3) matrix,
  metres; cameras with ``ignore = true`` are skipped and camera N is named ``cam_N``.

Every format stores ``size = [width, height]``, ``matrix`` (3, 3) K in px and
``distortions`` as OpenCV's ``[k1, k2, p1, p2(, k3)]`` (4 coefficients are padded with
k3 = 0). :func:`save_rig` writes the anipose layout in metres, which all of the readers
above (and :func:`load_rig`) accept.

Units of the translation, in order of precedence:

1. the ``units=`` keyword of :func:`load_rig` (``"m"`` or ``"mm"``);
2. ``[metadata] units = "m" | "mm"`` in the file;
3. caliscope files are metres;
4. FreeMoCap files are millimetres: FreeMoCap writes the ChArUco square size (in mm)
   into ``[metadata]`` as ``charuco_square_size`` / ``charuco_board_object``, and its
   translations are in the same unit;
5. heuristic: if any camera's translation is longer than :data:`MM_HEURISTIC_NORM`
   (50), the file is taken to be in millimetres. A mocap camera 50 m from the origin is
   implausible, while a millimetre rig has metres-scale cameras at norms of 10³-10⁴.
   The longest translation decides, not each camera's: FreeMoCap pins camera 0 to the
   origin (t = 0), which says nothing about units;
6. otherwise metres.

Convention:
    Extrinsics are ``cam_from_world``: ``x_cam = R @ x_world + t``, t in metres once
    loaded. Image sizes are ``ImageSize(height, width)`` in code and ``[width, height]``
    in every file; the conversion happens here and nowhere else.
"""

from __future__ import annotations

import logging
import operator
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

import cv2
import numpy as np
import tomli_w
from scipy.spatial.transform import Rotation

from blobmocap.errors import InputError
from blobmocap.geometry.camera import Camera
from blobmocap.types import ImageSize

__all__ = ["MM_HEURISTIC_NORM", "Rig", "RigArrays", "Units", "load_rig", "save_rig"]

log = logging.getLogger(__name__)

Units = Literal["m", "mm"]
_UNIT_SCALE: Final[dict[str, float]] = {"m": 1.0, "mm": 1e-3}
#: Translation norm (in file units) above which a file without a units key is read as mm.
MM_HEURISTIC_NORM: Final[float] = 50.0
#: Keys of a camera table; a table with none of them is not a camera.
_CAMERA_KEYS: Final[frozenset[str]] = frozenset(
    {"size", "matrix", "distortions", "rotation", "translation"}
)
#: ``[metadata]`` keys that only FreeMoCap writes (its translations are in mm).
_FREEMOCAP_KEYS: Final[frozenset[str]] = frozenset({"charuco_square_size", "charuco_board_object"})
#: The zero pose of cv2.projectPoints (the points are transformed with the exact R first).
_ZERO3: Final[np.ndarray] = np.zeros(3)
_ZERO3.flags.writeable = False


@dataclass(frozen=True, eq=False)
class Rig:
    """An ordered, non-empty set of cameras with unique names.

    cameras : tuple of C :class:`Camera`; index ``c`` is axis 0 of every camera-first array
        (``uv (C, B, 2)``).

    Compared by identity (``eq=False``): cameras hold arrays, compare them numerically.
    """

    cameras: tuple[Camera, ...]

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise ValueError("rig: expected at least one camera, got none")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise ValueError(f"rig: camera {i} expected a Camera, got {type(cam).__name__}")
        names = [cam.name for cam in cams]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"rig: camera names must be unique, got duplicates {dupes}")
        object.__setattr__(self, "cameras", cams)

    @property
    def names(self) -> tuple[str, ...]:
        """The C camera names, in rig order."""
        return tuple(cam.name for cam in self.cameras)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        """The camera at index ``key`` (int) or named ``key`` (str)."""
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(f"rig: no camera named {key!r}; cameras are {list(self.names)}")
        return self.cameras[operator.index(key)]

    def index(self, name: str) -> int:
        """Index of the camera called ``name`` (KeyError if there is none)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"rig: no camera named {name!r}; cameras are {list(self.names)}") from None

    def arrays(self) -> "RigArrays":
        """The camera-first arrays of the rig (computed once, then cached)."""
        cached = self.__dict__.get("_arrays")
        if cached is None:
            cams = self.cameras
            cached = RigArrays(
                K=np.stack([c.K for c in cams]),
                dist=np.stack([c.dist for c in cams]),
                R=np.stack([c.R for c in cams]),
                t=np.stack([c.t for c in cams]),
                centres=np.stack([c.center for c in cams]),
                sizes=tuple(c.size for c in cams),
            )
            object.__setattr__(self, "_arrays", cached)
        return cached

    def project(self, xyz_world: np.ndarray) -> np.ndarray:
        """Project points into every camera.

        xyz_world : (N, 3) float, m, world frame (a single (3,) point is taken as N = 1).
        Returns (C, N, 2) float64 distorted pixels, px; NaN where the point is NaN or
        behind that camera (points outside the image are *not* masked).

        The arithmetic of :meth:`Camera.project` (the exact R, then ``cv2.projectPoints``
        with zero extrinsics), with the input checked once for all cameras: the stages
        call this every frame (the predictions in every view).
        """
        xyz = np.asarray(xyz_world, dtype=np.float64)
        if xyz.ndim == 1:
            xyz = xyz[None, :]
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"xyz_world: expected (N, 3), got {xyz.shape}")
        out = np.full((len(self.cameras), xyz.shape[0], 2), np.nan)
        for c in range(len(self.cameras)):
            self._project_into(c, xyz, out[c])
        return out

    def project_view(self, c: int, xyz_world: np.ndarray) -> np.ndarray:
        """Project points into camera ``c`` only: :meth:`project`'s row ``c``, for a stage
        that projects into some views, a view at a time, every frame.

        c : int, camera index. xyz_world : (N, 3) float64 ndarray, m, world frame; **not
        checked** (the caller's own array; :meth:`project` and :meth:`Camera.project` check
        theirs). Returns (N, 2) float64 distorted pixels, px; NaN where the point is NaN or
        behind the camera. The same numbers as ``Camera.project`` and ``project(xyz)[c]``.
        """
        return self._project_into(c, xyz_world, None)

    def _project_into(self, c: int, xyz: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        """Camera.project's arithmetic for camera ``c`` of (N, 3) float64 ``xyz``: into
        ``out`` (N, 2), NaN already, or a new array (None)."""
        views = self.__dict__.get("_projection")
        if views is None:  # per camera, the views of the arrays that a projection reads
            a = self.arrays()
            views = tuple((a.R[i], a.t[i], a.R[i, 2], a.t[i, 2], a.K[i], a.dist[i]) for i in range(len(self.cameras)))
            object.__setattr__(self, "_projection", views)
        R, t, R2, t2, K, dist = views[c]
        z = xyz @ R2 + t2
        ok = np.isfinite(z) & (z > 1e-9)
        if out is None:
            if xyz.flags.c_contiguous and ok.all():
                # the common case: no NaN array to fill, and no copy (xyz[ok] would be a
                # C-contiguous copy of the same numbers: the same product)
                uv, _ = cv2.projectPoints((xyz @ R.T + t)[:, None, :], _ZERO3, _ZERO3, K, dist)
                return uv.reshape(-1, 2)
            out = np.full((xyz.shape[0], 2), np.nan)
        if ok.any():
            uv, _ = cv2.projectPoints((xyz[ok] @ R.T + t)[:, None, :], _ZERO3, _ZERO3, K, dist)
            out[ok] = uv.reshape(-1, 2)
        return out


@dataclass(frozen=True, eq=False)
class RigArrays:
    """A rig's cameras as camera-first arrays, for the stages that loop over views.

    K : (C, 3, 3) px; dist : (C, 5) OpenCV's k1 k2 p1 p2 k3; R : (C, 3, 3) and t : (C, 3) m,
    ``cam_from_world``; centres : (C, 3) m, world; sizes : C ImageSize (height, width).
    """

    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    centres: np.ndarray
    sizes: tuple


# --------------------------------------------------------------------------- reading


def load_rig(path: str | Path, *, units: Units | None = None) -> Rig:
    """Read a calibration TOML written by anipose, Pose2Sim, FreeMoCap, caliscope or us.

    path : the TOML file.
    units : unit of the file's translations, ``"m"`` or ``"mm"``; ``None`` (default)
        detects them (module docstring, "Units"). Overrides any units in the file.

    Returns a :class:`Rig` in file order, translations in metres.
    Raises :class:`InputError` naming the file and the problem for any unreadable or
    malformed file; ``ValueError`` for a bad ``units`` argument.
    """
    if units is not None and units not in _UNIT_SCALE:
        raise ValueError(f"units: expected 'm', 'mm' or None, got {units!r}")
    path = Path(path)
    doc = _read_toml(path)

    cameras_table = doc.get("cameras")
    if isinstance(cameras_table, dict) and cameras_table and all(
        isinstance(v, dict) for v in cameras_table.values()
    ):
        entries = _caliscope_entries(path, cameras_table)
        metadata: Mapping[str, Any] = {}
        format_units: Units | None = "m"  # caliscope always writes metres
    else:
        entries = _anipose_entries(path, doc)
        metadata = doc.get("metadata", {})
        if not isinstance(metadata, dict):
            raise InputError(path, "'metadata' must be a table")
        format_units = None

    parsed = [(label, name, _parse_camera_fields(path, label, table)) for label, name, table in entries]
    if units is None:
        units = format_units or _detect_units(path, metadata, [f["translation"] for _, _, f in parsed])
    scale = _UNIT_SCALE[units]

    cameras = []
    for label, name, f in parsed:
        try:
            cameras.append(
                Camera(name, f["size"], f["matrix"], f["distortions"], f["rotation"], f["translation"] * scale)
            )
        except ValueError as exc:  # Camera's own checks, e.g. R not a rotation
            raise InputError(path, f"camera {label!r}: {_camera_problem(str(exc))}") from None
    try:
        return Rig(tuple(cameras))
    except ValueError as exc:
        raise InputError(path, str(exc).removeprefix("rig: ")) from None


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise InputError(path, "calibration file not found") from None
    except IsADirectoryError:
        raise InputError(path, "is a directory, expected a calibration TOML file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read calibration file: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not a valid TOML file: {exc}") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a valid TOML file: not UTF-8 text") from None


def _anipose_entries(path: Path, doc: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(section label, camera name, table) of each camera in an anipose / Pose2Sim /
    FreeMoCap file, in file order."""
    entries = []
    for label, table in doc.items():
        if label == "metadata" or not isinstance(table, dict) or not (_CAMERA_KEYS & table.keys()):
            continue
        name = table.get("name", label)
        if not isinstance(name, str) or not name:
            raise InputError(path, f"camera {label!r}: 'name' must be a non-empty string, got {name!r}")
        entries.append((label, name, table))
    if not entries:
        raise InputError(
            path,
            "no camera sections found (expected [cam_N] / [<camera name>] tables with "
            "'matrix', 'size', 'distortions', 'rotation', 'translation', or caliscope [cameras.N])",
        )
    return entries


def _caliscope_entries(path: Path, cameras: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(label, camera name, table) of each caliscope ``[cameras.N]`` table.

    Cameras marked ``ignore = true`` are skipped. Names are ``cam_N``, the stem of
    caliscope's video files.
    """
    entries = []
    for key, table in cameras.items():
        label = f"cameras.{key}"
        ignore = table.get("ignore", False)
        if not isinstance(ignore, bool):
            raise InputError(path, f"camera {label!r}: 'ignore' must be true or false, got {ignore!r}")
        if not ignore:
            entries.append((label, f"cam_{key}", table))
    if not entries:
        raise InputError(path, "no camera sections found (every [cameras.N] table has ignore = true)")
    return entries


def _parse_camera_fields(path: Path, label: str, table: dict[str, Any]) -> dict[str, Any]:
    """Check one camera table; return size (ImageSize), matrix (3, 3), distortions (4|5,),
    rotation ((3,) Rodrigues or (3, 3)) and translation (3,) in file units."""
    where = f"camera {label!r}"
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise InputError(path, f"{where}: 'fisheye' must be true or false, got {fisheye!r}")
    if fisheye:
        raise InputError(path, f"{where}: fisheye lenses are not supported (fisheye = true)")
    for key in ("size", "matrix", "distortions", "rotation", "translation"):
        if key not in table:
            raise InputError(path, f"{where}: missing key '{key}'")

    size = _numbers(path, where, "size", table["size"], ((2,),), "[width, height]")
    # Pose2Sim writes sizes as floats (1088.0); round rather than refuse them.
    width, height = (int(round(s)) for s in size)
    if width <= 0 or height <= 0:
        raise InputError(path, f"{where}: 'size' must be positive [width, height], got {size.tolist()}")
    return {
        "size": ImageSize(height, width),
        "matrix": _numbers(path, where, "matrix", table["matrix"], ((3, 3),), "a 3x3 matrix"),
        "distortions": _numbers(
            path, where, "distortions", table["distortions"], ((4,), (5,)), "4 or 5 coefficients [k1, k2, p1, p2(, k3)]"
        ),
        "rotation": _numbers(
            path, where, "rotation", table["rotation"], ((3,), (3, 3)), "a Rodrigues 3-vector or a 3x3 matrix"
        ),
        "translation": _numbers(path, where, "translation", table["translation"], ((3,),), "a 3-vector"),
    }


def _numbers(
    path: Path, where: str, key: str, value: Any, shapes: tuple[tuple[int, ...], ...], expected: str
) -> np.ndarray:
    """``value`` as a finite float64 array of one of ``shapes``, else InputError."""
    if not _is_numeric_tree(value):
        raise InputError(path, f"{where}: '{key}' must be {expected} of numbers, got {_short(value)}")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except ValueError:  # ragged nested lists
        raise InputError(path, f"{where}: '{key}' must be {expected}, got a ragged array {_short(value)}") from None
    if arr.shape not in shapes:
        raise InputError(path, f"{where}: '{key}' must be {expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(path, f"{where}: '{key}' contains NaN or inf")
    return arr


def _is_numeric_tree(value: Any) -> bool:
    if isinstance(value, list):
        return all(_is_numeric_tree(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


#: Camera's field names and the file keys they come from.
_FIELD_KEYS: Final[dict[str, str]] = {
    "K": "'matrix'",
    "dist": "'distortions'",
    "R": "'rotation'",
    "t": "'translation'",
    "size": "'size'",
}


def _camera_problem(message: str) -> str:
    """A Camera ValueError in file terms: drop its ``camera <name>: `` prefix (the caller
    names the section) and say ``'rotation'`` where it says ``R``."""
    head, sep, tail = message.partition(": ")
    if sep and head.startswith("camera "):
        message = tail
    first, space, rest = message.partition(" ")
    return _FIELD_KEYS.get(first, first) + space + rest


def _detect_units(path: Path, metadata: Mapping[str, Any], translations: list[np.ndarray]) -> Units:
    """Units of an anipose-layout file without a ``units=`` override (module docstring)."""
    if "units" in metadata:
        value = metadata["units"]
        if not isinstance(value, str) or value not in _UNIT_SCALE:
            raise InputError(path, f"[metadata] units must be \"m\" or \"mm\", got {value!r}")
        return value  # type: ignore[return-value]
    if _FREEMOCAP_KEYS & metadata.keys():
        log.info("%s: FreeMoCap calibration, translations read as millimetres", path)
        return "mm"
    longest = max(float(np.linalg.norm(t)) for t in translations)
    if longest > MM_HEURISTIC_NORM:
        log.info(
            "%s: no units given and a translation is %.1f long (> %g): reading millimetres "
            "(pass units='m' to override)",
            path,
            longest,
            MM_HEURISTIC_NORM,
        )
        return "mm"
    return "m"


# --------------------------------------------------------------------------- writing


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` as an anipose ``calibration.toml`` (metres, ``[metadata] units = "m"``).

    Sections are ``[cam_0]``, ``[cam_1]``, ... in rig order (zero-padded from 11 cameras on,
    so that readers that sort section names, like aniposelib, keep the order). Floats are
    written with ``repr`` precision: :func:`load_rig` gives back the same cameras, K,
    distortion and t bit for bit and R to ~1e-15 (the Rodrigues round trip; a Camera's R
    that is orthonormal only to its 1e-6 tolerance comes back orthonormalised).
    Raises :class:`InputError` if the file cannot be written.
    """
    if not isinstance(rig, Rig):
        raise ValueError(f"rig: expected a Rig, got {type(rig).__name__}")
    path = Path(path)
    width = len(str(len(rig) - 1)) if len(rig) > 10 else 1
    doc: dict[str, Any] = {}
    for i, cam in enumerate(rig):
        doc[f"cam_{i:0{width}d}"] = {
            "name": cam.name,
            "size": [int(cam.size.width), int(cam.size.height)],
            "matrix": _floats(cam.K),
            "distortions": _floats(cam.dist),
            # Not cam.rvec: cv2.Rodrigues rounds rotations below ~1e-5 rad to zero.
            "rotation": _floats(Rotation.from_matrix(cam.R).as_rotvec()),
            "translation": _floats(cam.t),
        }
    doc["metadata"] = {"units": "m"}
    try:
        with path.open("wb") as fh:
            tomli_w.dump(doc, fh)
    except OSError as exc:
        raise InputError(path, f"cannot write calibration file: {exc.strerror or exc}") from None


def _floats(arr: np.ndarray) -> list[Any]:
    """Nested lists of Python floats (``-0.0`` kept; NaN cannot occur in a Camera)."""
    out = np.asarray(arr, dtype=np.float64).tolist()
    return out if isinstance(out, list) else [out]

