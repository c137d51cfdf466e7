"""Randomised subjects and sessions for the studio (issue 14, the randomised benchmark).

A :class:`SessionDraw` is one seeded draw of everything the studio can vary: the
subject's stature and proportions, the garment's cut, the four colours, the camera rig
and the room. ``draw_session(seed)`` makes one with ``np.random.default_rng(seed)``;
the same seed always gives the same draw. The studio renders today's fixed subject,
rig and room when no draw is given (byte-identical to before the draw existed).

Ranges (all uniform unless said; lengths scale with the stature where noted)

    stature                1.50 - 1.95 m
    legs, trunk            x 0.92 - 1.08 the clip's own hip→ankle / pelvis→neck, then the
                           whole body is rescaled to the stature (so they are proportions)
    shoulders              x 0.85 - 1.15 the clip's neck→shoulder vectors
    hem                    -0.06 - +0.20 m (x H/1.70) from today's cut (the shirt's round
                           end at the hip joints): + is shorter, towards the waist, with the
                           trousers' waistband showing; - covers the hips
    sleeves                0 - 6 cm short of today's (at the wrist): forearm skin shows
    trousers               0 - 5 cm short of today's (at the ankle): the sock shows
    shirt, trouser radii   x 0.70 - 1.30 (tight to loose)
    colours                skin: one of eight skin tones (light to dark) with jitter; shirt,
                           trousers and socks: random, chroma >= 20 and L* 30 - 85; every
                           pair of the four, skin included, at least MIN_DELTA_E apart in
                           CIE L*a*b* (OpenCV's Lab of float RGB, CIE76 ΔE)
    cameras                3 - 8, evenly spread in azimuth +- a third of the spacing, each
                           1.0 - 3.0 m high and 2.5 - 5.0 m from the volume's centre, aimed at
                           its middle; the focal length is today's 560 - 620 px, shortened
                           where the camera is close so that a 2.1 m tall volume 1 m nearer
                           still fits the frame
    room                   large enough to hold the rig; floor tiles 0.3 - 0.8 m, tone
                           contrast 0.05 - 0.30, coloured as a washed-out clothing colour
                           (50 - 85 % grey); three posters, each near one clothing colour
                           (ΔE 8 - 25 from it)
    height in session.toml given or not, at even odds
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from blobmocap.conventions import JOINT_INDEX

#: Minimum CIE76 ΔE between any two of the four colours (skin included).
MIN_DELTA_E = 30.0
#: Skin tones, RGB, light to dark (jittered by a few ΔE per draw).
SKIN_TONES_RGB: tuple[tuple[int, int, int], ...] = (
    (240, 205, 185), (226, 180, 150), (214, 160, 130), (198, 140, 105),
    (176, 118, 84), (150, 98, 68), (120, 78, 54), (92, 60, 42),
)
STATURE_M = (1.50, 1.95)
LEGS = (0.92, 1.08)
TRUNK = (0.92, 1.08)
SHOULDERS = (0.85, 1.15)
HEM_M = (-0.06, 0.20)
SLEEVE_SHORT_M = (0.0, 0.06)
TROUSER_SHORT_M = (0.0, 0.05)
RADIUS_SCALE = (0.70, 1.30)
N_CAMERAS = (3, 8)
CAMERA_HEIGHT_M = (1.0, 3.0)
CAMERA_DISTANCE_M = (2.5, 5.0)


@dataclass(frozen=True)
class GarmentCut:
    """How the clothes are cut, relative to the studio's default (all zeros / ones).

    hem_m : m, the shirt's lower end moved up (+) or down (-) along the trunk.
    sleeve_short_m, trouser_short_m : m, how much shorter than to the wrist / ankle.
    shirt_radius, trouser_radius : radius factors of the shirt's / trousers' capsules.
    """

    hem_m: float = 0.0
    sleeve_short_m: float = 0.0
    trouser_short_m: float = 0.0
    shirt_radius: float = 1.0
    trouser_radius: float = 1.0


@dataclass(frozen=True)
class SubjectDraw:
    """One subject: stature (m), proportions (factors), the cut and the colours (RGB)."""

    stature_m: float
    legs: float
    trunk: float
    shoulders: float
    cut: GarmentCut
    colors_rgb: dict[str, tuple[int, int, int]]


@dataclass(frozen=True)
class RoomStyle:
    """The room's size and look. Defaults are today's room.

    half_m, height_m : m, walls at |x|, |y| = half_m; ceiling at height_m.
    floor_bgr : floor base colour (BGR 0-255); tile_m : m, tile size;
    tone : tile-to-tile tone contrast; posters_bgr : the three posters' colours (BGR).
    """

    half_m: float = 4.5
    height_m: float = 3.0
    floor_bgr: tuple[float, float, float] = (128.0, 128.0, 124.0)
    tile_m: float = 0.5
    tone: float = 0.1
    posters_bgr: tuple[tuple[float, float, float], ...] = ((120, 110, 150), (110, 140, 130), (90, 100, 120))


@dataclass(frozen=True)
class RigDraw:
    """The cameras: per camera azimuth (rad), distance (m) and height (m) of its centre."""

    azimuth: tuple[float, ...]
    distance_m: tuple[float, ...]
    height_m: tuple[float, ...]

    @property
    def n(self) -> int:
        return len(self.azimuth)


@dataclass(frozen=True)
class SessionDraw:
    """One draw of the randomised benchmark (see the module docstring for the ranges)."""

    seed: int
    subject: SubjectDraw
    rig: RigDraw
    room: RoomStyle
    height_known: bool
    #: Smallest ΔE between a poster and the clothing colour it imitates.
    poster_delta_e: float

    def factors(self) -> dict[str, float]:
        """The randomised factors as one flat dict of numbers (for tables and plots)."""
        s, c = self.subject, self.subject.cut
        cols = list(s.colors_rgb.values())
        return {
            "stature_m": s.stature_m, "legs": s.legs, "trunk": s.trunk, "shoulders": s.shoulders,
            "hem_m": c.hem_m, "sleeve_short_m": c.sleeve_short_m, "trouser_short_m": c.trouser_short_m,
            "shirt_radius": c.shirt_radius, "trouser_radius": c.trouser_radius,
            "min_colour_delta_e": min_delta_e(cols), "poster_delta_e": self.poster_delta_e,
            "floor_tone": self.room.tone, "n_cameras": float(self.rig.n),
            "camera_height_m": float(np.mean(self.rig.height_m)), "camera_distance_m": float(np.mean(self.rig.distance_m)),
            "height_known": float(self.height_known),
        }

    def to_json(self) -> dict:
        return asdict(self)


# -- colour --------------------------------------------------------------------------
def rgb_to_lab(rgb) -> np.ndarray:
    """(N, 3) RGB 0-255 → (N, 3) CIE L*a*b* (OpenCV, float input: L 0-100)."""
    a = np.asarray(rgb, np.float32).reshape(-1, 1, 3) / 255.0
    return cv2.cvtColor(a, cv2.COLOR_RGB2Lab).reshape(-1, 3).astype(np.float64)


def delta_e(rgb1, rgb2) -> float:
    """CIE76 ΔE between two RGB colours."""
    lab = rgb_to_lab([rgb1, rgb2])
    return float(np.linalg.norm(lab[0] - lab[1]))


def min_delta_e(colours) -> float:
    """Smallest pairwise ΔE of a list of RGB colours."""
    lab = rgb_to_lab(colours)
    d = np.linalg.norm(lab[:, None] - lab[None], axis=2)
    return float(d[np.triu_indices(len(lab), 1)].min())


def _draw_colours(rng: np.random.Generator) -> dict[str, tuple[int, int, int]]:
    base = np.array(SKIN_TONES_RGB[rng.integers(len(SKIN_TONES_RGB))], float)
    skin = tuple(int(v) for v in np.clip(base + rng.normal(0, 4, 3), 0, 255))
    chosen = [skin]
    while len(chosen) < 4:
        c = tuple(int(v) for v in rng.integers(0, 256, 3))
        L, a, b = rgb_to_lab([c])[0]
        if not (30 <= L <= 85 and np.hypot(a, b) >= 20):
            continue
        if all(delta_e(c, o) >= MIN_DELTA_E for o in chosen):
            chosen.append(c)
    return dict(zip(("skin", "shirt", "trousers", "socks"), chosen))


def _near_colour(rng: np.random.Generator, rgb, lo: float, hi: float) -> tuple[tuple[int, int, int], float]:
    """A colour ΔE lo-hi from ``rgb`` (rejection sampling), and its ΔE."""
    while True:
        c = np.clip(np.asarray(rgb, float) + rng.normal(0, hi / 2, 3), 0, 255).astype(int)
        d = delta_e(rgb, c)
        if lo <= d <= hi:
            return tuple(int(v) for v in c), d


# -- the draw ------------------------------------------------------------------------
def draw_session(seed: int) -> SessionDraw:
    """One seeded draw of subject, garment, colours, rig and room."""
    rng = np.random.default_rng(seed)
    u = rng.uniform
    cut = GarmentCut(hem_m=u(*HEM_M), sleeve_short_m=u(*SLEEVE_SHORT_M), trouser_short_m=u(*TROUSER_SHORT_M),
                     shirt_radius=u(*RADIUS_SCALE), trouser_radius=u(*RADIUS_SCALE))
    colours = _draw_colours(rng)
    subject = SubjectDraw(stature_m=u(*STATURE_M), legs=u(*LEGS), trunk=u(*TRUNK), shoulders=u(*SHOULDERS),
                          cut=cut, colors_rgb=colours)
    n = int(rng.integers(N_CAMERAS[0], N_CAMERAS[1] + 1))
    az0 = u(0, 2 * np.pi)
    az = tuple(float(az0 + 2 * np.pi * i / n + u(-1, 1) * np.pi / n / 1.5) for i in range(n))
    dist = tuple(float(u(*CAMERA_DISTANCE_M)) for _ in range(n))
    hgt = tuple(float(u(*CAMERA_HEIGHT_M)) for _ in range(n))
    rig = RigDraw(az, dist, hgt)
    extent = max(max(abs(d * np.cos(a)), abs(d * np.sin(a))) for a, d in zip(az, dist))
    clothes = [colours["shirt"], colours["trousers"], colours["socks"]]
    floor_src = np.array(clothes[rng.integers(3)], float)
    grey = u(0.5, 0.85)
    floor_rgb = (1 - grey) * floor_src + grey * 128.0
    posters, dists = [], []
    for k in range(3):
        c, d = _near_colour(rng, clothes[k], 8.0, 25.0)
        posters.append(tuple(float(v) for v in c[::-1]))
        dists.append(d)
    room = RoomStyle(half_m=max(4.5, float(extent) + 0.4), height_m=max(3.0, max(hgt) + 0.4),
                     floor_bgr=tuple(float(v) for v in floor_rgb[::-1]), tile_m=u(0.3, 0.8), tone=u(0.05, 0.30),
                     posters_bgr=tuple(posters))
    return SessionDraw(seed=int(seed), subject=subject, rig=rig, room=room, height_known=bool(rng.integers(2)),
                       poster_delta_e=float(min(dists)))


# -- proportions ---------------------------------------------------------------------
def _bones() -> tuple[tuple[str, str, str], ...]:
    """(parent, child, factor name) in an order where every parent comes before its child."""
    bones = [("pelvis", "neck", "trunk"), ("neck", "head", ""), ("head", "head_top", "")]
    for s in ("left", "right"):
        bones += [("neck", f"{s}_shoulder", "shoulders"), (f"{s}_shoulder", f"{s}_elbow", ""),
                  (f"{s}_elbow", f"{s}_wrist", ""), (f"{s}_wrist", f"{s}_hand_tip", ""),
                  ("pelvis", f"{s}_hip", ""), (f"{s}_hip", f"{s}_knee", "legs"),
                  (f"{s}_knee", f"{s}_ankle", "legs"), (f"{s}_ankle", f"{s}_toe", "")]
    return tuple(bones)


_BONES = _bones()


def _stature_parts(joints: np.ndarray) -> tuple[float, float]:
    """Median leg (hip→knee→ankle, mean of sides) and trunk (pelvis→neck) lengths, m."""
    j = JOINT_INDEX
    n = lambda a, b: np.linalg.norm(joints[:, j[a]] - joints[:, j[b]], axis=1)  # noqa: E731
    leg = np.median(0.5 * (n("left_hip", "left_knee") + n("left_knee", "left_ankle")
                           + n("right_hip", "right_knee") + n("right_knee", "right_ankle")))
    return float(leg), float(np.median(n("pelvis", "neck")))


def apply_proportions(joints: np.ndarray, subject: SubjectDraw) -> np.ndarray:
    """Retarget a clip's joints ((F, J, 3) m, already scaled to ``subject.stature_m``)
    onto the drawn proportions: every bone keeps its direction per frame; the legs, the
    trunk and the neck→shoulder vectors are scaled by their factors; the feet are put
    back on the floor (the 2nd percentile of the lower toe as before) and the body is
    scaled uniformly about the floor below the mean pelvis so that the stature (the
    leg + trunk change added to ``stature_m``) is ``stature_m`` again.
    """
    joints = np.asarray(joints, np.float64)
    factor = {"": 1.0, "trunk": subject.trunk, "legs": subject.legs, "shoulders": subject.shoulders}
    out = np.empty_like(joints)
    p = JOINT_INDEX["pelvis"]
    out[:, p] = joints[:, p]
    for a, b, f in _BONES:
        ia, ib = JOINT_INDEX[a], JOINT_INDEX[b]
        out[:, ib] = out[:, ia] + factor[f] * (joints[:, ib] - joints[:, ia])
    toes = [JOINT_INDEX["left_toe"], JOINT_INDEX["right_toe"]]
    floor_before = np.percentile(joints[:, toes, 2].min(axis=1), 2.0)
    floor_after = np.percentile(out[:, toes, 2].min(axis=1), 2.0)
    out[..., 2] += floor_before - floor_after
    leg, trunk = _stature_parts(joints)
    grown = subject.stature_m + (subject.legs - 1) * leg + (subject.trunk - 1) * trunk
    s = subject.stature_m / grown
    c = np.array([*joints[:, p, :2].mean(axis=0), 0.0])
    return c + s * (out - c)
