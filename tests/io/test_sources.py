"""Frame sources (io/sources.py): order, times, gaps, pacing, skipping, reconnecting.

Frames carry their number as a grey level (20 per frame) so that order survives H.264;
decoded levels are within ±3 of what was written (crf 17). Timing assertions are loose
(the machine is shared): a paced 10-frame run at 50 fps lasts 0.18 s, asserted in
(0.15, 1.0) s.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from blobmocap.errors import InputError
from blobmocap.io.session import write_session_info
from blobmocap.io.sources import (
    DeviceSource,
    FileSource,
    MemorySource,
    SourceFrame,
    monotonic_us,
    parse_camera_args,
    session_sources,
    video_rate,
)
from blobmocap.io.video import VideoWriter
from blobmocap.types import ImageSize

H, W = 48, 64
LEVEL = 20  # grey level per frame number


def grey(i: int) -> np.ndarray:
    return np.full((H, W, 3), LEVEL * i, np.uint8)


def level(img: np.ndarray) -> int:
    return int(round(float(img.mean()) / LEVEL))


@pytest.fixture
def mp4(tmp_path: Path) -> Path:
    path = tmp_path / "cam_0.mp4"
    with VideoWriter(path, 50.0) as w:
        for i in range(10):
            w.write(grey(i))
    return path


@pytest.fixture
def png_dir(tmp_path: Path) -> Path:
    """Five PNGs; 000002.png is corrupt."""
    folder = tmp_path / "pngs"
    with VideoWriter(folder, 25.0) as w:
        for i in range(5):
            w.write(grey(i))
    (folder / "000002.png").write_bytes(b"not a png at all")
    return folder


def cv2_mp4(path: Path, n: int, size: tuple[int, int] = (H, W)) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, (size[1], size[0]))
    for i in range(n):
        w.write(np.full((*size, 3), LEVEL * i, np.uint8))
    w.release()
    return path


def read_all(src) -> list[SourceFrame]:
    with src:
        return list(src)


def test_mp4_frames_in_order_with_nominal_times(mp4: Path) -> None:
    frames = read_all(FileSource(mp4, "cam_0", 50.0, t0_us=1_000_000))
    assert [f.frame for f in frames] == list(range(10))
    assert [level(f.image) for f in frames] == list(range(10))
    assert all(f.camera == "cam_0" and f.image.shape == (H, W, 3) and f.image.dtype == np.uint8 for f in frames)
    assert [f.t_us for f in frames] == [1_000_000 + 20_000 * i for i in range(10)]


def test_fps_none_takes_the_containers_rate(mp4: Path) -> None:
    assert video_rate(mp4) == pytest.approx(50.0)
    assert FileSource(mp4, "cam_0", None).fps == pytest.approx(50.0)


def test_png_folder_corrupt_frame_is_none_and_stream_goes_on(png_dir: Path) -> None:
    frames = read_all(FileSource(png_dir, "cam_1", 25.0, t0_us=0))
    assert [f.frame for f in frames] == [0, 1, 2, 3, 4]
    assert frames[2].image is None
    assert [level(f.image) for i, f in enumerate(frames) if i != 2] == [0, 1, 3, 4]
    assert [f.t_us for f in frames] == [0, 40_000, 80_000, 120_000, 160_000]
    assert video_rate(png_dir) is None


def test_truncated_mp4_ends_early_without_raising(mp4: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mp4"
    data = mp4.read_bytes()
    cut.write_bytes(data[: len(data) * 6 // 10])
    frames = read_all(FileSource(cut, "cam_0", 50.0, t0_us=0))
    assert len(frames) < 10
    assert [f.frame for f in frames] == list(range(len(frames)))


def test_missing_or_unreadable_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        FileSource(tmp_path / "nope.mp4", "cam_0", 30.0)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"garbage")
    with pytest.raises(InputError):
        FileSource(bad, "cam_0", 30.0).open()


def test_start_frame_resumes_with_the_files_numbers_and_times(mp4: Path) -> None:
    frames = read_all(FileSource(mp4, "cam_0", 50.0, t0_us=0, start_frame=7))
    assert [f.frame for f in frames] == [7, 8, 9]
    assert [level(f.image) for f in frames] == [7, 8, 9]
    assert [f.t_us for f in frames] == [140_000, 160_000, 180_000]
    assert read_all(FileSource(mp4, "cam_0", 50.0, start_frame=20)) == []


def test_realtime_paces_at_the_frame_rate(mp4: Path) -> None:
    t0 = monotonic_us()
    src = FileSource(mp4, "cam_0", 50.0, realtime=True, t0_us=t0)
    start = time.monotonic()
    frames = read_all(src)
    elapsed = time.monotonic() - start
    assert 0.15 < elapsed < 1.0
    # released no earlier than scheduled; t_us is the schedule, not the wall clock
    assert [f.t_us for f in frames] == [t0 + 20_000 * f.frame for f in frames]
    assert len(frames) + src.dropped == 10


def test_a_late_reader_skips_to_the_newest_frame_and_counts_dropped(mp4: Path) -> None:
    src = FileSource(mp4, "cam_0", 50.0, realtime=True).open()
    first = src.read()
    assert first.frame == 0
    time.sleep(0.1)  # five periods late
    late = src.read()
    assert late.frame >= 3  # ≈ 5; at least 2 periods passed for sure
    assert level(late.image) == late.frame
    assert src.dropped == late.frame - 1
    rest = list(src)
    assert len(rest) + 2 + src.dropped == 10
    src.close()


def test_memory_source_loops_and_numbers_run_on() -> None:
    images = [grey(i) for i in range(3)]
    src = MemorySource(images, "cam_2", 100.0, loops=3, t0_us=5)
    frames = read_all(src)
    assert [f.frame for f in frames] == list(range(9))
    assert [level(f.image) for f in frames] == [0, 1, 2] * 3
    assert [f.t_us for f in frames] == [5 + 10_000 * i for i in range(9)]
    assert frames[0].image is images[0]  # not copied


def test_memory_source_paced_and_checked() -> None:
    start = time.monotonic()
    frames = read_all(MemorySource([grey(0), None], "cam_2", 50.0, realtime=True, loops=5))
    assert 0.15 < time.monotonic() - start < 1.0
    assert all((f.image is None) == (f.frame % 2 == 1) for f in frames)  # None entries stay gaps
    with pytest.raises(ValueError, match="loops"):
        MemorySource([grey(0)], "c", 30.0, loops=0)
    with pytest.raises(ValueError, match=r"images\[0\]"):
        MemorySource([np.zeros((4, 4), np.uint8)], "c", 30.0)
    with pytest.raises(ValueError, match="fps"):
        MemorySource([grey(0)], "c", 0.0)


def test_session_sources_one_per_camera_sharing_t0(tmp_path: Path, rig4) -> None:
    write_session_info(tmp_path, fps=25.0, height_m=None, colors_rgb=None)
    for name in rig4.names:
        with VideoWriter(tmp_path / "videos" / name, 25.0) as w:
            for i in range(3):
                w.write(grey(i))
    sources = session_sources(tmp_path, rig4, realtime=False, t0_us=1000)
    assert [s.camera for s in sources] == list(rig4.names)
    reads = [read_all(s) for s in sources]
    for frames in reads:
        assert [(f.frame, f.t_us) for f in frames] == [(0, 1000), (1, 41_000), (2, 81_000)]
    shutil.rmtree(tmp_path / "videos" / rig4.names[3])
    with pytest.raises(InputError, match=rig4.names[3]):
        session_sources(tmp_path, rig4, realtime=True, t0_us=None)


NAMES = ("cam_0", "cam_1", "cam_2")


@pytest.mark.parametrize(
    ("specs", "expected"),
    [
        (["cam_0=0", "cam_2=rtsp://host/s?user=a"], {"cam_0": 0, "cam_2": "rtsp://host/s?user=a"}),
        (["cam_1=/videos/a.mp4", "cam_0=1"], {"cam_0": 1, "cam_1": "/videos/a.mp4"}),
        (["0", "http://cam/video?action=stream"], {"cam_0": 0, "cam_1": "http://cam/video?action=stream"}),
        ([], {}),
    ],
)
def test_parse_camera_args(specs: list[str], expected: dict) -> None:
    got = parse_camera_args(specs, NAMES)
    assert got == expected
    assert list(got) == [n for n in NAMES if n in expected]  # calibration order


@pytest.mark.parametrize(
    ("specs", "message"),
    [
        (["cam_9=0"], "no camera 'cam_9'"),
        (["0", "1", "2", "3"], "4 cameras given but the calibration has 3"),
        (["cam_0=0", "cam_0=1"], "given twice"),
        (["0", "0"], "same source"),
        (["cam_0=2", "cam_1=2"], "same source"),
        (["cam_0=0", "1"], "not both"),
        (["cam_0="], "NAME=SOURCE"),
        ([""], "empty"),
    ],
)
def test_parse_camera_args_errors(specs: list[str], message: str) -> None:
    with pytest.raises(InputError, match=message) as info:
        parse_camera_args(specs, NAMES)
    assert info.value.where.startswith("--camera")


def test_device_source_missing_device_gives_gaps_without_raising() -> None:
    src = DeviceSource(99, "cam_0", retry_s=0.05).open()
    assert src.connected is False
    start = time.monotonic()
    a, b = src.read(), src.read()
    assert a.image is None and b.image is None
    assert (a.frame, b.frame) == (0, 1)
    assert b.t_us - a.t_us >= 40_000  # one gap per retry interval, not a busy loop
    assert time.monotonic() - start < 1.0
    assert src.connected is False
    src.close()
    assert src.read() is None


def test_device_source_reads_a_video_file_then_survives_its_loss(tmp_path: Path) -> None:
    path = cv2_mp4(tmp_path / "dev.mp4", 4)
    src = DeviceSource(str(path), "cam_0", size=ImageSize(H, W), retry_s=0.05).open()
    assert src.connected is True
    frames = [src.read() for _ in range(4)]
    assert [level(f.image) for f in frames] == [0, 1, 2, 3]
    assert [f.frame for f in frames] == [0, 1, 2, 3]
    assert all(b.t_us >= a.t_us for a, b in zip(frames, frames[1:]))
    assert src.warnings == []
    path.unlink()  # the device goes away: end of file, and reopening fails
    gaps = [src.read() for _ in range(2)]
    assert all(g.image is None for g in gaps) and src.connected is False
    assert [g.frame for g in gaps] == [4, 5]
    cv2_mp4(path, 2)  # it comes back
    back = src.read()
    assert src.connected is True and back.frame == 6 and level(back.image) == 0
    src.close()
    assert src.read() is None and src.connected is False


def test_device_source_size_mismatch_is_a_gap_with_one_warning(tmp_path: Path) -> None:
    path = cv2_mp4(tmp_path / "dev.mp4", 3)
    with DeviceSource(str(path), "cam_0", size=ImageSize(480, 640), retry_s=0.05) as src:
        frames = [src.read() for _ in range(3)]
        assert all(f.image is None for f in frames)
        assert src.connected is True
        assert len(src.warnings) == 1 and "64x48" in src.warnings[0] and "640x480" in src.warnings[0]
