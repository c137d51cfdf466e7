"""Frame sources for the live runtime: the seed's ICM (image capture module, METHOD.md §1).

In the seed one ICM per view grabs a colour image and hands it to that view's 2DPM. Here a
:class:`Source` is that grab for one camera: the live runner opens one per camera in its
worker and calls :meth:`Source.read` in a loop. Resizing to the internal resolution is the
capture stage's job, not the source's.

Every source delivers :class:`SourceFrame`\\ s:

    camera : the calibration entry name of the camera
    frame  : int, sequence number from 0, counting every frame the source delivered or
             skipped (a skipped frame's number is never delivered)
    t_us   : int, capture time in µs on the live clock, ``time.monotonic_ns() // 1000``
             (:func:`monotonic_us`)
    image  : (H, W, 3) uint8 BGR, or None for a frame that is missing or corrupt; the stream
             goes on after it (ARCHITECTURE.md rule 4: a view with nothing still answers)

Sources:

- :class:`FileSource`: an MP4 or a PNG folder, unpaced (as fast as it decodes) or paced at
  its frame rate (``realtime=True``); frame ``f`` carries the scheduled time
  ``t0_us + round(f * 1e6 / fps)`` either way, so the cameras of one session share capture
  times. A paced reader late by more than a frame period skips to the newest due frame
  (latest wins, ARCHITECTURE.md rule 5) and counts the skipped ones in ``dropped``.
- :class:`MemorySource`: preloaded images, cycled, paced like a file (the benchmark's source).
- :class:`DeviceSource`: a camera through ``cv2.VideoCapture`` (device index or URL); a
  failing device gives image-None frames and is reopened, never an exception.

Helpers: :func:`parse_camera_args` binds the CLI's ``--camera`` values to calibration
names, :func:`session_sources` replays a session folder as live cameras, :func:`video_rate`
reads a container's own frame rate.

No threads here: a source blocks in ``read`` (pacing, reconnecting); concurrency lives in
``runtime/``.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import av
import cv2
import numpy as np

from blobmocap.calib.rig import Rig
from blobmocap.conventions import US_PER_S, time_us
from blobmocap.errors import InputError
from blobmocap.io.session import read_session_info, session_paths
from blobmocap.io.video import _open_video, find_video
from blobmocap.types import ImageSize


def monotonic_us() -> int:
    """The live clock: ``time.monotonic_ns() // 1000``, µs (the ``t_us`` of live frames)."""
    return time.monotonic_ns() // 1000


def _sleep_until_us(t_us: int) -> None:
    wait = t_us - monotonic_us()
    if wait > 0:
        time.sleep(wait / US_PER_S)


@dataclass(frozen=True)
class SourceFrame:
    """One camera's frame as a source delivers it.

    camera : calibration entry name.
    frame : sequence number, from 0; counts frames delivered or skipped by the source.
    t_us : capture time, µs, live clock (:func:`monotonic_us`).
    image : (H, W, 3) uint8 BGR, or None when this frame is missing or corrupt.
    """

    camera: str
    frame: int
    t_us: int
    image: np.ndarray | None


class Source:
    """One camera's frames: ``open()``, then ``read()`` until it returns None, ``close()``.

    camera : calibration entry name.
    fps : nominal frame rate, frames/s, or None when unknown.
    dropped : frames skipped to keep up with the clock (paced sources), counted.

    ``read`` never raises for a corrupt or missing frame: it delivers a frame with image
    None. It returns None only at the end of a finite input or after ``close``.
    Also a context manager (``with FileSource(...) as src``) and an iterator of frames.
    """

    camera: str
    fps: float | None = None
    dropped: int = 0

    def open(self) -> "Source":
        return self

    def read(self) -> SourceFrame | None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> "Source":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def __iter__(self) -> Iterator[SourceFrame]:
        while (item := self.read()) is not None:
            yield item


#: A not-yet-decoded frame: called only for frames that are delivered (a skipped PNG is
#: never read; a skipped video frame is decoded, H.264 needs that, but not converted).
_Loader = Callable[[], np.ndarray | None]


class _PacedSource(Source):
    """A finite sequence of frames with nominal times ``t0_us + f / fps``, optionally paced."""

    def __init__(self, camera: str, fps: float, *, realtime: bool, t0_us: int | None, start_frame: int) -> None:
        if not (isinstance(fps, (int, float, np.number)) and np.isfinite(fps) and fps > 0):
            raise ValueError(f"{camera}: fps: expected a positive number, got {fps!r}")
        if start_frame < 0:
            raise ValueError(f"{camera}: start_frame: expected >= 0, got {start_frame}")
        self.camera = camera
        self.fps = float(fps)
        self.realtime = realtime
        self.t0_us = t0_us
        self.start_frame = int(start_frame)
        self.dropped = 0
        self._loaders: Iterator[_Loader] | None = None
        self._next = 0  # number of the next frame the loader iterator gives

    def _frames(self) -> Iterator[_Loader]:
        raise NotImplementedError

    def open(self) -> "_PacedSource":
        self.close()
        if self.t0_us is None:
            # Fixed once, at the first open: a reopened source keeps its clock.
            self.t0_us = monotonic_us()
        self._loaders = self._frames()
        self._next = 0
        for _ in range(self.start_frame):
            if next(self._loaders, None) is None:
                break
            self._next += 1
        return self

    def _release_us(self, f: int) -> int:
        return self.t0_us + time_us(f, self.fps)

    def next_due_us(self) -> int | None:
        """When the next frame is released (paced sources), else None (read now)."""
        if not self.realtime or self._loaders is None:
            return None
        return self._release_us(self._next)

    def read(self) -> SourceFrame | None:
        if self._loaders is None:
            return None
        f = self._next
        skip = 0
        if self.realtime:
            now = monotonic_us()
            if now - self._release_us(f) > US_PER_S / self.fps:
                # Late by more than one period: jump to the newest frame already due.
                newest = int((now - self.t0_us) * self.fps // US_PER_S)
                while self._release_us(newest) > now:  # guard the float floor
                    newest -= 1
                skip = max(0, newest - f)
            else:
                _sleep_until_us(self._release_us(f))
        for _ in range(skip):
            if next(self._loaders, None) is None:
                return self._end()
            self._next += 1
            self.dropped += 1
        load = next(self._loaders, None)
        if load is None:
            return self._end()
        f = self._next
        self._next += 1
        return SourceFrame(self.camera, f, self._release_us(f), load())

    def _end(self) -> None:
        self.close()
        return None

    def close(self) -> None:
        if self._loaders is not None:
            close = getattr(self._loaders, "close", None)
            if close is not None:
                close()  # a generator: releases the open container
            self._loaders = None


class FileSource(_PacedSource):
    """The frames of a video file (MP4 through PyAV) or a PNG folder.

    path : a video file or a folder of ``*.png`` (sorted by name).
    camera : calibration entry name.
    fps : nominal rate, frames/s; None takes the container's own (:func:`video_rate`).
    realtime : pace delivery: frame f is released at ``t0_us + f / fps``; a reader late by
        more than one period skips to the newest due frame and counts ``dropped``.
    t0_us : live-clock time of frame 0, µs; None = the clock at the first ``open``. Give
        every camera of a rig the same value so that frame f shares one capture time, and
        give a restarted worker the value its predecessor had.
    start_frame : frames to skip at open (a restarted worker resuming); numbering and
        times stay those of the file (the first frame delivered is ``start_frame``).

    An unreadable PNG gives image None and the folder goes on; a video that fails to
    decode mid-file ends there (``read`` returns None: the file ends early). A file that
    cannot be opened at all raises InputError at ``open``.
    """

    def __init__(
        self,
        path: Path | str,
        camera: str,
        fps: float | None,
        realtime: bool = False,
        t0_us: int | None = None,
        start_frame: int = 0,
    ) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(self.path, "video file or PNG folder not found")
        if fps is None:
            fps = video_rate(self.path)
            if fps is None:
                raise InputError(self.path, "frame rate unknown: give fps")
        super().__init__(camera, fps, realtime=realtime, t0_us=t0_us, start_frame=start_frame)

    def open(self) -> "FileSource":
        if not self.path.is_dir():
            _open_video(self.path)[0].close()  # raise InputError now, not at the first read
        super().open()
        return self

    def _frames(self) -> Iterator[_Loader]:
        if self.path.is_dir():
            for p in sorted(self.path.glob("*.png")):
                yield lambda p=p: cv2.imread(str(p), cv2.IMREAD_COLOR)
            return
        container, stream = _open_video(self.path)
        with container:
            stream.thread_type = "AUTO"
            try:
                for frame in container.decode(stream):
                    yield lambda frame=frame: frame.to_ndarray(format="bgr24")
            except av.error.FFmpegError:
                return  # the decoder cannot resynchronise reliably: the file ends here


class MemorySource(_PacedSource):
    """Preloaded frames, cycled ``loops`` times (frame numbers run on across loops).

    images : sequence of N (H, W, 3) uint8 BGR arrays (None entries are delivered as missing
        frames); the arrays are delivered as they are, not copied.
    fps, realtime, t0_us, start_frame : as for :class:`FileSource` (frame numbers run on
        across loops, so a restarted camera resumes mid-loop).
    loops : how many times the sequence is delivered, >= 1.
    """

    def __init__(
        self,
        images: Sequence[np.ndarray | None],
        camera: str,
        fps: float,
        realtime: bool = False,
        loops: int = 1,
        t0_us: int | None = None,
        start_frame: int = 0,
    ) -> None:
        images = list(images)
        if not images:
            raise ValueError(f"{camera}: images: expected at least one image, got none")
        for i, img in enumerate(images):
            if img is not None and (img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8):
                raise ValueError(f"{camera}: images[{i}]: expected (H, W, 3) uint8, got {img.shape} {img.dtype}")
        if loops < 1:
            raise ValueError(f"{camera}: loops: expected >= 1, got {loops}")
        super().__init__(camera, fps, realtime=realtime, t0_us=t0_us, start_frame=start_frame)
        self.images = images
        self.loops = int(loops)

    def _frames(self) -> Iterator[_Loader]:
        for _ in range(self.loops):
            for img in self.images:
                yield lambda img=img: img


class DeviceSource(Source):
    """A live camera through OpenCV's ``cv2.VideoCapture``.

    spec : device index (int) or URL / path string (``rtsp://...``, ``http://...``, a file).
    camera : calibration entry name.
    size : the calibration's ImageSize(height, width); a frame of another size is delivered
        as image None, with one warning in ``warnings``. None = no check.
    retry_s : seconds between reopen attempts while the device is failing.

    t_us is the live clock right after the grab. A device that cannot be opened, or whose
    read fails, never raises: ``connected`` turns False, ``read`` delivers an image-None
    frame at most once per ``retry_s`` (it blocks up to ``retry_s`` meanwhile) and reopens
    the device each time; when it answers again, ``connected`` turns True and frames flow.
    It never ends by itself: ``read`` returns None only after ``close``. (A file path
    therefore restarts from its beginning, after one gap, when it reaches its end.)
    """

    def __init__(self, spec: int | str, camera: str, size: ImageSize | None = None, retry_s: float = 1.0) -> None:
        if not retry_s > 0:
            raise ValueError(f"{camera}: retry_s: expected > 0 s, got {retry_s}")
        self.spec = spec
        self.camera = camera
        self.size = size
        self.retry_s = float(retry_s)
        self.fps = None
        self.dropped = 0
        self.connected = False
        self.warnings: list[str] = []
        self._cap: cv2.VideoCapture | None = None
        self._open = False
        self._frame = 0
        self._next_try_us = 0
        self._gap_due = False  # a failure seen at open() owes the reader one gap frame

    def _connect(self) -> bool:
        cap = cv2.VideoCapture(self.spec)
        if not cap.isOpened():
            cap.release()
            return False
        self._cap = cap
        rate = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(rate) if rate and rate > 0 else self.fps
        return True

    def _disconnect(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self.connected = False
        self._next_try_us = monotonic_us() + round(self.retry_s * US_PER_S)

    def open(self) -> "DeviceSource":
        self.close()
        self._open = True
        self.connected = self._connect()
        if not self.connected:
            self._disconnect()
            self._gap_due = True
        return self

    def _gap(self) -> SourceFrame:
        item = SourceFrame(self.camera, self._frame, monotonic_us(), None)
        self._frame += 1
        return item

    def read(self) -> SourceFrame | None:
        if not self._open:
            return None
        if self._cap is None:
            if self._gap_due:
                self._gap_due = False
                return self._gap()
            _sleep_until_us(self._next_try_us)
            if not self._connect():
                self._disconnect()
                return self._gap()
            self.connected = True
        ok, image = self._cap.read()
        t_us = monotonic_us()
        if not ok or image is None:
            self._disconnect()
            return self._gap()
        if self.size is not None and image.shape[:2] != (self.size.height, self.size.width):
            if not self.warnings:
                self.warnings.append(
                    f"{self.camera}: device {self.spec!r} delivers {image.shape[1]}x{image.shape[0]} frames, "
                    f"the calibration expects {self.size.width}x{self.size.height}; frames dropped as missing"
                )
            image = None
        item = SourceFrame(self.camera, self._frame, t_us, image)
        self._frame += 1
        return item

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None
        self._open = False
        self.connected = False
        self._gap_due = False


#: A ``--camera`` key that is meant as a camera name (a bare URL may contain '=' too).
_NAME_LIKE = re.compile(r"[A-Za-z0-9_.\-]+")


def parse_camera_args(specs: Sequence[str], names: tuple[str, ...]) -> dict[str, int | str]:
    """Bind the CLI's ``--camera`` values to calibration entry names.

    specs : the ``--camera`` values: ``NAME=SOURCE`` (``cam_0=0``, ``cam_1=rtsp://...``)
        or a bare ``SOURCE`` (``0``), bound to the calibration's cameras in order. A source
        of digits only is a device index (int), anything else a URL or path (str).
    names : the calibration's camera names, in order.

    Returns {name: source} in calibration order (cameras without a source are absent).
    Raises InputError for an unknown name, a name or source given twice, an empty source,
    more bare sources than cameras, or bare and named values mixed.
    """
    named: dict[str, int | str] = {}
    bare: list[int | str] = []
    for spec in specs:
        key, sep, value = spec.partition("=")
        if sep and _NAME_LIKE.fullmatch(key):
            if key not in names:
                raise InputError(f"--camera {spec}", f"no camera {key!r} in the calibration (cameras: {', '.join(names)})")
            if key in named:
                raise InputError(f"--camera {spec}", f"camera {key!r} given twice")
            if not value:
                raise InputError(f"--camera {spec}", "expected NAME=SOURCE with a device index or URL after '='")
            named[key] = _source_value(value)
        else:
            if not spec.strip():
                raise InputError("--camera", "empty value (expected a device index, a URL or NAME=SOURCE)")
            bare.append(_source_value(spec))
    if named and bare:
        raise InputError("--camera", "give every --camera as NAME=SOURCE, or every one as a bare SOURCE bound in calibration order, not both")
    if len(bare) > len(names):
        raise InputError("--camera", f"{len(bare)} cameras given but the calibration has {len(names)} ({', '.join(names)})")
    bound = named or dict(zip(names, bare))
    seen: dict[int | str, str] = {}
    for name, src in bound.items():
        if src in seen:
            raise InputError(f"--camera {src}", f"the same source is given for {seen[src]} and {name}")
        seen[src] = name
    return {n: bound[n] for n in names if n in bound}


def _source_value(text: str) -> int | str:
    text = text.strip()
    return int(text) if text.isdigit() else text


def session_sources(
    session_root: Path | str,
    rig: Rig,
    *,
    realtime: bool,
    t0_us: int | None,
    start_frame: int = 0,
) -> list[FileSource]:
    """The session's videos as live sources, one :class:`FileSource` per rig camera, rig order.

    fps comes from ``session.toml``; all sources share ``t0_us`` (None = the live clock now,
    fixed once here) so that their frame f carries one capture time. Sources are returned
    unopened. InputError when a camera has no video.
    """
    paths = session_paths(Path(session_root))
    fps = read_session_info(paths.root).fps
    if t0_us is None:
        t0_us = monotonic_us()
    out = []
    for name in rig.names:
        p = find_video(paths.videos, name)
        if p is None:
            raise InputError(paths.videos, f"no video for camera {name} (expected {name}.mp4 or {name}/*.png)")
        out.append(FileSource(p, name, fps, realtime=realtime, t0_us=t0_us, start_frame=start_frame))
    return out


def video_rate(path: Path | str) -> float | None:
    """The container's own frame rate of a video file, frames/s; None for a PNG folder or
    when the container does not say. InputError when the file cannot be opened."""
    path = Path(path)
    if path.is_dir():
        return None
    container, stream = _open_video(path)
    with container:
        rate = stream.average_rate or stream.guessed_rate
    return float(rate) if rate else None
