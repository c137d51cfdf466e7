"""SESSION/subject.toml: the subject measured by ``blobmocap subject`` (issue 14,
deliverable 2), read by ``process`` and ``live`` instead of the prior.

One table per quantity, metres, each with the value, its spread (the jackknife standard
error, m) and what it was measured from::

    [pose]                     # the calibration pose found (kind "T", "A" or "none")
    kind = "T"
    start_s = 0.0
    stop_s = 1.5

    [stature_m]
    value = 1.838
    spread = 0.0004
    from = "head blob, T-pose, 0.00-1.50 s (straight stance)"

Quantities (all optional; :data:`KEYS`): ``stature_m``, ``upper_arm_m``, ``forearm_m``,
``thigh_m``, ``shank_m``, ``half_span_m`` (what the runs use: the arm is ``half_span_m``
less the shoulders' half breadth where ``process`` measures the breadth), ``arm_m``,
``leg_m``, ``hand_span_m``, ``head_to_ankle_m`` (what they were derived from, for the
record). A person may write or edit the file: any
problem is an :class:`~blobmocap.errors.InputError` naming the file.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from blobmocap.errors import InputError

__all__ = ["FILE", "KEYS", "RANGES_M", "USED", "read_subject", "write_subject"]

FILE = "subject.toml"
#: Plausible values per quantity (m): outside is a mistake in the file, not a subject.
RANGES_M = {
    "stature_m": (1.0, 2.5), "upper_arm_m": (0.10, 0.60), "forearm_m": (0.10, 0.50), "thigh_m": (0.20, 0.75),
    "shank_m": (0.20, 0.75), "arm_m": (0.20, 1.10), "leg_m": (0.40, 1.50), "hand_span_m": (0.80, 2.60),
    "half_span_m": (0.35, 1.30), "head_to_ankle_m": (0.80, 2.20),
}
KEYS = tuple(RANGES_M)
#: The quantities a run takes from the file (the BodyDims field each replaces).
USED = {"upper_arm_m": "upper_arm", "forearm_m": "forearm", "thigh_m": "thigh", "shank_m": "shank"}


def read_subject(root: Path) -> dict | None:
    """``root/subject.toml`` as {"pose": {...}, quantity: {"value", "spread", "from"}}, or
    None when there is none. Raises InputError on a file that is not what it should be."""
    path = Path(root) / FILE
    if not path.exists():
        return None
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None
    out: dict = {"pose": doc.get("pose", {})}
    if not isinstance(out["pose"], dict):
        raise InputError(path, "[pose] must be a table")
    for key, entry in doc.items():
        if key == "pose":
            continue
        if key not in RANGES_M:
            raise InputError(path, f"unknown quantity {key!r} (expected some of {', '.join(KEYS)})")
        if not isinstance(entry, dict) or "value" not in entry:
            raise InputError(path, f"[{key}] must be a table with a value (m)")
        value, spread = entry["value"], entry.get("spread", 0.0)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(path, f"{key}.value must be a number of metres, got {value!r}")
        lo, hi = RANGES_M[key]
        if not lo <= value <= hi:
            raise InputError(path, f"{key}.value must be between {lo} and {hi} m, got {value}")
        if isinstance(spread, bool) or not isinstance(spread, int | float) or not (math.isfinite(spread) and spread >= 0):
            raise InputError(path, f"{key}.spread must be a number of metres >= 0, got {spread!r}")
        out[key] = {"value": float(value), "spread": float(spread), "from": str(entry.get("from", "subject.toml"))}
    return out


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_subject(root: Path, measured: dict, pose: dict) -> Path:
    """Write ``root/subject.toml``: ``measured`` {quantity: Measured (value, spread,
    source)}, ``pose`` {"kind", "start_s", "stop_s"}. Returns the path."""
    path = Path(root) / FILE
    lines = ["# The subject measured by `blobmocap subject` (metres; spread: the jackknife standard error over",
             "# five stretches of the frames, how steady the value is; from: what it was measured from).",
             "# process and live use stature_m (when session.toml gives no height), upper_arm_m, forearm_m,",
             "# thigh_m and shank_m instead of the prior and of measuring them.", "", "[pose]",
             f"kind = {_toml_str(pose['kind'])}"]
    lines += [f"{k} = {float(pose[k]):.3f}" for k in ("start_s", "stop_s") if pose.get(k) is not None]
    for key in KEYS:
        m = measured.get(key)
        if m is None:
            continue
        lines += ["", f"[{key}]", f"value = {m.value:.4f}", f"spread = {m.spread:.4f}", f"from = {_toml_str(m.source)}"]
    try:
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    except OSError as exc:
        raise InputError(path, f"cannot be written ({exc.strerror or exc})") from None
    return path
