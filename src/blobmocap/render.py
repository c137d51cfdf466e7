"""Offline render of a processed session: mp4 files to share and check a result without a
browser (issue 13, deliverable 4; the picture side of the RRM in METHOD.md §1 and §6.2).

``render_session(SESSION)`` reads what ``blobmocap process`` or ``live`` wrote
(``output/joints3d.csv``) and writes ``SESSION/output/render/``:

* ``avatar.mp4``: the 14 parts of the body model (``body.model.PARTS``) as shaded capsules
  between the fitted joints, left limbs blue and right limbs orange, the head a sphere, the
  ball and its shadow, a floor with a 0.5 m grid over the capture area, seen by a virtual
  pinhole camera (no distortion) at ``azimuth, elevation, distance`` around the subject's
  mean pelvis; drawn back to front (painter's order by camera depth), with a caption
  (frame, time, the limb that touches the ball);
* ``overlay_<camera>.mp4`` per camera with a video: that camera's own video with the fitted
  skeleton and the ball projected by the calibrated camera (``Camera.project``, lens
  distortion included: each part is drawn as a polyline through points along it).

The ball is the scene stage's (``stages.scene.Scene``) run again on the session's poses,
one step per row of joints3d.csv at its ``time_s``: by default placed in front of the foot
where the session's own joints kick hardest (``find_kick``, ``Scene.place_for_kick``; the
demo does the same on its truth), or at a given point, or left out. The same poses give the
same ball as a live run with the same placement.

Frames: one video frame per frame number from the first row of joints3d.csv to the last.
A live run that dropped frames has gaps; a frame without a row shows the last pose and ball
before it (what the live viewer showed then). Overlay frame ``f`` is video frame ``f``.

Convention: world m, z up; pixels (u, v) with OpenCV's pixel-centre convention; images
(H, W, 3) uint8 BGR; sizes ImageSize(height, width).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from blobmocap.body.model import PARTS
from blobmocap.conventions import JOINT_INDEX, JOINTS, US_PER_S, xyz_columns
from blobmocap.errors import InputError
from blobmocap.geometry.camera import Camera, look_at
from blobmocap.types import BallState, ImageSize, Pose, PoseFrame

__all__ = [
    "BALL_BGR",
    "BACKGROUND_BGR",
    "RenderConfig",
    "RenderSummary",
    "draw_avatar",
    "draw_skeleton",
    "parse_size",
    "parse_view",
    "parse_xyz",
    "read_joints",
    "render_session",
    "simulate_ball",
    "view_camera",
]

# -- looks (BGR) ---------------------------------------------------------------------
#: The avatar view's background (the viewer's, #1c2027).
BACKGROUND_BGR = (39, 32, 28)
FLOOR_BGR = (57, 48, 42)
GRID_BGR = (87, 76, 68)
GRID_MAJOR_BGR = (130, 116, 106)
#: The ball's colour at the centre of its disc (the highlight is off-centre).
BALL_BGR = (240, 240, 240)
BALL_HIT_BGR = (102, 209, 255)
LEFT_BGR = (235, 150, 60)
RIGHT_BGR = (40, 130, 245)
CENTRE_BGR = (190, 190, 190)
SKIN_BGR = (138, 172, 224)
#: Radii of the parts' capsules, m, by part kind (the viewer's PART_RADIUS), and the head.
PART_RADIUS = {"torso": 0.12, "head": 0.045, "upper_arm": 0.045, "forearm": 0.04, "hand": 0.035,
               "thigh": 0.07, "shank": 0.055, "foot": 0.045}
HEAD_RADIUS = 0.105
_LIGHT = np.array([-0.45, -0.89])  # screen direction towards the light (up, a little left)
_SHIFT = 4  # cv2 fixed-point bits: sub-pixel positions
_ONE = 1 << _SHIFT
_NEAR = 0.05  # m, the virtual camera's near plane
_PIXEL_LIMIT = 1e5  # px: farther projections are not drawn (cv2's int coordinates)


def _part_style(name: str) -> tuple[tuple[int, int, int], float]:
    side, _, kind = name.partition("_")
    if side not in ("left", "right"):
        kind = name
    colour = LEFT_BGR if side == "left" else RIGHT_BGR if side == "right" else CENTRE_BGR
    if kind == "head":
        colour = SKIN_BGR
    return colour, PART_RADIUS.get(kind, 0.04)


#: Segments that join the limbs to the torso's axis (the viewer's connectors), drawn as
#: thin torso-coloured capsules so that a shoulder or hip is not left floating.
CONNECTORS: tuple[tuple[str, str], ...] = (
    ("neck", "left_shoulder"), ("neck", "right_shoulder"), ("pelvis", "left_hip"), ("pelvis", "right_hip"),
)
_SEGMENTS = (*((a, b) for _, _, a, b in PARTS), *CONNECTORS)
_PART_JOINTS = np.array([[JOINT_INDEX[a], JOINT_INDEX[b]] for a, b in _SEGMENTS], dtype=np.int64)
_PART_STYLE = (*(_part_style(name) for name, *_ in PARTS), *((CENTRE_BGR, 0.04),) * len(CONNECTORS))


# -- configuration -------------------------------------------------------------------
@dataclass(frozen=True)
class RenderConfig:
    """What ``render_session`` draws (every default here, once).

    view : (azimuth_deg, elevation_deg, distance_m) of the avatar's virtual camera around
        the subject's mean pelvis: azimuth from world +x towards +y, elevation above the
        horizontal (|elevation| < 89), distance > 0 (30, 20, 4.5).
    size : ImageSize(height, width) of avatar.mp4, px, both even (H.264 4:2:0): 540 x 960.
    fov_deg : horizontal field of view of the virtual camera, degrees (50).
    ball : draw the scene's ball (True). ball_at : (3,) m world, where the ball starts at
        rest; None = in front of the session's hardest kick (module docstring).
    avatar, overlays : write avatar.mp4, the overlay videos (both True).
    cameras : the cameras to write overlays of (names); None = every calibrated camera.
    max_frames : render at most N frames (None = all).
    progress : tqdm bars on stderr.
    """

    view: tuple[float, float, float] = (30.0, 20.0, 4.5)
    size: ImageSize = ImageSize(540, 960)
    fov_deg: float = 50.0
    ball: bool = True
    ball_at: tuple[float, float, float] | None = None
    avatar: bool = True
    overlays: bool = True
    cameras: tuple[str, ...] | None = None
    max_frames: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        az, el, dist = (float(v) for v in self.view)
        if not all(math.isfinite(v) for v in (az, el, dist)) or not abs(el) < 89.0 or not dist > 0.0:
            raise ValueError(f"RenderConfig.view: expected (azimuth, |elevation| < 89 deg, distance > 0 m), got {self.view!r}")
        h, w = (int(v) for v in self.size)
        if h <= 0 or w <= 0 or h % 2 or w % 2:
            raise ValueError(f"RenderConfig.size: expected an even positive (height, width), got {tuple(self.size)}")
        object.__setattr__(self, "size", ImageSize(h, w))
        if not 1.0 <= float(self.fov_deg) <= 170.0:
            raise ValueError(f"RenderConfig.fov_deg: expected 1 to 170 degrees, got {self.fov_deg!r}")
        if self.ball_at is not None:
            at = np.asarray(self.ball_at, dtype=np.float64)
            if at.shape != (3,) or not np.all(np.isfinite(at)):
                raise ValueError(f"RenderConfig.ball_at: expected a finite (x, y, z) in m, got {self.ball_at!r}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"RenderConfig.max_frames: expected >= 1, got {self.max_frames}")


@dataclass(frozen=True)
class RenderSummary:
    """What ``render_session`` wrote: frames per video, the files, how the ball was placed
    (a sentence), the frames on which a limb touched it, and warnings."""

    frames: int
    files: tuple[Path, ...]
    ball: str
    hits: int
    warnings: tuple[str, ...] = field(default_factory=tuple)


# -- inputs --------------------------------------------------------------------------
def _numbers(option: str, text: str, n: int, sep: str, form: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(sep)]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(option, f"expected {form}, got {text!r}")
    return vals


def parse_view(text: str, option: str = "--view") -> tuple[float, float, float]:
    """'AZ,EL,DIST' (degrees, degrees, m) → the tuple; InputError naming ``option``."""
    az, el, dist = _numbers(option, text, 3, ",", "AZIMUTH_DEG,ELEVATION_DEG,DISTANCE_M")
    if not abs(el) < 89.0 or not dist > 0.0:
        raise InputError(option, f"expected an elevation between -89 and 89 degrees and a distance > 0 m, got {text!r}")
    return az, el, dist


def parse_size(text: str, option: str = "--size") -> ImageSize:
    """'WxH' px (both even, 16 to 7680) → ImageSize(H, W); InputError naming ``option``."""
    w, h = _numbers(option, text.lower(), 2, "x", "WIDTHxHEIGHT in pixels")
    if w != int(w) or h != int(h) or not (16 <= w <= 7680 and 16 <= h <= 7680) or w % 2 or h % 2:
        raise InputError(option, f"expected even whole numbers of pixels from 16 to 7680 (H.264), got {text!r}")
    return ImageSize(int(h), int(w))


def parse_xyz(text: str, option: str = "--ball") -> tuple[float, float, float]:
    """'X,Y,Z' m world → the tuple; InputError naming ``option``."""
    x, y, z = _numbers(option, text, 3, ",", "X,Y,Z in metres")
    return x, y, z


def read_joints(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """joints3d.csv → (frames (F,) int64, t_us (F,) int64 µs, joints (F, J, 3) float64 m
    world, ``conventions.JOINTS`` order, NaN = not fitted). InputError when the file is
    missing, has other columns, no rows, or frames/times that do not increase."""
    from blobmocap.io.csvio import read_csv  # noqa: PLC0415

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no joints3d.csv: run blobmocap process or live first")
    want = ["frame", "time_s", *xyz_columns(JOINTS)]
    try:
        cols, rows = read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read ({exc})") from None
    if cols != want:
        raise InputError(path, f"expected the columns frame,time_s,<joint>_x,_y,_z of {len(JOINTS)} joints, "
                               f"got {len(cols)} columns")
    if rows.shape[0] == 0:
        raise InputError(path, "no frames")
    if not np.all(np.isfinite(rows[:, :2])):
        raise InputError(path, "frame and time_s must be numbers on every row")
    frames = np.round(rows[:, 0]).astype(np.int64)
    t_us = np.round(rows[:, 1] * US_PER_S).astype(np.int64)
    if np.any(np.diff(frames) <= 0) or np.any(np.diff(t_us) <= 0) or frames[0] < 0:
        raise InputError(path, "frames and times must increase from row to row")
    return frames, t_us, rows[:, 2:].reshape(len(rows), len(JOINTS), 3)


def view_camera(target: np.ndarray, view: tuple[float, float, float], size: ImageSize, fov_deg: float) -> Camera:
    """The virtual pinhole camera (no distortion) at ``view`` = (azimuth_deg, elevation_deg,
    distance_m) around ``target`` ((3,) m world), looking at it, image up towards world +z,
    horizontal field of view ``fov_deg``, image ``size`` (H, W) px."""
    az, el, dist = (math.radians(view[0]), math.radians(view[1]), float(view[2]))
    target = np.asarray(target, dtype=np.float64)
    centre = target + dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    R, t = look_at(centre, target)
    h, w = size
    f = 0.5 * w / math.tan(math.radians(fov_deg) / 2.0)
    K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    return Camera("view", ImageSize(h, w), K, np.zeros(5), R, t)


def simulate_ball(t_us: np.ndarray, joints: np.ndarray, fps: float, *, ball_at=None,
                  frames: np.ndarray | None = None) -> tuple[list[BallState], str]:
    """The scene stage's ball over the session's poses: one ``Scene.process`` per row.

    t_us : (F,) int µs, increasing; joints : (F, J, 3) m world; fps : frames/s (the scene's
    gap rule); ball_at : (3,) m where the ball starts at rest, or None = placed for the
    hardest kick in ``joints`` (``find_kick``), or ``SceneConfig.start_xyz`` without one.
    Returns the F balls after each row's step and a sentence on the placement.
    """
    from blobmocap.stages.scene import Scene, SceneConfig, find_kick  # noqa: PLC0415

    n = len(t_us)
    frames = np.arange(n) if frames is None else frames
    scene = Scene().open(SceneConfig(), fps=fps)
    if ball_at is not None:
        b = scene.reset(ball_at)
        how = f"at ({b.xyz[0]:.2f}, {b.xyz[1]:.2f}, {b.xyz[2]:.2f}) m"
    else:
        kick = find_kick(joints, t_us)
        if kick is None:
            how = "at the scene's start position (no kick found in the joints)"
        else:
            try:
                scene.place_for_kick(kick.point, kick.vel, limb=kick.limb)
            except ValueError:
                # the toe passes a little too high over a ball on the floor (find_kick's
                # test is the looser one): place it as for a toe at the ball's height
                scene.place_for_kick([kick.point[0], kick.point[1], scene.config.radius_m], kick.vel, limb=kick.limb)
            how = (f"in front of the {kick.limb.replace('_', ' ')}'s kick at frame {int(frames[kick.index])} "
                   f"({(t_us[kick.index] - t_us[0]) / US_PER_S:.2f} s)")
    balls = []
    dofs = np.full(23, np.nan)
    for i in range(n):
        t = int(t_us[i])
        pose = Pose(int(frames[i]), t, dofs, joints[i])
        balls.append(scene.process(PoseFrame(int(frames[i]), t, None, pose)).ball)  # type: ignore[arg-type]
    scene.close()
    return balls, how


# -- drawing primitives ----------------------------------------------------------------
def _fx(p) -> tuple[int, int]:
    return int(round(p[0] * _ONE)), int(round(p[1] * _ONE))


def _shade(colour, k: float) -> tuple[int, int, int]:
    if k <= 1.0:
        return tuple(int(round(c * k)) for c in colour)
    return tuple(int(round(c + (255 - c) * (k - 1.0))) for c in colour)


def _drawable(*pts) -> bool:
    return all(np.all(np.isfinite(p)) and np.all(np.abs(p) < _PIXEL_LIMIT) for p in pts)


def _capsule(img: np.ndarray, a: np.ndarray, b: np.ndarray, r_px: float, colour) -> None:
    """A shaded capsule from pixel a to b, radius r_px: an outline, the body, a lit band
    and a highlight towards the light (cv2's thick lines have round caps)."""
    d = b - a
    n = np.array([-d[1], d[0]])
    ln = float(np.hypot(*n))
    n = _LIGHT if ln < 1e-6 else n / ln
    if n @ _LIGHT < 0:
        n = -n
    for k, frac, off in ((0.35, 1.0, 0.0), (0.72, 0.86, 0.0), (1.0, 0.5, 0.22), (1.35, 0.16, 0.45)):
        th = max(1, int(round(2.0 * r_px * frac)) + (2 if k == 0.35 else 0))
        o = n * off * r_px
        cv2.line(img, _fx(a + o), _fx(b + o), _shade(colour, k), th, cv2.LINE_AA, _SHIFT)


def _sphere(img: np.ndarray, c: np.ndarray, r_px: float, colour, *, outline=True) -> None:
    """A shaded disc of radius r_px at pixel c; its centre pixel is ``colour`` exactly."""
    r_px = max(r_px, 1.0)
    if outline:
        cv2.circle(img, _fx(c), int(round((r_px + 1.0) * _ONE)), _shade(colour, 0.3), -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, _fx(c), int(round(r_px * _ONE)), _shade(colour, 0.72), -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, _fx(c + 0.2 * r_px * _LIGHT), int(round(0.75 * r_px * _ONE)), colour, -1, cv2.LINE_AA, _SHIFT)
    if r_px >= 4.0:
        cv2.circle(img, _fx(c + 0.5 * r_px * _LIGHT), int(round(0.22 * r_px * _ONE)), _shade(colour, 1.5), -1,
                   cv2.LINE_AA, _SHIFT)


def _caption(img: np.ndarray, lines: list[str], *, bottom: bool = False) -> None:
    """Lines of text at the top left (or the bottom left), white on a darkened band (an
    outline drawn with a thicker putText would not line up: its glyphs advance further)."""
    scale = max(0.45, img.shape[0] / 1000.0)
    step = int(round(24 * scale / 0.5))
    y0 = img.shape[0] - 10 - step * (len(lines) - 1) if bottom else int(round(22 * scale / 0.5))
    for i, text in enumerate(lines):
        p = (10, y0 + i * step)
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        band = img[max(0, p[1] - th - 4):min(img.shape[0], p[1] + base + 3), max(0, p[0] - 5):min(img.shape[1], p[0] + tw + 5)]
        band[:] = (band * 0.4).astype(np.uint8)
        cv2.putText(img, text, p, cv2.FONT_HERSHEY_SIMPLEX, scale, (235, 235, 235), 1, cv2.LINE_AA)


def _clip_segment(a: np.ndarray, b: np.ndarray, near: float):
    """Segment a-b (camera frame, m) clipped to z >= near, or None when behind."""
    if a[2] < near and b[2] < near:
        return None
    if a[2] < near:
        a = a + (b - a) * (near - a[2]) / (b[2] - a[2])
    elif b[2] < near:
        b = b + (a - b) * (near - b[2]) / (a[2] - b[2])
    return a, b


def _clip_polygon(poly: np.ndarray, near: float) -> np.ndarray:
    """Polygon (N, 3) in the camera frame clipped to z >= near (Sutherland-Hodgman)."""
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        pin, qin = p[2] >= near, q[2] >= near
        if pin:
            out.append(p)
        if pin != qin:
            out.append(p + (q - p) * (near - p[2]) / (q[2] - p[2]))
    return np.array(out).reshape(-1, 3)


def _pinhole(cam: Camera, xyz_cam: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points (z > 0) → (N, 2) px through K only."""
    xyz = np.atleast_2d(xyz_cam)
    uv = xyz[:, :2] / xyz[:, 2:3]
    return uv @ cam.K[:2, :2].T + cam.K[:2, 2]


def _floor(img: np.ndarray, cam: Camera, half: tuple[float, float, float, float], step: float = 0.5) -> None:
    x0, x1, y0, y1 = half
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    poly = _clip_polygon(cam.to_cam(corners), _NEAR)
    if len(poly) >= 3:
        uv = _pinhole(cam, poly)
        if _drawable(uv):
            cv2.fillPoly(img, [np.round(uv * _ONE).astype(np.int32)], FLOOR_BGR, cv2.LINE_AA, _SHIFT)
    for axis in (0, 1):
        lo, hi = (x0, x1) if axis == 0 else (y0, y1)
        olo, ohi = (y0, y1) if axis == 0 else (x0, x1)
        for v in np.arange(math.ceil(lo / step) * step, hi + 1e-9, step):
            a = np.array([v, olo, 0.0]) if axis == 0 else np.array([olo, v, 0.0])
            b = np.array([v, ohi, 0.0]) if axis == 0 else np.array([ohi, v, 0.0])
            seg = _clip_segment(*cam.to_cam(np.stack([a, b])), _NEAR)
            if seg is None:
                continue
            ua, ub = _pinhole(cam, np.stack(seg))
            if _drawable(ua, ub):
                major = abs(v - round(v)) < 1e-6
                cv2.line(img, _fx(ua), _fx(ub), GRID_MAJOR_BGR if major else GRID_BGR, 1, cv2.LINE_AA, _SHIFT)


def _ball_radius_px(cam: Camera, xyz: np.ndarray, radius_m: float, uv: np.ndarray) -> float:
    """Image radius of a sphere at ``xyz`` (m world) whose centre projects to ``uv``: the
    projection of a point ``radius_m`` from its centre along the camera's x axis."""
    edge = cam.project(xyz + radius_m * cam.R[0])[0]
    return float(np.hypot(*(edge - uv))) if np.all(np.isfinite(edge)) else 0.0


# -- the two pictures ----------------------------------------------------------------
def draw_avatar(cam: Camera, joints: np.ndarray, ball: BallState | None, *, floor=(-2.5, 2.5, -2.5, 2.5),
                caption: list[str] | None = None, hit: bool = False) -> np.ndarray:
    """The avatar view: a new (H, W, 3) uint8 BGR image of ``cam.size``.

    cam : the virtual pinhole camera (``view_camera``; its distortion is ignored);
    joints : (J, 3) m world (NaN joints leave their parts out); ball : the ball or None;
    floor : (xmin, xmax, ymin, ymax) m of the floor drawn with a 0.5 m grid; caption :
    lines of text at the top left; hit : draw the ball in its "touched" colour.
    """
    h, w = cam.size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = BACKGROUND_BGR
    _floor(img, cam, floor)
    f = float(cam.K[0, 0])
    items = []  # (depth m, kind, data): drawn far to near
    jc = cam.to_cam(np.asarray(joints, dtype=np.float64))
    for (ia, ib), (colour, radius) in zip(_PART_JOINTS, _PART_STYLE):
        a, b = jc[ia], jc[ib]
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and a[2] > _NEAR and b[2] > _NEAR:
            items.append((0.5 * (a[2] + b[2]), "capsule", (a, b, radius, colour)))
    head = jc[JOINT_INDEX["head"]]
    if np.all(np.isfinite(head)) and head[2] > _NEAR:
        items.append((head[2], "sphere", (head, HEAD_RADIUS, SKIN_BGR)))
    if ball is not None and np.all(np.isfinite(ball.xyz)):
        # the shadow on the floor first (it is under everything)
        ring = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
        sh = np.stack([ball.xyz[0] + 0.9 * ball.radius_m * np.cos(ring),
                       ball.xyz[1] + 0.9 * ball.radius_m * np.sin(ring), np.full(24, 0.001)], axis=1)
        poly = _clip_polygon(cam.to_cam(sh), _NEAR)
        if len(poly) >= 3:
            uv = _pinhole(cam, poly)
            if _drawable(uv):
                cv2.fillPoly(img, [np.round(uv * _ONE).astype(np.int32)], _shade(FLOOR_BGR, 0.55), cv2.LINE_AA, _SHIFT)
        bc = cam.to_cam(ball.xyz)[0]
        if bc[2] > _NEAR:
            items.append((bc[2], "sphere", (bc, ball.radius_m, BALL_HIT_BGR if hit else BALL_BGR)))
    items.sort(key=lambda it: -it[0])
    for _, kind, data in items:
        if kind == "capsule":
            a, b, radius, colour = data
            ua, ub = _pinhole(cam, np.stack([a, b]))
            if _drawable(ua, ub):
                _capsule(img, ua, ub, f * radius / (0.5 * (a[2] + b[2])), colour)
        else:
            c, radius, colour = data
            uc = _pinhole(cam, c)[0]
            if _drawable(uc):
                _sphere(img, uc, f * radius / c[2], colour)
    if caption:
        _caption(img, caption)
    return img


def draw_skeleton(image: np.ndarray, cam: Camera, joints: np.ndarray, ball: BallState | None, *,
                  caption: list[str] | None = None, hit: bool = False, samples: int = 9) -> np.ndarray:
    """A camera's image with the fitted skeleton and the ball projected by that camera (lens
    distortion included: each part a polyline through ``samples`` points). image (H, W, 3)
    uint8 BGR of ``cam.size``; joints (J, 3) m world; returns a new image."""
    pic = image.copy()
    h = pic.shape[0]
    th = max(2, int(round(h / 240.0)))
    joints = np.asarray(joints, dtype=np.float64)
    depth = cam.to_cam(joints)[:, 2]
    s = np.linspace(0.0, 1.0, samples)[:, None]
    items = []
    for (ia, ib), (colour, _) in zip(_PART_JOINTS, _PART_STYLE):
        a, b = joints[ia], joints[ib]
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            continue
        uv = cam.project(a + s * (b - a))
        if _drawable(uv):
            items.append((0.5 * (depth[ia] + depth[ib]), "line", (uv, colour)))
    if ball is not None and np.all(np.isfinite(ball.xyz)):
        uv = cam.project(ball.xyz)[0]
        if _drawable(uv):
            r = _ball_radius_px(cam, ball.xyz, ball.radius_m, uv)
            items.append((float(cam.to_cam(ball.xyz)[0, 2]), "ball", (uv, r)))
    items.sort(key=lambda it: -it[0])
    for _, kind, data in items:
        if kind == "line":
            uv, colour = data
            pts = [np.round(uv * _ONE).astype(np.int32)]
            cv2.polylines(pic, pts, False, (0, 0, 0), th + 2, cv2.LINE_AA, _SHIFT)
            cv2.polylines(pic, pts, False, colour, th, cv2.LINE_AA, _SHIFT)
            for end in (uv[0], uv[-1]):
                cv2.circle(pic, _fx(end), int(round((th + 1.5) * _ONE)), (0, 0, 0), -1, cv2.LINE_AA, _SHIFT)
                cv2.circle(pic, _fx(end), int(round((th + 0.5) * _ONE)), colour, -1, cv2.LINE_AA, _SHIFT)
        else:
            uv, r = data
            _sphere(pic, uv, r, BALL_HIT_BGR if hit else BALL_BGR)
    head = joints[JOINT_INDEX["head"]]
    if np.all(np.isfinite(head)):
        uv = cam.project(head)[0]
        if _drawable(uv):  # the head's centre, a dot of its own on top
            cv2.circle(pic, _fx(uv), int(round((th + 2.5) * _ONE)), (0, 0, 0), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(pic, _fx(uv), int(round((th + 1.5) * _ONE)), SKIN_BGR, -1, cv2.LINE_AA, _SHIFT)
    if caption:  # at the bottom: a camera's own picture often has its time stamp at the top
        _caption(pic, caption, bottom=True)
    return pic


# -- the session ---------------------------------------------------------------------
def render_session(session: Path, cfg: RenderConfig | None = None) -> RenderSummary:
    """Write ``SESSION/output/render/`` (module docstring). InputError: no session folder,
    no or a bad output/joints3d.csv, a ``cfg.cameras`` name the calibration lacks, a video
    whose size disagrees with the calibration, an unwritable output folder."""
    from tqdm import tqdm  # noqa: PLC0415

    from blobmocap.io.session import read_session_info, session_paths  # noqa: PLC0415
    from blobmocap.io.video import VideoWriter, find_video, iter_frames  # noqa: PLC0415
    from blobmocap.stages.scene import SceneConfig  # noqa: PLC0415

    cfg = RenderConfig() if cfg is None else cfg
    paths = session_paths(session)
    fps = read_session_info(paths.root).fps
    frames, t_us, joints = read_joints(paths.output / "joints3d.csv")
    if not np.any(np.all(np.isfinite(joints[:, JOINT_INDEX["pelvis"]]), axis=1)):
        raise InputError(paths.output / "joints3d.csv", "no fitted pose on any row")
    warnings: list[str] = []

    rig = None
    if cfg.overlays:
        from blobmocap.calib.rig import load_rig  # noqa: PLC0415

        if paths.calibration.exists():
            rig = load_rig(paths.calibration)
        elif cfg.cameras:
            raise InputError(paths.calibration, "calibration file not found")
        else:
            warnings.append(f"{paths.calibration}: not found; no overlay videos")
        if rig is not None and cfg.cameras:
            unknown = [c for c in cfg.cameras if c not in rig.names]
            if unknown:
                raise InputError(paths.calibration, f"no camera named {', '.join(unknown)} "
                                                    f"(cameras: {', '.join(rig.names)})")

    from blobmocap.cli import _writable_dir  # noqa: PLC0415

    # created and written to once: a read-only folder that exists fails here, not in the encoder
    out = _writable_dir(paths.output / "render")

    if cfg.ball:
        balls, how = simulate_ball(t_us, joints, fps, ball_at=cfg.ball_at, frames=frames)
    else:
        balls, how = [None] * len(frames), "none"
    hit_rows = [i for i, b in enumerate(balls) if b is not None and b.hit is not None]

    # output frame k (frame number first + k) shows row rows[k]: the last row at or before it
    n = int(frames[-1] - frames[0] + 1)
    if cfg.max_frames is not None:
        n = min(n, cfg.max_frames)
    numbers = frames[0] + np.arange(n)
    rows = np.searchsorted(frames, numbers, side="right") - 1
    # the ball's colour says "touched" for 0.3 s after a contact (the viewer's)
    hit_until = np.full(n, -1, dtype=np.int64)
    last_hit, hit_limb = -(10**9), [""] * n
    hit_set = {int(frames[i]): balls[i].hit for i in hit_rows}
    for k, f in enumerate(numbers):
        if int(f) in hit_set:
            last_hit, limb = int(f), hit_set[int(f)]
        if f - last_hit <= round(0.3 * fps):
            hit_until[k] = last_hit
            hit_limb[k] = limb

    def caption(k: int, extra: str = "") -> list[str]:
        i = rows[k]
        t = (t_us[i] - t_us[0]) / US_PER_S + (numbers[k] - frames[i]) / fps
        lines = [f"{extra}frame {int(numbers[k])}  {t:6.2f} s"]
        if hit_until[k] >= 0:
            lines.append(f"ball: {hit_limb[k].replace('_', ' ')}")
        return lines

    files: list[Path] = []
    walls = SceneConfig().walls_m or (-2.5, 2.5, -2.5, 2.5)
    if cfg.avatar:
        target = np.nanmean(joints[:, JOINT_INDEX["pelvis"]], axis=0)
        vcam = view_camera(target, cfg.view, cfg.size, cfg.fov_deg)
        path = out / "avatar.mp4"
        with VideoWriter(path, fps) as writer:
            for k in tqdm(range(n), desc="avatar", unit="frame", disable=not cfg.progress, file=sys.stderr):
                i = rows[k]
                writer.write(draw_avatar(vcam, joints[i], balls[i], floor=walls, caption=caption(k),
                                         hit=hit_until[k] >= 0))
        files.append(path)

    if rig is not None:
        for cam in rig.cameras:
            if cfg.cameras and cam.name not in cfg.cameras:
                continue
            video = find_video(paths.videos, cam.name)
            if video is None:
                warnings.append(f"{paths.videos / cam.name}: no video; no overlay for {cam.name}")
                continue
            path = out / f"overlay_{cam.name}.mp4"
            written = 0
            blank = np.zeros((cam.size.height, cam.size.width, 3), np.uint8)
            with VideoWriter(path, fps) as writer:
                bar = tqdm(total=n, desc=f"overlay {cam.name}", unit="frame", disable=not cfg.progress, file=sys.stderr)
                for f, image in enumerate(iter_frames(video)):
                    if f < numbers[0]:
                        continue
                    if written >= n:
                        break
                    if image is None:
                        image = blank
                    elif image.shape[:2] != tuple(cam.size):
                        raise InputError(video, f"frames are {image.shape[1]}x{image.shape[0]}, the calibration says "
                                                f"{cam.size.width}x{cam.size.height}")
                    k = f - int(numbers[0])
                    i = rows[k]
                    writer.write(draw_skeleton(image, cam, joints[i], balls[i], caption=caption(k, f"{cam.name}  "),
                                               hit=hit_until[k] >= 0))
                    written += 1
                    bar.update()
                bar.close()
            if written < n:
                warnings.append(f"{video}: {written} of the {n} frames to render; overlay_{cam.name}.mp4 is shorter")
            files.append(path)
    return RenderSummary(frames=n, files=tuple(files), ball=how, hits=len(hit_rows), warnings=tuple(warnings))
