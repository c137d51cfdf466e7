"""A session's inputs, read once at the edge: calibration, session info, videos, the
colour model's look-up table and the background models (METHOD.md §2, §3.1).

Every problem with them is an :class:`~blobmocap.errors.InputError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from blobmocap.errors import InputError

#: The subject's stature assumed when session.toml has none (m).
DEFAULT_HEIGHT_M = 1.70


@dataclass(frozen=True, eq=False)
class SessionInputs:
    """paths: io.session.SessionPaths; rig: calib.rig.Rig; info: io.session.SessionInfo;
    videos: one video file or PNG folder per camera (rig order; empty for live cameras);
    n_frames: frames per video (0 without videos); lut: the colour look-up table;
    backgrounds: camera name -> background model at the internal resolution;
    height_m: the subject's stature (session.toml's, or DEFAULT_HEIGHT_M)."""

    paths: object
    rig: object
    info: object
    videos: list
    n_frames: int
    lut: object
    backgrounds: dict
    height_m: float

    def as_tuple(self):
        """(paths, rig, info, videos, n_frames, lut, backgrounds), the older order."""
        return self.paths, self.rig, self.info, self.videos, self.n_frames, self.lut, self.backgrounds


def open_videos(paths, rig, summary=None, same_length: bool = True) -> tuple[list[Path], int]:
    """The session's video per camera and their common frame count (``same_length``
    False: videos of different lengths are warned about and the longest counts; live
    replays go on with the cameras that still have frames)."""
    from blobmocap.io.video import count_frames, find_video, iter_frames  # noqa: PLC0415

    sources = []
    counts = []
    for cam in rig:
        p = find_video(paths.videos, cam.name)
        if p is None:
            raise InputError(paths.videos, f"no video for camera {cam.name} (expected {cam.name}.mp4 or {cam.name}/*.png)")
        n = count_frames(p)
        if n == 0:
            raise InputError(p, "camera has no frames")
        first = next(iter(iter_frames(p)))
        if first is None or first.shape[:2] != tuple(cam.size):
            got = "unreadable" if first is None else f"{first.shape[1]}x{first.shape[0]}"
            raise InputError(p, f"frame size {got} disagrees with the calibration ({cam.size.width}x{cam.size.height})")
        sources.append(p)
        counts.append(n)
    if len(set(counts)) > 1:
        detail = ", ".join(f"{c.name}: {n}" for c, n in zip(rig, counts))
        if same_length or summary is None:
            raise InputError(paths.videos, f"cameras have different frame counts ({detail})")
        summary.warn(f"{paths.videos}: cameras have different frame counts ({detail})")
    return sources, max(counts)


def check_video_rates(videos: list[Path], fps: float, summary) -> None:
    """Warn once per video whose container's own rate disagrees with session.toml's fps
    by more than 1 % (every window of the stages is converted with that fps)."""
    from blobmocap.io.video import VIDEO_SUFFIXES  # noqa: PLC0415

    import av  # noqa: PLC0415

    for p in videos:
        if Path(p).suffix.lower() not in VIDEO_SUFFIXES:
            continue
        try:
            with av.open(str(p)) as container:
                stream = container.streams.video[0]
                rate = stream.average_rate or stream.guessed_rate
        except (av.error.FFmpegError, OSError, IndexError):
            continue
        if rate and abs(float(rate) - fps) > 0.01 * fps:
            summary.warn(f"{p}: the video's own rate is {float(rate):.3g} fps, session.toml says {fps:.3g}; "
                         "the session's fps is used")


def learn_colours(paths, colors_rgb: dict | None, summary=None, patches: dict | None = None):
    """Learn the colour model from ``paths.colors`` (or the ``patches`` already read from
    it) and write ``paths.colors_model`` with the hash of its inputs
    (:func:`~blobmocap.colour.colour_inputs_sha256`). The separability report's warnings
    go to ``summary``. Returns (model, report text)."""
    from blobmocap.colour import (  # noqa: PLC0415
        colour_inputs_sha256,
        learn_colour_model,
        load_patches,
        save_colour_model,
        separability_report,
    )

    if patches is None:
        patches = load_patches(paths.colors)
    model = learn_colour_model(patches)
    report, _ = separability_report(model, patches)
    if summary is not None:
        for line in report.splitlines():
            if line.lower().startswith("warning"):
                summary.warn(line)
    try:
        save_colour_model(model, paths.colors_model, inputs_sha256=colour_inputs_sha256(paths.colors, colors_rgb))
    except OSError as exc:
        raise InputError(paths.colors_model, f"cannot write the colour model ({exc.strerror or exc})") from None
    return model, report


def colour_lut(paths, summary, colors_rgb: dict | None = None):
    """The colour model's look-up table: colors.toml, or learnt from colors/ (and saved).

    A colors.toml whose recorded input hash differs from that of colors/ and session.toml's
    ``colors_rgb`` now (patches or colours changed since it was learnt), or that has no hash
    while colors/ holds patches to learn from, is relearnt with one warning: a stale model
    would otherwise mislabel pixels silently. Without colors/ (a hand-written model) it is
    used as it is."""
    from blobmocap.colour import (  # noqa: PLC0415
        build_lut,
        colour_inputs_sha256,
        load_colour_model,
        load_patches,
        stored_inputs_sha256,
    )

    if paths.colors_model.exists():
        model = load_colour_model(paths.colors_model)
        now = colour_inputs_sha256(paths.colors, colors_rgb)
        stored = stored_inputs_sha256(paths.colors_model)
        if now is not None and stored != now:
            if stored is None:
                why = "records no hash of the patches it was learnt from"
            else:
                why = f"was learnt from other patches or colours than {paths.colors}/ and session.toml have now"
            try:
                patches = load_patches(paths.colors)
            except InputError:
                if stored is None:
                    return _checked_lut(paths, model, build_lut)  # no usable patches: the file as it is
                raise
            # a colors.toml that cannot be rewritten is an error, not a stale model used silently
            model, _ = learn_colours(paths, colors_rgb, summary, patches)
            summary.warn(f"{paths.colors_model}: {why}; relearnt from {paths.colors}/ and rewritten")
    else:
        model, _ = learn_colours(paths, colors_rgb, summary)
    return _checked_lut(paths, model, build_lut)


def _checked_lut(paths, model, build_lut):
    missing = [c for c in ("skin", "shirt", "socks") if c not in model.classes]
    if missing:
        raise InputError(paths.colors_model, f"colour model lacks class(es) {', '.join(missing)}")
    return build_lut(model)


def load_inputs(root: Path, summary, internal_width: int = 320, *, videos: bool = True,
                same_length: bool = True, warn_height: bool = True) -> SessionInputs:
    """Read a session's calibration, info, videos (unless ``videos`` is False: live
    cameras; ``same_length``: see :func:`open_videos`), colour LUT and background models.

    Without a height in session.toml, ``height_m`` is DEFAULT_HEIGHT_M, with a warning
    unless ``warn_height`` is False (the offline run measures the stature and warns itself)."""
    from blobmocap.background import load_backgrounds  # noqa: PLC0415
    from blobmocap.calib.rig import load_rig  # noqa: PLC0415
    from blobmocap.io.session import read_session_info, session_paths  # noqa: PLC0415
    from blobmocap.types import ImageSize  # noqa: PLC0415

    paths = session_paths(root)
    if not paths.calibration.exists():
        raise InputError(paths.calibration, "calibration file not found")
    rig = load_rig(paths.calibration)
    info = read_session_info(paths.root)
    sources, n_frames = open_videos(paths, rig, summary, same_length) if videos else ([], 0)
    if sources:
        check_video_rates(sources, info.fps, summary)
    lut = colour_lut(paths, summary, info.colors_rgb)
    if not paths.background.is_dir():
        raise InputError(paths.background, "background folder not found (one empty-room image per camera)")
    c0 = rig[0]
    size = ImageSize(round(c0.size.height * internal_width / c0.size.width), internal_width)
    backgrounds = load_backgrounds(paths.background, list(rig.names), size=size)
    if info.height_m is not None:
        height = info.height_m
    else:
        height = DEFAULT_HEIGHT_M
        if warn_height:
            summary.warn(f"{paths.root / 'session.toml'}: no subject height; assuming {DEFAULT_HEIGHT_M:.2f} m")
    return SessionInputs(paths, rig, info, sources, n_frames, lut, backgrounds, height)


def load_pipeline_inputs(root: Path, summary, internal_width: int = 320):
    """:func:`load_inputs` as the tuple (paths, rig, info, videos, n_frames, lut, backgrounds)."""
    return load_inputs(root, summary, internal_width).as_tuple()
