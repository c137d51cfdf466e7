"""The studio's subject: the body as capsules and spheres, dressed as the seed asks.

The subject wears a long-sleeved shirt (torso and arms to the wrists), trousers
(pelvis and legs to the ankles) and socks (the feet); face and hands are skin
(METHOD.md §2). Each body part is a capsule between two joints (a sphere for the
head) whose radius scales with the subject's height. Which colour class a primitive
wears, and which blob it belongs to, is recorded so that the renderer can write
ground-truth labels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from blobmocap.conventions import BLOB_INDEX, COLOR_CLASSES, JOINT_INDEX

#: Default clothing colours, RGB 0–255 (configurable with ``--color CLASS=R,G,B``).
#: Chosen as the seed asks: each as different from skin as possible.
DEFAULT_COLORS_RGB: dict[str, tuple[int, int, int]] = {
    "skin": (214, 160, 130),
    "shirt": (40, 80, 185),
    "trousers": (45, 125, 70),
    "socks": (235, 205, 40),
}


@dataclass(frozen=True)
class Primitive:
    """One capsule (``b`` is None for a sphere) of the body.

    a, b : joint names of the capsule's axis end points.
    radius : m, for a 1.70 m subject (scaled with the height).
    cls : colour class worn.
    blob : blob index it belongs to, or -1 (e.g. sleeves are shirt but not the torso blob).
    shorten : fraction of the axis trimmed off the ``b`` end (keeps hands and feet compact).
    offset : (3,) m added to ``a`` in world (for spheres).
    """

    a: str
    b: str | None
    radius: float
    cls: str
    blob: int
    shorten: float = 0.0
    offset: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))


def _p(a, b, r, cls, blob=None, shorten=0.0):
    return Primitive(a, b, r, cls, BLOB_INDEX[blob] if blob else -1, shorten)


# Order matters only for equal depths; the renderer z-buffers.
BODY_PRIMITIVES: tuple[Primitive, ...] = (
    # torso: a broad shirt made of three capsules from the hips to the shoulders
    _p("pelvis", "neck", 0.115, "shirt", "torso", 0.0),
    _p("left_hip", "left_shoulder", 0.085, "shirt", "torso", 0.08),
    _p("right_hip", "right_shoulder", 0.085, "shirt", "torso", 0.08),
    _p("left_shoulder", "right_shoulder", 0.06, "shirt", "torso"),
    # pelvis in trousers
    _p("left_hip", "right_hip", 0.105, "trousers"),
    # neck and head
    _p("neck", "head", 0.05, "skin", None, 0.4),
    Primitive("head", None, 0.105, "skin", BLOB_INDEX["head"]),
    # arms: sleeves to the wrists (trimmed so the round cap ends at the wrist), then hands
    _p("left_shoulder", "left_elbow", 0.05, "shirt"),
    _p("left_elbow", "left_wrist", 0.042, "shirt", None, 0.15),
    _p("left_wrist", "left_hand_tip", 0.037, "skin", "left_hand", 0.2),
    _p("right_shoulder", "right_elbow", 0.05, "shirt"),
    _p("right_elbow", "right_wrist", 0.042, "shirt", None, 0.15),
    _p("right_wrist", "right_hand_tip", 0.037, "skin", "right_hand", 0.2),
    # legs: trousers to the ankles, then socks
    _p("left_hip", "left_knee", 0.075, "trousers"),
    _p("left_knee", "left_ankle", 0.058, "trousers", None, 0.08),
    _p("left_ankle", "left_toe", 0.043, "socks", "left_foot", 0.1),
    _p("right_hip", "right_knee", 0.075, "trousers"),
    _p("right_knee", "right_ankle", 0.058, "trousers", None, 0.08),
    _p("right_ankle", "right_toe", 0.043, "socks", "right_foot", 0.1),
)


@dataclass(frozen=True)
class Capsules:
    """The posed primitives of one frame, as arrays for the renderer.

    a, b : (P, 3) float64 m world axis end points (a == b for spheres).
    radius : (P,) float64 m.
    cls : (P,) int64 index into COLOR_CLASSES.
    blob : (P,) int64 blob index or -1.
    """

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    cls: np.ndarray
    blob: np.ndarray


def pose_capsules(joints: np.ndarray, height_m: float = 1.70, cut=None) -> Capsules:
    """Place the body primitives for one frame of joints ((J, 3) m world).

    cut : a :class:`blobmocap.studio.draw.GarmentCut`, or None for today's cut (this
        path is kept as it was, so default renders stay byte-identical).
    """
    if cut is not None:
        return _pose_cut(joints, height_m, cut)
    s = height_m / 1.70
    a = np.empty((len(BODY_PRIMITIVES), 3))
    b = np.empty_like(a)
    for i, p in enumerate(BODY_PRIMITIVES):
        a[i] = joints[JOINT_INDEX[p.a]]
        if p.b is None:
            b[i] = a[i]
        else:
            end = joints[JOINT_INDEX[p.b]]
            b[i] = end - p.shorten * (end - a[i])
    radius = np.array([p.radius * s for p in BODY_PRIMITIVES])
    cls = np.array([COLOR_CLASSES.index(p.cls) for p in BODY_PRIMITIVES])
    blob = np.array([p.blob for p in BODY_PRIMITIVES])
    return Capsules(a, b, radius, cls, blob)


_TORSO_FROM = ("pelvis", "left_hip", "right_hip")


def _pose_cut(joints: np.ndarray, height_m: float, cut) -> Capsules:
    """:func:`pose_capsules` for a drawn garment cut (see :mod:`blobmocap.studio.draw`).

    The hem moves the lower ends of the shirt's torso capsules along the trunk (pelvis →
    neck), by ``cut.hem_m`` x H/1.70; above the default a trousers waistband fills the
    gap. Shorter sleeves bare the forearm (skin, counted in the hand's blob); shorter
    trousers bare the shin, covered by the sock (the foot's blob). Shirt and trouser
    radii scale by their factors.
    """
    s = height_m / 1.70
    J = JOINT_INDEX
    up = joints[J["neck"]] - joints[J["pelvis"]]
    up = up / (np.linalg.norm(up) + 1e-12)
    hem = cut.hem_m * s
    rows: list[tuple[np.ndarray, np.ndarray, float, str, int]] = []
    for p in BODY_PRIMITIVES:
        a = joints[J[p.a]].copy()
        r = p.radius * s * (cut.shirt_radius if p.cls == "shirt" else cut.trouser_radius if p.cls == "trousers" else 1.0)
        if p.b is None:
            rows.append((a, a.copy(), r, p.cls, p.blob))
            continue
        end = joints[J[p.b]]
        b = end - p.shorten * (end - a)
        if p.cls == "shirt" and p.blob == BLOB_INDEX["torso"] and p.a in _TORSO_FROM:
            a = a + hem * up
        if p.cls == "shirt" and p.b.endswith("_wrist") and cut.sleeve_short_m > 0:
            side = p.b.split("_")[0]
            length = np.linalg.norm(end - a) + 1e-12
            b = end - min(p.shorten + cut.sleeve_short_m * s / length, 0.9) * (end - a)
            rows.append((b.copy(), end.copy(), 0.037 * s, "skin", BLOB_INDEX[f"{side}_hand"]))
        if p.cls == "trousers" and p.b.endswith("_ankle") and cut.trouser_short_m > 0:
            side = p.b.split("_")[0]
            length = np.linalg.norm(end - a) + 1e-12
            b = end - min(p.shorten + cut.trouser_short_m * s / length, 0.9) * (end - a)
            rows.append((b.copy(), end.copy(), 0.045 * s, "socks", BLOB_INDEX[f"{side}_foot"]))
        rows.append((a, b, r, p.cls, p.blob))
    if hem > 0:
        pel = joints[J["pelvis"]]
        rows.append((pel.copy(), pel + hem * up, 0.105 * s * cut.trouser_radius, "trousers", -1))
    return Capsules(
        np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
        np.array([COLOR_CLASSES.index(r[3]) for r in rows]), np.array([r[4] for r in rows]),
    )
