"""The one ``blobmocap`` command, a subcommand per job (ARCHITECTURE.md rule 9).

Heavy imports live inside the subcommands so that ``--help`` is instant. Bad input
ends in one line ``blobmocap: error: <where>: <problem>`` and exit code 2; a traceback
is a bug (set BLOBMOCAP_STRICT=1 to see one anyway).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from importlib import resources
from pathlib import Path

from blobmocap.errors import InputError

DEMO_CLIP = "cmu_131_01_walk_30fps.bvh"


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be positive, got {v}")
    return v


def _color(text: str) -> tuple[str, tuple[int, int, int]]:
    from blobmocap.conventions import COLOR_CLASSES  # noqa: PLC0415

    try:
        name, rgb = text.split("=", 1)
        vals = tuple(int(x) for x in rgb.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected CLASS=R,G,B, got {text!r}") from None
    if name not in COLOR_CLASSES:
        raise argparse.ArgumentTypeError(f"unknown colour class {name!r} (one of {', '.join(COLOR_CLASSES)})")
    if len(vals) != 3 or not all(0 <= v <= 255 for v in vals):
        raise argparse.ArgumentTypeError(f"expected three values 0-255 in {text!r}")
    return name, vals  # type: ignore[return-value]


def _writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) and check that files can be written there."""
    if path.exists() and not path.is_dir():
        raise InputError(path, "output folder is not writable (a file is in its place)")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".blobmocap-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InputError(path, f"output folder is not writable ({exc.strerror or exc})") from None
    return path


# -- synth -------------------------------------------------------------------------
def _add_synth(sub) -> None:
    p = sub.add_parser(
        "synth",
        help="render a synthetic multi-camera session from a real mocap clip",
        description="Render the studio subject, animated by a mocap clip (BVH), seen by N calibrated cameras, "
        "into a session folder with ground truth.",
    )
    p.add_argument("--bvh", type=Path, required=True, help="mocap clip (BVH) that drives the subject")
    p.add_argument("--out", type=Path, required=True, help="session folder to write (created if missing)")
    p.add_argument("--cameras", type=_positive_int, default=4, help="number of cameras (default: 4)")
    p.add_argument("--seconds", type=_positive_float, default=None, help="seconds to render (default: the whole clip)")
    p.add_argument("--start", type=float, default=0.0, help="start time in the clip, s (default: 0)")
    p.add_argument("--seed", type=int, default=0, help="seed for camera placement and sensor noise (default: 0)")
    p.add_argument("--fps", type=_positive_float, default=30.0, help="frame rate of the session (default: 30)")
    p.add_argument("--height", type=_positive_float, default=1.70, help="subject height in metres (default: 1.70)")
    p.add_argument("--units", default=None, help="clip units (m, cm, mm, inch or metres per unit; default: detected)")
    p.add_argument("--images", action="store_true", help="write PNG frames (videos/<cam>/000000.png) instead of mp4")
    p.add_argument(
        "--color",
        type=_color,
        action="append",
        default=[],
        metavar="CLASS=R,G,B",
        help="clothing colour of skin, shirt, trousers or socks (repeatable; default: the studio's)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run_synth)


def _render(bvh: Path, out: Path, *, cameras: int, seconds, start: float, seed: int, fps: float, height: float, units, images: bool, colors, quiet: bool) -> dict:
    from blobmocap.body.retarget import load_motion  # noqa: PLC0415
    from blobmocap.studio.subject import DEFAULT_COLORS_RGB  # noqa: PLC0415
    from blobmocap.studio.synth import SynthConfig, synth_session  # noqa: PLC0415

    if not bvh.is_file():
        raise InputError(bvh, "mocap clip not found")
    motion = load_motion(bvh, height_m=height, units=units)
    motion = motion.resample(fps)
    duration = len(motion.joints) / fps
    if start < 0 or start >= duration:
        raise InputError(bvh, f"--start {start} s is outside the clip (0 to {duration:.2f} s)")
    motion = motion.window(start, seconds if seconds is not None else duration - start)
    _writable_dir(out)
    col = dict(DEFAULT_COLORS_RGB)
    col.update(dict(colors))
    cfg = SynthConfig(n_cameras=cameras, seed=seed, fps=fps, images=images, height_m=height, colors_rgb=col)
    return synth_session(motion.joints, out, cfg, source=str(bvh.name), progress=not quiet)


def _run_synth(args) -> int:
    summary = _render(
        args.bvh, args.out, cameras=args.cameras, seconds=args.seconds, start=args.start, seed=args.seed,
        fps=args.fps, height=args.height, units=args.units, images=args.images, colors=args.color, quiet=args.quiet,
    )
    print(f"wrote {args.out}: {summary['frames']} frames x {len(summary['cameras'])} cameras ({summary['seconds']:.1f} s), {summary['placement']}")
    return 0


# -- learn-colors ------------------------------------------------------------------
def _add_learn_colors(sub) -> None:
    p = sub.add_parser(
        "learn-colors",
        help="learn the eq. 1 colour models from SESSION/colors/ and write SESSION/colors.toml",
        description="Fit the colour models of skin, shirt, trousers and socks from the patches in "
        "SESSION/colors/<class>/*.png, choose thresholds from the training errors, print a separability "
        "report and write SESSION/colors.toml.",
    )
    p.add_argument("session", type=Path, help="session folder")
    p.set_defaults(run=_run_learn_colors)


def _run_learn_colors(args) -> int:
    from blobmocap.io.inputs import learn_colours  # noqa: PLC0415
    from blobmocap.io.session import read_session_info, session_paths  # noqa: PLC0415

    paths = session_paths(args.session)
    # colors.toml records the hash of its inputs, so that process and live relearn a stale one
    _, report = learn_colours(paths, read_session_info(paths.root).colors_rgb)
    print(report)
    print(f"wrote {paths.colors_model}")
    return 0


# -- process -----------------------------------------------------------------------
def _add_process(sub) -> None:
    p = sub.add_parser(
        "process",
        help="track, fuse and fit every frame of a session; write SESSION/output/",
        description="Run the method (colour blobs in every view, 3-D fusion, analytic IK) on every frame of a "
        "session folder and write blobs2d.csv, blobs3d.csv, joints3d.csv, pose.csv, motion.bvh, motion.trc and "
        "motion.c3d to SESSION/output/. Learns the colour models first when SESSION/colors.toml is missing.",
    )
    p.add_argument("session", type=Path, help="session folder")
    p.add_argument("more_sessions", type=Path, nargs="*", metavar="SESSION",
                   help="more session folders, processed one after the other (or side by side with --ray)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="process the sessions as tasks on the Ray cluster at ADDRESS ('local': one on this "
                        "machine, on 127.0.0.1); every node must see the session folders at the same paths")
    p.add_argument("--overlay", action="store_true", help="also write output/overlay/<cam>.png and .mp4 (crosses on the blobs)")
    p.add_argument("--max-frames", type=_positive_int, default=None, help="process only the first N frames (default: all)")
    p.add_argument("--smooth", action="store_true",
                   help="One-Euro filter on the pose, as live runs have it (default: off: the IK's own poses)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run_process)


def _run_process(args) -> int:
    from blobmocap.runtime.offline import ProcessConfig, process_session  # noqa: PLC0415

    sessions = [args.session, *args.more_sessions]
    for session in sessions:
        if (session / "calibration.toml").exists():
            _writable_dir(session / "output")  # before the passes, not after them
    config = ProcessConfig(overlay=args.overlay, progress=not args.quiet and args.ray is None and len(sessions) == 1,
                           max_frames=args.max_frames, smooth=args.smooth)
    if args.ray is not None:
        from blobmocap.runtime.ray_runner import process_on_ray  # noqa: PLC0415

        results = process_on_ray(sessions, args.ray, config)
    else:
        results = [(session, process_session(session, config)) for session in sessions]
    for session, summary in results:
        _report_process(session, summary)
    return 0


def _report_process(session: Path, summary) -> None:
    rate = summary.frames / summary.seconds if summary.seconds > 0 else float("nan")
    print(f"processed {summary.frames} frames x {len(summary.cameras)} cameras in {summary.seconds:.1f} s "
          f"({rate:.1f} frame-sets/s, decode included); wrote {Path(session) / 'output'}/")
    if summary.subject.get("dims_m"):
        print(_subject_line(summary.subject))
    if summary.warnings:
        print(f"{len(summary.warnings)} warning(s); see output/summary.json")


# -- subject -----------------------------------------------------------------------
def _add_subject(sub) -> None:
    p = sub.add_parser(
        "subject",
        help="measure the subject from a T- or A-pose at the session's start; write SESSION/subject.toml",
        description="Perceive the session's first seconds, find a calibration pose there (arms out to the sides, "
        "level or 30-60 degrees down, held still for 1 s) and measure from it the stature, the arms (the span) and "
        "the legs (head to ankles); without one, the stature alone. Writes SESSION/subject.toml (metres, each value "
        "with its spread and what it was measured from), which process and live then use instead of the prior.",
    )
    p.add_argument("session", type=Path, help="session folder")
    p.add_argument("--seconds", type=_positive_float, default=10.0,
                   help="how much of the session's start to look at, s (default: 10)")
    p.set_defaults(run=_run_subject)


def _run_subject(args) -> int:
    from blobmocap.runtime.subject import subject_session  # noqa: PLC0415

    if (args.session / "calibration.toml").exists():
        _writable_dir(args.session)
    r = subject_session(args.session, args.seconds)
    for w in r.warnings:
        print(f"blobmocap: warning: {w}", file=sys.stderr)
    pose = r.pose
    where = (f"{pose['kind']}-pose {pose['start_s']:.2f}-{pose['stop_s']:.2f} s" if pose["kind"] != "none"
             else f"no calibration pose in the first {r.frames} frames")
    print(f"subject: {where}")
    print(f"{'quantity':<16} {'m':>7} {'± cm':>6}  from")
    for k, m in r.measured.items():
        print(f"{k:<16} {m.value:7.3f} {100 * m.spread:6.2f}  {m.source}")
    print(f"wrote {r.path}")
    return 0


#: _subject_line's quantities: (summary.json subject.measured name, label), cm.
_SUBJECT_SHOWN = (("upper_arm", "upper arm"), ("forearm", "forearm"), ("thigh", "thigh"), ("shank", "shank"),
                  ("shoulder_half_width", "shoulder half"), ("shoulder_height", "shoulder height"))


def _subject_line(subject: dict) -> str:
    """One line: the stature and where it came from, then each link the IK used in cm,
    ± its spread where measured (the jackknife standard error), else "(prior)"; what came
    from subject.toml is marked *."""
    measured, d = subject.get("measured", {}), subject["dims_m"]
    st = subject.get("stature_m")
    sd = subject.get("stature_spread_m")
    head = f"subject: stature {st:.3f} m" if st is not None else "subject:"
    if sd is not None and subject.get("stature_from") in ("subject.toml", "head blob"):
        head += f" ± {100 * sd:.1f} cm"
    head += f" ({subject.get('stature_from', 'given')})"
    cells = []
    for name, label in _SUBJECT_SHOWN:
        m = measured.get(name)
        if m is None:
            cells.append(f"{label} {100 * d[name]:.1f} (prior)")
            continue
        mark = "*" if str(m.get("from", "")).startswith("subject.toml") else ""
        spread = "" if m.get("spread") is None else f" ± {100 * m['spread']:.1f}"
        cells.append(f"{label} {100 * m['value']:.1f}{spread}{mark}")
    line = head + "; " + ", ".join(cells) + " cm"
    return line + ("; * from subject.toml" if "*" in line else "")


# -- demo --------------------------------------------------------------------------
def _add_live(sub) -> None:
    p = sub.add_parser(
        "live",
        help="run the method live: cameras (--camera) or the session's videos replayed as cameras",
        description="Runs the stage graph concurrently (one worker process per group of cameras, the "
        "head in this process) until Ctrl-C or the end of input; writes SESSION/output/ as process does, "
        "one flushed row per frame, and publishes every pose on a ZeroMQ PUB socket (JSON; see "
        "blobmocap.io.publish). Without --camera the session's own videos are replayed at their frame rate.",
    )
    p.add_argument("session", type=Path, help="session folder (calibration.toml, background/, colors/)")
    p.add_argument("--camera", action="append", default=[], metavar="[NAME=]SOURCE",
                   help="a live camera: an OpenCV device index or a URL (rtsp://...), bound to the calibration "
                        "entry NAME, or to the entries in order when no NAME is given; repeat per camera "
                        "(default: replay the session's videos)")
    p.add_argument("--unpaced", action="store_true",
                   help="replay the videos as fast as the pipeline goes, every frame (default: at their frame rate)")
    p.add_argument("--no-smooth", action="store_true", help="no One-Euro filter on the pose (default: filtered)")
    p.add_argument("--publish", default="tcp://127.0.0.1:5557",
                   help="ZeroMQ address the poses are published on; 'none' for none (default: tcp://127.0.0.1:5557)")
    p.add_argument("--vmc", default=None, metavar="HOST:PORT",
                   help="also stream the pose as the VMC protocol over OSC/UDP to HOST:PORT (VSeeFace, Unity "
                        "EVMC4U, ...; their usual port is 39539) (default: off)")
    p.add_argument("--viewer", action="store_true", help="serve the web viewer (the avatar, the ball, the cameras)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the viewer binds (default: 127.0.0.1; any other needs the token printed in the URL)")
    p.add_argument("--port", type=int, default=8765, help="viewer port (default: 8765)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="processes for the cameras (default: one per CPU, at most one per camera)")
    p.add_argument("--deadline", type=_positive_float, default=0.030,
                   help="seconds the head waits for a frame's late views before fusing without them (default: 0.03)")
    p.add_argument("--max-frames", type=_positive_int, default=None, help="stop after N frame-sets (default: no limit)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run each camera's chain on the node of the Ray cluster at ADDRESS that declares the "
                        "resource camera:NAME, the head here ('local': a cluster of this machine, on 127.0.0.1); "
                        "see README, 'Several machines' (default: worker processes on this machine)")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.set_defaults(run=_run_live)


def _run_live(args) -> int:
    from blobmocap.runtime.live import LiveConfig, run_live  # noqa: PLC0415

    devices = None
    if args.camera:
        from blobmocap.calib.rig import load_rig  # noqa: PLC0415
        from blobmocap.io.session import session_paths  # noqa: PLC0415
        from blobmocap.io.sources import parse_camera_args  # noqa: PLC0415

        paths = session_paths(args.session)
        if not paths.calibration.exists():
            raise InputError(paths.calibration, "calibration file not found")
        devices = parse_camera_args(args.camera, load_rig(paths.calibration).names)
    publish = None if args.publish.lower() == "none" else args.publish
    vmc = None
    if args.vmc:
        from blobmocap.io.vmc import parse_host_port  # noqa: PLC0415

        vmc = parse_host_port(args.vmc)
    cfg = LiveConfig(devices=devices, realtime=not args.unpaced, lossless=args.unpaced, smooth=not args.no_smooth,
                     publish=publish, vmc=vmc, viewer=(args.host, args.port) if args.viewer else None,
                     workers=args.workers, deadline_s=args.deadline, max_frames=args.max_frames,
                     status=not args.quiet, ray=args.ray)
    if (args.session / "calibration.toml").exists():
        _writable_dir(args.session / "output")
    summary, stats = run_live(args.session, cfg)
    lat = stats.latency()
    p95 = "-" if lat["p95"] is None else f"{lat['p95']:.1f} ms"
    print(f"live: {stats.frame_sets} frame-sets in {stats.seconds:.1f} s ({stats.fps():.1f} fps), latency p95 {p95}, "
          f"dropped {stats.dropped}; wrote {args.session / 'output'}/")
    return 0


def _add_demo(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="the main job: a rendered CMU soccer kick captured live, the avatar kicking a ball in the web viewer",
        description="Renders (once; later runs reuse it) a 4-camera session of the shipped CMU 11_01 soccer kick, "
        "runs it live at 30 fps through the pipeline, serves the viewer (the avatar kicks a ball placed where the "
        "foot will meet it), and prints the accuracy against the session's ground truth.",
    )
    p.add_argument("--out", type=Path, default=Path("demo_session"), help="session folder (default: demo_session)")
    p.add_argument("--headless", action="store_true", help="serve the viewer without opening a browser")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the viewer binds (default: 127.0.0.1; any other needs the token printed in the URL)")
    p.add_argument("--port", type=int, default=8765, help="viewer port (default: 8765)")
    p.add_argument("--wait", type=float, default=None,
                   help="seconds to wait for a viewer to connect before the capture starts "
                        "(default: 30 with a browser, 0 with --headless)")
    p.add_argument("--publish", default="none",
                   help="also publish the poses on this ZeroMQ address, e.g. tcp://127.0.0.1:5557 (default: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or status line")
    p.set_defaults(run=_run_demo)


def _run_demo(args) -> int:
    from blobmocap.demo import run_demo  # noqa: PLC0415

    wait = args.wait if args.wait is not None else (0.0 if args.headless else 30.0)
    publish = None if args.publish.lower() == "none" else args.publish
    return run_demo(args.out, headless=args.headless, host=args.host, port=args.port, wait_s=wait, quiet=args.quiet,
                    publish=publish)


# -- render ------------------------------------------------------------------------
def _add_render(sub) -> None:
    p = sub.add_parser(
        "render",
        help="write mp4s of a processed session: the avatar and the ball, and the skeleton over each camera's video",
        description="Render what process or live wrote (SESSION/output/joints3d.csv) into SESSION/output/render/: "
        "avatar.mp4 (the 14-part avatar, the ball and the floor from a virtual camera around the subject) and "
        "overlay_<camera>.mp4 (each camera's video with the fitted skeleton and the ball projected by that camera). "
        "The ball is the scene's, simulated again from the joints: by default placed where the session's own "
        "joints kick hardest.",
    )
    p.add_argument("session", type=Path, help="processed session folder (output/joints3d.csv)")
    p.add_argument("--view", default="30,20,4.5", metavar="AZ,EL,DIST",
                   help="avatar viewpoint around the subject's mean pelvis: azimuth from +x towards +y and "
                        "elevation in degrees, distance in metres; --view=-60,20,4.5 for a negative azimuth "
                        "(default: 30,20,4.5)")
    p.add_argument("--size", default="960x540", metavar="WxH", help="avatar.mp4 size, even pixels (default: 960x540)")
    p.add_argument("--fov", type=_positive_float, default=50.0,
                   help="avatar camera's horizontal field of view, degrees (default: 50)")
    ball = p.add_mutually_exclusive_group()
    ball.add_argument("--ball", default=None, metavar="X,Y,Z",
                      help="start the ball at rest here, m world; --ball=-1,0,0.11 for a negative x "
                           "(default: in front of the session's hardest kick)")
    ball.add_argument("--no-ball", action="store_true", help="no ball")
    p.add_argument("--camera", action="append", default=[], metavar="NAME",
                   help="write the overlay of this calibrated camera only; repeat for more (default: every camera "
                        "with a video)")
    p.add_argument("--no-avatar", action="store_true", help="do not write avatar.mp4")
    p.add_argument("--no-overlay", action="store_true", help="do not write the overlay videos")
    p.add_argument("--max-frames", type=_positive_int, default=None, help="render only the first N frames (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=_run_render)


def _run_render(args) -> int:
    from blobmocap.render import RenderConfig, parse_size, parse_view, parse_xyz, render_session  # noqa: PLC0415

    if args.no_avatar and args.no_overlay:
        raise InputError("--no-avatar --no-overlay", "nothing to render")
    if not 1.0 <= args.fov <= 170.0:
        raise InputError("--fov", f"expected 1 to 170 degrees, got {args.fov}")
    cfg = RenderConfig(
        view=parse_view(args.view), size=parse_size(args.size), fov_deg=args.fov, ball=not args.no_ball,
        ball_at=None if args.ball is None else parse_xyz(args.ball), avatar=not args.no_avatar,
        overlays=not args.no_overlay, cameras=tuple(args.camera) or None, max_frames=args.max_frames,
        progress=not args.quiet,
    )
    summary = render_session(args.session, cfg)
    for w in summary.warnings:
        print(f"blobmocap render: warning: {w}", file=sys.stderr)
    names = ", ".join(f.name for f in summary.files) or "nothing"
    touched = f"; touched on {summary.hits} frame(s)" if cfg.ball else ""
    print(f"rendered {summary.frames} frames: {names} in {Path(args.session) / 'output' / 'render'}/; "
          f"ball: {summary.ball}{touched}")
    return 0


# -- bench -------------------------------------------------------------------------
def _add_bench(sub) -> None:
    from blobmocap.benchmarks.pipeline import add_arguments  # noqa: PLC0415 - argparse only, no heavy imports

    p = sub.add_parser("bench", help="benchmarks that print figures (pipeline: throughput, latency, peers)",
                       description="Benchmarks that print figures and optionally write them as JSON.")
    bench = p.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    q = bench.add_parser(
        "pipeline",
        help="the live pipeline on synthetic 640x480 sessions: unpaced frame-sets/s, paced latency, peers",
        description="Renders (once, then reuses) a synthetic session per camera count and runs the live "
        "runner on it: unpaced throughput (frame-sets/s) and, paced at 30 fps, the capture-to-pose latency "
        "p50/p95/max and the dropped frame-sets; then the 3-D fusion against aniposelib and the analytic IK "
        "against scipy least_squares side by side. Prints the figures against the issue's targets.",
    )
    add_arguments(q)
    q.set_defaults(run=_run_bench_pipeline)


def _run_bench_pipeline(args) -> int:
    from blobmocap.benchmarks.pipeline import run  # noqa: PLC0415

    return run(args)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and still exit code 2)."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="blobmocap", description="Marker-less multi-camera motion capture from coloured clothing.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_synth(sub)
    _add_learn_colors(sub)
    _add_process(sub)
    _add_subject(sub)
    _add_live(sub)
    _add_render(sub)
    _add_demo(sub)
    _add_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except InputError as exc:
        if os.environ.get("BLOBMOCAP_STRICT") == "1":
            raise
        print(f"blobmocap: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # a file the run could not write or read (permission, a file where a folder should
        # be, disk full) that no check above caught: still one line naming it, not a traceback
        if exc.filename is None or os.environ.get("BLOBMOCAP_STRICT") == "1":
            raise
        print(f"blobmocap: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("blobmocap: interrupted; outputs written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
