"""bench/jitter.py's maths on synthetic arrays (no render): the jitter of a known
acceleration, the RMS error, the delay and the lag along the motion recovered, the
still BVH's repeated frame, and missing shared data as one line and exit 2."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.bvh_read import read_bvh

_spec = importlib.util.spec_from_file_location("jitter_bench", Path(__file__).resolve().parents[1] / "bench" / "jitter.py")
jb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(jb)

FPS = 30.0


def test_jitter_is_the_rms_second_difference():
    i = np.arange(20, dtype=float)
    x = np.zeros((20, 2, 3))
    x[:, 0, 0] = 0.5 * 0.003 * i**2  # a constant second difference of 3 mm per frame²
    x[:, 1, 2] = -0.5 * 0.004 * i**2  # 4 mm per frame²
    assert jb.jitter(x) == pytest.approx(math.sqrt((0.003**2 + 0.004**2) / 2), rel=1e-9)
    x[5, 1, 2] = np.nan  # a NaN leaves out the three second differences that touch it
    assert jb.jitter(x) == pytest.approx(math.sqrt((18 * 0.003**2 + 15 * 0.004**2) / 33), rel=1e-9)
    assert math.isnan(jb.jitter(np.full((5, 1, 3), np.nan)))
    assert jb.jitter(np.ones((10, 6, 3))) == 0.0  # still is still


def test_rms_error():
    est = np.zeros((4, 2, 3))
    truth = np.zeros((4, 2, 3))
    truth[:, 0, 0] = 0.03
    truth[:, 1, 1] = 0.04
    truth[0, 1] = np.nan
    assert jb.rms_error(est, truth) == pytest.approx(math.sqrt((4 * 0.03**2 + 3 * 0.04**2) / 7))


@pytest.mark.parametrize("delay", [0.0, 1.0, 2.5, 3.25])
def test_delay_frames_recovers_a_known_delay(delay):
    rng = np.random.default_rng(1)
    t = np.arange(120) / FPS
    phase = rng.uniform(0, 2 * np.pi, (1, 4, 3))
    ref = 0.2 * np.sin(2 * np.pi * 1.3 * t[:, None, None] + phase)
    late = 0.2 * np.sin(2 * np.pi * 1.3 * (t[:, None, None] - delay / FPS) + phase)
    assert jb.delay_frames(ref, late) == pytest.approx(delay, abs=0.05)  # frames


def test_shifted_interpolates_and_pads_with_nan():
    x = np.arange(6, dtype=float)[:, None]
    y = jb._shifted(x, 1.5)
    assert np.all(np.isnan(y[:2]))
    np.testing.assert_allclose(y[2:, 0], [0.5, 1.5, 2.5, 3.5])
    np.testing.assert_array_equal(jb._shifted(x, 0.0), x)


def test_lag_along_motion_by_speed():
    t = np.arange(60) / FPS
    truth = np.zeros((60, 2, 3))
    truth[:, 0, 0] = 3.0 * t  # 3 m/s along x
    truth[:, 1, 1] = -0.7 * t  # 0.7 m/s along -y
    est = truth.copy()
    est[:, 0, 0] -= 0.02  # 2 cm behind
    est[:, 1, 1] -= 0.01  # 1 cm ahead (further along -y)
    est[:, 1, 0] += 0.05  # across the motion: not a lag
    bins = {(b["lo"], b["hi"]): b for b in jb.lag_along_motion(est, truth, FPS)}
    assert bins[(2.0, 4.0)]["n"] == 58 and bins[(2.0, 4.0)]["behind_m"] == pytest.approx(0.02)
    assert bins[(0.5, 1.0)]["n"] == 58 and bins[(0.5, 1.0)]["behind_m"] == pytest.approx(-0.01)
    assert bins[(1.0, 2.0)]["n"] == 0 and math.isnan(bins[(1.0, 2.0)]["behind_m"])


def test_the_filter_adds_the_lag_the_bench_measures():
    """The bench's two lag measures agree with the filter's formula on a ramp."""
    from blobmocap.stages.smooth import POSITION_DEFAULT, filter_sequence

    t_us = np.rint(np.arange(90) * 1e6 / FPS).astype(np.int64)
    truth = np.zeros((90, 1, 3))
    truth[:, 0, 0] = 2.0 * t_us * 1e-6
    est = filter_sequence(truth, t_us, POSITION_DEFAULT)
    tau = 1.0 / (2 * math.pi * (POSITION_DEFAULT.min_cutoff_hz + POSITION_DEFAULT.beta * 2.0))
    assert jb.delay_frames(truth[30:], est[30:]) * 1e3 / FPS == pytest.approx(tau * 1e3, abs=0.6)  # ms (1/64 frame grid)
    bins = {b["lo"]: b for b in jb.lag_along_motion(est[30:], truth[30:], FPS)}
    assert bins[2.0]["behind_m"] == pytest.approx(2.0 * tau, rel=1e-4)  # t_us rounded to µs


def test_still_bvh_repeats_one_frame(tmp_path):
    src = tmp_path / "clip.bvh"
    src.write_text(
        "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
        "\tEnd Site\n\t{\n\t\tOFFSET 0 10 0\n\t}\n}\nMOTION\nFrames: 3\nFrame Time: 0.1\n"
        "0 1 2 0 0 0\n5 6 7 10 20 30\n9 9 9 0 0 0\n",
        encoding="utf-8",
    )
    dst = tmp_path / "still.bvh"
    jb.write_still_bvh(src, dst, frame=1, seconds=0.5)
    lines = dst.read_text(encoding="utf-8").splitlines()
    motion = lines[lines.index("MOTION") + 3:]
    assert lines[lines.index("MOTION") + 1] == f"Frames: {len(motion)}" and len(motion) == 15  # (0.5 + 1) s at 10 Hz
    assert set(motion) == {"5 6 7 10 20 30"}
    clip = read_bvh(dst)
    assert clip.motion.shape == (15, 6) and np.all(clip.motion == [5, 6, 7, 10, 20, 30])


def test_missing_shared_data_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("BLOBMOCAP_SHARED", raising=False)
    monkeypatch.setattr(jb, "ROOT", tmp_path / "repo")
    assert jb.main(["--work", str(tmp_path / "work"), "--json", str(tmp_path / "j.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "shared data missing" in err
    assert not (tmp_path / "work").exists()
