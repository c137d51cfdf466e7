"""Video and image-sequence reading and writing for session folders.

Videos are H.264 in fragmented MP4 written through PyAV (OpenCV's own writer lacks
H.264 here, see DEPENDENCIES.md). Fragmented MP4 keeps a file readable up to its last
fragment when the writer is killed, so a recording is never lost whole.
Frames go in and come out as (H, W, 3) uint8 BGR arrays.
"""

from __future__ import annotations

from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from blobmocap.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")


class VideoWriter:
    """Writes BGR frames to an H.264 MP4 (``path`` ends .mp4) or a PNG folder."""

    def __init__(self, path: Path, fps: float, *, crf: int = 17) -> None:
        self.path = Path(path)
        self.fps = fps
        self.crf = crf
        self._container = None
        self._stream = None
        self._count = 0
        self._png = self.path.suffix == ""
        if self._png:
            self.path.mkdir(parents=True, exist_ok=True)

    def write(self, image: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 BGR frame."""
        if self._png:
            cv2.imwrite(str(self.path / f"{self._count:06d}.png"), image)
        else:
            if self._container is None:
                self._open(image.shape[1], image.shape[0])
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        self._count += 1

    def _open(self, width: int, height: int) -> None:
        self._container = av.open(
            str(self.path), "w", options={"movflags": "frag_keyframe+empty_moov+default_base_moof"}
        )
        stream = self._container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1001))
        stream.width, stream.height = width, height
        stream.pix_fmt = "yuv420p"
        # keyframes every second so that a killed file loses at most a second
        stream.options = {"crf": str(self.crf), "preset": "veryfast", "g": str(max(1, round(self.fps)))}
        self._stream = stream

    def close(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
            self._container = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def find_video(videos_dir: Path, cam: str) -> Path | None:
    """The video file or PNG folder of camera ``cam`` in ``videos_dir``, or None."""
    folder = videos_dir / cam
    if folder.is_dir():
        return folder
    for suf in VIDEO_SUFFIXES:
        p = videos_dir / f"{cam}{suf}"
        if p.is_file():
            return p
    return None


def _open_video(path: Path):
    """(container, first video stream) of a video file; InputError when it has none."""
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as exc:
        raise InputError(path, f"cannot open video ({exc.__class__.__name__}: {exc})") from None
    if not container.streams.video:
        container.close()
        raise InputError(path, "no video stream in file")
    return container, container.streams.video[0]


def count_frames(path: Path) -> int:
    """Number of decodable frames of a video file or PNG folder."""
    path = Path(path)
    if path.is_dir():
        return len(sorted(path.glob("*.png")))
    # Count packets without decoding them (a decode pass would double the run time).
    container, stream = _open_video(path)
    with container:
        return sum(1 for packet in container.demux(stream) if packet.size > 0)


def iter_frames(path: Path) -> Iterator[np.ndarray]:
    """Yield (H, W, 3) uint8 BGR frames of a video file or PNG folder, in order.

    A frame that fails to decode ends the iteration for a file (the decoder cannot
    resynchronise reliably); in a PNG folder an unreadable image yields ``None`` so
    that the caller can record the gap and carry on.
    """
    path = Path(path)
    if path.is_dir():
        for p in sorted(path.glob("*.png")):
            yield cv2.imread(str(p), cv2.IMREAD_COLOR)
        return
    container, stream = _open_video(path)
    with container:
        stream.thread_type = "AUTO"
        try:
            for frame in container.decode(stream):
                yield frame.to_ndarray(format="bgr24")
        except av.error.FFmpegError:
            return


def video_size(path: Path) -> tuple[int, int] | None:
    """(height, width) of the first frame, or None when there is none."""
    for img in iter_frames(path):
        if img is not None:
            return img.shape[0], img.shape[1]
    return None
