"""``blobmocap bench pipeline`` (benchmarks/pipeline.py): one quick run on a small render
(2 cameras, 1 s, no peers) writes the JSON the issue asks for with plausible figures, and
reuses its render; the targets' verdicts. No timing is asserted beyond "more than zero"."""

from __future__ import annotations

import json

import pytest

from blobmocap.benchmarks.pipeline import RENDER_MARK, TARGETS, Target, session_for
from blobmocap.cli import main

pytestmark = pytest.mark.slow


def test_bench_pipeline_writes_the_figures(tmp_path, capsys):
    work, out = tmp_path / "work", tmp_path / "pipeline.json"
    args = ["bench", "pipeline", "--cameras", "2", "--seconds", "1", "--frame-sets", "40", "--paced-seconds", "1",
            "--no-peers", "--quiet", "--work", str(work), "--json", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "unpaced fps" in text and "track2d" in text and f"wrote {out}" in text

    doc = json.loads(out.read_text())
    assert doc["runner"] == "local" and doc["machine"]["cpu_count"] >= 1
    for key in ("python", "numpy", "opencv"):
        assert doc["machine"][key]
    assert doc["targets"] and "peers" not in doc
    (e,) = doc["results"]
    for key in ("cameras", "runner", "source", "unpaced_fps", "latency_ms", "dropped"):
        assert key in e
    assert e["cameras"] == 2 and e["runner"] == "local" and e["source"] == "memory"
    # 30 frames looped twice, cut at 40 (max_frames is checked between batches: a few more may pass)
    assert e["unpaced_fps"] > 0 and 40 <= e["unpaced"]["frame_sets"] <= 60
    assert set(e["latency_ms"]) == {"p50", "p95", "max"}
    assert 0 < e["latency_ms"]["p50"] <= e["latency_ms"]["p95"] <= e["latency_ms"]["max"]
    assert e["dropped"] >= 0 and e["paced"]["frame_sets"] + e["dropped"] <= 30
    assert e["paced"]["frame_sets"] > 0
    assert e["unpaced"]["stage_ms_median"]["track2d"] > 0 and e["unpaced"]["ceilings"]["head_ms"] > 0
    assert e["targets"] == []  # the targets are for 4 and 16 cameras
    cpu = e["unpaced"]["cpu"]  # None off Linux
    if cpu is not None:
        assert cpu["frame_sets"] > 0 and cpu["head_ms_per_frame_set"] > 0 and cpu["workers_ms_per_frame_set"] > 0
        assert 0.0 <= cpu["machine_idle_fraction"] <= 1.0 and cpu["cpu_bound_fps"] > 0

    # the render is reused while its settings match
    root = work / "walk_2cam_1s_seed0"
    assert (root / RENDER_MARK).is_file() and e["session"] == str(root)
    stamp = (root / RENDER_MARK).stat().st_mtime_ns
    assert session_for(work, 2, 1.0, 0) == (root, 0.0)
    assert (root / RENDER_MARK).stat().st_mtime_ns == stamp


def test_bad_arguments_exit_2(capsys):
    for bad in (["--runner", "cluster"], ["--cameras", "0"], ["--source", "png"], ["--paced-seconds", "0"]):
        with pytest.raises(SystemExit) as exc:
            main(["bench", "pipeline", *bad])
        assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_targets_verdicts():
    t = Target("unpaced_fps", ">=", 500.0, 4, "memory")
    assert t.applies({"cameras": 4, "source": "memory", "runner": "local"})
    assert not t.applies({"cameras": 4, "source": "mp4", "runner": "local"})
    assert not t.applies({"cameras": 4, "source": "memory", "runner": "ray"})
    assert t.verdict(600.0)["met"] and t.verdict(600.0)["off_by"] == 0.0
    v = t.verdict(400.0)
    assert not v["met"] and v["off_by"] == pytest.approx(0.2)
    lat = Target("latency_p95_ms", "<=", 10.0, 4)
    assert lat.applies({"cameras": 4, "source": "mp4", "runner": "local"}) and lat.verdict(8.0)["met"]
    assert not lat.verdict(None)["met"]
    assert {(t.runner, t.metric, t.cameras, t.source) for t in TARGETS} == {
        ("local", "unpaced_fps", 4, "memory"), ("local", "unpaced_fps", 4, "mp4"), ("local", "latency_p95_ms", 4, None),
        ("local", "unpaced_fps", 16, "memory"),
        ("ray", "latency_p95_ms", 4, None), ("ray", "unpaced_fps", 16, "memory")}


def test_a_setting_that_fails_is_reported_not_fatal():
    import argparse

    from blobmocap.benchmarks.pipeline import failed_entry, format_report

    e = failed_entry(16, "memory", argparse.Namespace(runner="local"), ValueError("too many cameras\nmore"))
    assert e["error"] == "ValueError: too many cameras" and e["unpaced_fps"] is None and e["dropped"] is None
    assert [v["met"] for v in e["targets"]] == [False]  # 16 cameras >= 60 frame-sets/s, no figure
    doc = {"runner": "local", "machine": {"cpu_count": 2}, "results": [e]}
    text = format_report(doc)
    assert "FAILED: ValueError: too many cameras" in text and "NOT met (no figure)" in text
    json.dumps(e, allow_nan=False)


def test_bench_pipeline_runs_the_ray_runner_beside_the_local_one(tmp_path):
    """--runner ray: a two-node cluster of this machine (in a process of its own, as a
    user runs it), each setting measured by both runners in the same run."""
    pytest.importorskip("ray", reason="ray[default] is in the test extras; pip install -e '.[test]'")
    import subprocess
    import sys

    out = tmp_path / "pipeline.json"
    proc = subprocess.run([sys.executable, "-m", "blobmocap.cli", "bench", "pipeline", "--runner", "ray",
                           "--cameras", "2", "--seconds", "1", "--frame-sets", "40", "--paced-seconds", "1",
                           "--no-peers", "--quiet", "--work", str(tmp_path / "work"), "--json", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads(out.read_text())
    assert [e["runner"] for e in doc["results"]] == ["local", "ray"] and doc["ray"]["nodes"] == 2
    for e in doc["results"]:
        assert "error" not in e, e.get("error")
        assert e["unpaced_fps"] > 0 and e["paced"]["frame_sets"] > 0 and e["latency_ms"]["p95"] > 0
    assert " ray " in proc.stdout
