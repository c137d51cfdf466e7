"""The session folder: the project's on-disk format for a capture (README "Session folders").

    SESSION/
      calibration.toml          anipose layout, metres
      session.toml              fps, subject height, clothing colours (optional for real captures)
      videos/<cam>.mp4          or videos/<cam>/000000.png ...
      background/<cam>.png      the empty room from each camera (or background/<cam>/*.png)
      colors/<class>/*.png      patches of skin, shirt, trousers, socks; alpha 0 = not that class
      truth/                    ground truth, synthetic sessions only
      output/                   what ``blobmocap process`` writes

This module only knows paths and the small ``session.toml``; the stages never read files.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from blobmocap.errors import InputError

DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class SessionInfo:
    fps: float = DEFAULT_FPS
    height_m: float | None = None
    colors_rgb: dict[str, tuple[int, int, int]] | None = None


def write_session_info(root: Path, *, fps: float, height_m: float | None, colors_rgb: dict | None, extra: dict | None = None) -> None:
    doc: dict = {"session": {"fps": float(fps)}}
    if height_m is not None:
        doc["subject"] = {"height_m": float(height_m)}
    if colors_rgb:
        doc["colors_rgb"] = {k: [int(c) for c in v] for k, v in colors_rgb.items()}
    if extra:
        doc["source"] = {k: v for k, v in extra.items() if v is not None}
    with open(Path(root) / "session.toml", "wb") as f:
        tomli_w.dump(doc, f)


def read_session_info(root: Path) -> SessionInfo:
    """Read ``session.toml``; a missing file gives the defaults (30 fps, height unknown)."""
    path = Path(root) / "session.toml"
    if not path.exists():
        return SessionInfo()
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None
    try:
        fps = float(doc.get("session", {}).get("fps", DEFAULT_FPS))
        h = doc.get("subject", {}).get("height_m")
        height = None if h is None else float(h)
    except (TypeError, ValueError):
        raise InputError(path, "session.fps and subject.height_m must be numbers") from None
    if not fps > 0:
        raise InputError(path, f"session.fps must be positive, got {fps}")
    if height is not None and not 0.5 < height < 2.5:
        raise InputError(path, f"subject.height_m must be between 0.5 and 2.5 m, got {height}")
    colors = doc.get("colors_rgb")
    return SessionInfo(fps=fps, height_m=height, colors_rgb={k: tuple(v) for k, v in colors.items()} if colors else None)


@dataclass(frozen=True)
class SessionPaths:
    root: Path

    @property
    def calibration(self) -> Path:
        return self.root / "calibration.toml"

    @property
    def videos(self) -> Path:
        return self.root / "videos"

    @property
    def background(self) -> Path:
        return self.root / "background"

    @property
    def colors(self) -> Path:
        return self.root / "colors"

    @property
    def colors_model(self) -> Path:
        return self.root / "colors.toml"

    @property
    def truth(self) -> Path:
        return self.root / "truth"

    @property
    def output(self) -> Path:
        return self.root / "output"


def session_paths(root: Path) -> SessionPaths:
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "session folder not found")
    return SessionPaths(root)
