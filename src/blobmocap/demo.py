"""``blobmocap demo``: the main job on the embedded default.

Renders (once; later runs reuse it) a 4-camera session of the shipped CMU 11_01 soccer
kick in the synthetic studio, runs it live at its 30 fps through the real pipeline
(runtime/live.py: worker processes, the head, the scene), serves the web viewer where the
avatar moves and kicks the ball, and ends by printing the accuracy against the session's
ground truth.

The ball is put where the subject's foot will meet it: the demo knows its session's
truth (a rendered session has one), finds the fastest low swing of a foot in it
(``stages.scene.find_kick``) and places the ball in front of that foot
(``Scene.place_for_kick``), so the first kick lands within the clip's 5 seconds.
"""

from __future__ import annotations

import sys
import time
from importlib import resources
from pathlib import Path

import numpy as np

#: The demo's clip (package data, CMU trial 11_01 "soccer - kick ball", ASF/AMC).
DEMO_KICK = "11_01.amc"


def _session_ready(out: Path) -> bool:
    need = ("calibration.toml", "session.toml", "truth/joints3d.csv", "background", "colors", "videos")
    return all((out / n).exists() for n in need) and (out / "session.toml").read_text().find(DEMO_KICK) >= 0


def _render_demo(out: Path, quiet: bool) -> None:
    from blobmocap.cli import _render  # noqa: PLC0415

    clip = resources.files("blobmocap") / "data" / DEMO_KICK
    with resources.as_file(resources.files("blobmocap") / "data") as folder:
        summary = _render(Path(folder) / clip.name, out, cameras=4, seconds=None, start=0.0, seed=0, fps=30.0,
                          height=1.70, units=None, images=False, colors=[], quiet=quiet)
    print(f"demo: rendered {summary['frames']} frames from {len(summary['cameras'])} cameras of the CMU soccer kick "
          f"into {out}/", file=sys.stderr)


def find_demo_kick(out: Path):
    """The kick in the session's truth (stages.scene.KickMoment) or None."""
    from blobmocap.io.csvio import read_csv  # noqa: PLC0415
    from blobmocap.stages.scene import find_kick  # noqa: PLC0415

    cols, rows = read_csv(out / "truth" / "joints3d.csv")
    joints = rows[:, 2:].reshape(len(rows), -1, 3)
    t_us = np.round(rows[:, 1] * 1e6).astype(np.int64)
    return find_kick(joints, t_us)


def accuracy(out: Path) -> tuple[float, str, float, int]:
    """(MPJPE m over the limb joints, worst joint, its median error m, frames) of
    output/joints3d.csv against truth/joints3d.csv, matched by frame."""
    from blobmocap.conventions import JOINTS  # noqa: PLC0415
    from blobmocap.io.csvio import read_csv  # noqa: PLC0415
    from blobmocap.metrics import joint_errors, mpjpe, summarise_joint_errors  # noqa: PLC0415

    _, est = read_csv(out / "output" / "joints3d.csv")
    _, truth = read_csv(out / "truth" / "joints3d.csv")
    frames = est[:, 0].astype(int)
    frames = frames[frames < len(truth)]
    e = est[: len(frames), 2:].reshape(len(frames), -1, 3)
    t = truth[frames, 2:].reshape(len(frames), -1, 3)
    err = joint_errors(e, t)
    total = mpjpe(err)
    per = summarise_joint_errors(err, JOINTS)
    worst = max((k for k in per if per[k].get("median_cm") is not None), key=lambda k: per[k]["median_cm"])
    return total["mpjpe_cm"] / 100.0, worst, per[worst]["median_cm"] / 100.0, len(frames)


def run_demo(out: Path, *, headless: bool, host: str, port: int, wait_s: float, quiet: bool,
             publish: str | None = None) -> int:
    """wait_s: seconds to wait for the first viewer before the capture starts."""
    from blobmocap.cli import _writable_dir  # noqa: PLC0415
    from blobmocap.runtime.live import LiveConfig, run_live  # noqa: PLC0415

    t0 = time.perf_counter()
    _writable_dir(out / "output")  # one line and exit 2 now, not after the render or from the live run
    if _session_ready(out):
        print(f"demo: reusing the session in {out}/ (remove it to render again)", file=sys.stderr)
    else:
        _render_demo(out, quiet)
    kick = find_demo_kick(out)
    if kick is not None:
        print(f"demo: the {kick.limb.replace('_', ' ')} kicks at {kick.index / 30.0:.1f} s; the ball waits there",
              file=sys.stderr)
    cfg = LiveConfig(viewer=(host, port), wait_viewer_s=wait_s, publish=publish,
                     kick=None if kick is None else (kick.point, kick.vel, kick.limb), status=not quiet)
    if not headless:
        from blobmocap.viewer.server import is_loopback  # noqa: PLC0415

        if is_loopback(host):
            _open_browser_when_up(host, port)
        else:  # the page needs the token printed with the URL when the viewer starts
            print("demo: open the viewer URL printed below (it carries the token)", file=sys.stderr)
    summary, stats = run_live(out, cfg)
    hits = summary.counts.get("ball_hits", 0)
    mpjpe_m, worst, worst_m, n = accuracy(out)
    print(f"demo: {stats.frame_sets} frame-sets live at {stats.fps():.1f} fps, latency p95 "
          f"{stats.latency()['p95'] or float('nan'):.1f} ms, dropped {stats.dropped}; ball touched on {hits} frame(s); "
          f"{time.perf_counter() - t0:.0f} s in all")
    print(f"demo: accuracy against the session's ground truth over {n} frames: MPJPE {100 * mpjpe_m:.1f} cm "
          f"(limb joints), worst joint {worst} (median {100 * worst_m:.1f} cm)")
    print(f"demo: outputs in {out}/output/ (joints3d.csv, motion.bvh, motion.trc, motion.c3d, ...)")
    return 0


def _open_browser_when_up(host: str, port: int) -> None:
    """Open the viewer in the user's browser once the server listens (a thread)."""
    import threading  # noqa: PLC0415
    import webbrowser  # noqa: PLC0415

    def go():
        import socket  # noqa: PLC0415

        for _ in range(600):
            try:
                with socket.create_connection((host, port), timeout=0.2):
                    break
            except OSError:
                time.sleep(0.2)
        webbrowser.open(f"http://{host}:{port}/")

    threading.Thread(target=go, daemon=True).start()
