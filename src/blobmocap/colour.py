"""The colour model of METHOD.md §2.1 (eq. 1) and colour identification of §2.2 (eq. 2).

Eq. 1: for a pixel (r, g, b) with intensity i = (r + g + b) / 3, each colour class models
each channel as a quadratic through the origin, ``r(i) = R1 i² + R2 i`` (likewise g, b),
fitted by linear least squares over the class's training pixels (three independent
2-parameter fits). Eq. 2: the error of a pixel against a class is
``e = (r - r(i))² + (g - g(i))² + (b - b(i))²``; the pixel belongs to the class with the
smallest error among the classes whose threshold it passes **[our choice for ties of
several classes]**, else it is unknown (-1).

Our choices, each documented where it is made:

* **Intensity range per class.** Every curve of eq. 1 goes through black, so all classes
  look alike in the dark, and a quadratic is not to be trusted far outside the
  intensities it was fitted on. A class only accepts pixels whose intensity lies in its
  training range (0.1 %–99.9 % quantiles of the training intensities, widened by
  ``RANGE_WIDEN``) and never below ``DARK_FLOOR_INTENSITY``: darker pixels are unknown.
* **Thresholds from the training errors** (:func:`learn_colour_model`): no hand tuning.
* **A look-up table** over all 2^24 BGR colours (:class:`ColourLUT`): identification of a
  frame is one gather. The table is built by the very same kernel as the exact path, so
  the two agree exactly (tested).

Images are ``(H, W, 3) uint8`` BGR as OpenCV delivers them (conventions.py); patches are
``(H, W, 4) uint8`` BGRA. Eq. 1 is symmetric in channel order, but names here are right:
``coef[k, 0]`` is the red channel's (R1, R2), ``coef[k, 1]`` green's, ``coef[k, 2]`` blue's.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from blobmocap.conventions import COLOR_CLASSES
from blobmocap.errors import InputError

#: Pixels darker than this intensity (0..255) are "unknown" for every class: near black
#: every eq. 1 curve converges to the origin and sensor noise outweighs the colour.
DARK_FLOOR_INTENSITY: float = 16.0
#: The training intensity range (0.1 %..99.9 % quantiles) is widened by this fraction of
#: its end values (lo * (1 - w), hi * (1 + w)), so slightly darker / brighter shading of
#: the same cloth is still accepted.
RANGE_WIDEN: float = 0.10
#: A class's threshold starts at this multiple of the 99th percentile of its own training
#: errors (e is a squared distance, so 2.0 is sqrt(2) in colour distance).
THRESHOLD_MARGIN: float = 2.0
#: ... never below this (DN²): 3 channels with an RMS of 3 DN each, so noise-free or
#: perfectly flat training patches still accept a real camera's noise and rounding.
THRESHOLD_FLOOR: float = 27.0
#: Consistency with the other classes: a threshold is lowered until at most this fraction
#: of the other classes' training pixels (in this class's intensity range) pass it ...
FOREIGN_PASS_RATE: float = 0.005
#: ... but never below the error quantile that keeps this fraction of its own pixels.
OWN_KEEP_RATE: float = 0.95
#: Alpha at or above this marks a patch pixel as the class (soft, semi-transparent edges
#: of a hand-cut patch are mixed colours).
ALPHA_OPAQUE: int = 128
#: Fewest training pixels (above the dark floor) per class.
MIN_PIXELS: int = 20
#: Separability warnings (:func:`separability_report`): more than this fraction of one
#: class's training pixels identified as another class ...
CONFUSION_WARN: float = 0.02
#: ... or fewer than this fraction of a class's own pixels recognised at all.
RECALL_WARN: float = 0.90

_N_SUMS = 766  # r + g + b takes the values 0..765


@dataclass(frozen=True)
class ColourModel:
    """Eq. 1 colour models of K classes plus their eq. 2 acceptance rules (METHOD.md §2).

    classes : tuple of K class names; identification returns indices into it.
    coef : (K, 3, 2) float64, per class the (quadratic, linear) coefficients of the red,
        green and blue channel: ``coef[k] = [[R1, R2], [G1, G2], [B1, B2]]``; channel values
        and intensity in DN (0..255).
    threshold : (K,) float64, DN², the largest eq. 2 error e a pixel may have to belong
        to the class.
    intensity_range : (K, 2) float64, DN, the [lo, hi] intensity a pixel must have to
        belong to the class (lo >= DARK_FLOOR_INTENSITY when learnt).
    """

    classes: tuple[str, ...]
    coef: np.ndarray
    threshold: np.ndarray
    intensity_range: np.ndarray

    def __post_init__(self) -> None:
        k = len(self.classes)
        if k == 0 or len(set(self.classes)) != k:
            raise ValueError(f"classes: expected distinct names, got {self.classes}")
        coef = np.asarray(self.coef, dtype=np.float64)
        thr = np.asarray(self.threshold, dtype=np.float64)
        rng = np.asarray(self.intensity_range, dtype=np.float64)
        if coef.shape != (k, 3, 2):
            raise ValueError(f"coef: expected ({k}, 3, 2), got {coef.shape}")
        if thr.shape != (k,):
            raise ValueError(f"threshold: expected ({k},), got {thr.shape}")
        if rng.shape != (k, 2):
            raise ValueError(f"intensity_range: expected ({k}, 2), got {rng.shape}")
        if not (np.all(np.isfinite(coef)) and np.all(np.isfinite(thr)) and np.all(np.isfinite(rng))):
            raise ValueError("coef, threshold and intensity_range must be finite")
        if np.any(thr < 0):
            raise ValueError(f"threshold: expected >= 0, got {thr}")
        if np.any(rng[:, 0] > rng[:, 1]):
            raise ValueError(f"intensity_range: expected lo <= hi, got {rng}")
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "threshold", thr)
        object.__setattr__(self, "intensity_range", rng)

    def model_rgb(self, intensity: np.ndarray) -> np.ndarray:
        """Eq. 1 model colours. intensity (N,) DN → (K, N, 3) float64 RGB, DN."""
        i = np.asarray(intensity, dtype=np.float64)
        basis = np.stack([i * i, i])  # (2, N)
        return np.einsum("kcp,pn->knc", self.coef, basis)


# --------------------------------------------------------------------------- eq. 1 fit


def fit_eq1(rgb: np.ndarray) -> np.ndarray:
    """Fit eq. 1 to training pixels by linear least squares (METHOD.md §2.1).

    rgb : (M, 3) float or uint8, the m training pixels in **RGB** order, DN.
    Returns (3, 2) float64: [[R1, R2], [G1, G2], [B1, B2]], one independent 2-parameter fit
    through the origin per channel (``np.linalg.lstsq`` on the design matrix [i², i]).
    """
    x = np.asarray(rgb, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"rgb: expected (M, 3), got {x.shape}")
    i = x.mean(axis=1)
    if x.shape[0] < 2 or np.ptp(i) == 0.0:
        raise ValueError("rgb: need at least two different intensities to fit eq. 1")
    design = np.stack([i * i, i], axis=1)  # (M, 2)
    sol, *_ = np.linalg.lstsq(design, x, rcond=None)  # (2, 3): one column per channel
    return sol.T.copy()


def _sum_tables(model: ColourModel) -> tuple[np.ndarray, np.ndarray]:
    """The model colours and thresholds at every possible channel sum s = r + g + b.

    Returns pred (K, 3, 766) float32, the eq. 1 colours at i = s / 3 in **BGR** order (DN),
    and thr (K, 766) float32, the class's threshold (DN²) where i lies in its intensity
    range and -1 (nothing passes) elsewhere. Evaluating eq. 1 at the 766 possible
    intensities once is exact: a uint8 pixel's intensity is always one of them.
    """
    i = np.arange(_N_SUMS, dtype=np.float64) / 3.0
    rgb = model.model_rgb(i)  # (K, 766, 3)
    pred = np.ascontiguousarray(rgb[:, :, ::-1].transpose(0, 2, 1), dtype=np.float32)
    lo, hi = model.intensity_range[:, :1], model.intensity_range[:, 1:]
    inside = (i[None] >= lo) & (i[None] <= hi)
    thr = np.where(inside, model.threshold[:, None], -1.0).astype(np.float32)
    return pred, thr


def _errors_sum(pred: np.ndarray, b: np.ndarray, g: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Eq. 2 errors (K, N) float32 DN² of pixels given as float32 channels and int sums."""
    e = np.empty((pred.shape[0], s.shape[0]), np.float32)
    t = np.empty(s.shape[0], np.float32)
    for k in range(pred.shape[0]):
        ek = e[k]
        for c, ch in enumerate((b, g, r)):
            np.take(pred[k, c], s, out=t)  # np.take is several times faster than pred[s]
            np.subtract(ch, t, out=t)
            np.multiply(t, t, out=t)
            if c == 0:
                ek[:] = t
            else:
                ek += t
    return e


def _classify(pred: np.ndarray, thr: np.ndarray, b, g, r, s) -> np.ndarray:
    """The eq. 2 decision (N,) int8 for float32 channels b, g, r (N,) and int sums s (N,).

    The one kernel behind both the exact path and the look-up table, so they agree.
    """
    n = s.shape[0]
    best_e = np.full(n, np.inf, np.float32)
    best = np.full(n, -1, np.int8)
    e = _errors_sum(pred, b, g, r, s)
    t = np.empty(n, np.float32)
    win = np.empty(n, bool)
    less = np.empty(n, bool)
    for k in range(pred.shape[0]):
        np.take(thr[k], s, out=t)
        np.less_equal(e[k], t, out=win)
        np.less(e[k], best_e, out=less)  # strict: on a tie the lower class index wins
        win &= less
        np.copyto(best_e, e[k], where=win)
        np.copyto(best, k, where=win)
    return best


def _split_bgr(bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) uint8 BGR → float32 b, g, r (N,) and int32 channel sums (N,)."""
    b = bgr[:, 0].astype(np.float32)
    g = bgr[:, 1].astype(np.float32)
    r = bgr[:, 2].astype(np.float32)
    s = bgr.astype(np.int32).sum(axis=1)
    return b, g, r, s


def _check_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{name}: expected (H, W, 3) uint8 BGR, got {img.shape} {img.dtype}")
    return img


def colour_errors(model: ColourModel, bgr: np.ndarray) -> np.ndarray:
    """Eq. 2 error of each pixel against each class.

    bgr : (N, 3) uint8, pixels in BGR order.
    Returns (N, K) float32, DN² (regardless of thresholds and intensity ranges).
    """
    px = np.asarray(bgr)
    if px.dtype != np.uint8 or px.ndim != 2 or px.shape[1] != 3:
        raise ValueError(f"bgr: expected (N, 3) uint8, got {px.shape} {px.dtype}")
    pred, _ = _sum_tables(model)
    return _errors_sum(pred, *_split_bgr(px)).T.copy()


def identify_exact(model: ColourModel, image: np.ndarray) -> np.ndarray:
    """Colour identification by eq. 2, pixel by pixel (METHOD.md §2.2).

    image : (H, W, 3) uint8 BGR.
    Returns (H, W) int8: the index into ``model.classes`` of the class with the smallest
    error among those whose threshold and intensity range the pixel passes, or -1.
    """
    img = _check_image(image)
    pred, thr = _sum_tables(model)
    flat = img.reshape(-1, 3)
    out = _classify(pred, thr, *_split_bgr(flat))
    return out.reshape(img.shape[:2])


# --------------------------------------------------------------------------- look-up table


@dataclass(frozen=True)
class ColourLUT:
    """Eq. 2 decisions precomputed for every BGR colour (METHOD.md §2.2).

    table : (2^(3·bits),) int8, class index or -1, indexed by
        ``(r >> q) << 2·bits | (g >> q) << bits | (b >> q)`` with q = 8 - bits.
    bits : bits kept per channel. 8 (the default) is the full 16.7 M-entry table and
        agrees exactly with :func:`identify_exact`; fewer bits give a smaller table whose
        cells take the decision of their centre colour (an approximation).
    classes : the model's class names.

    Measured (2 shared cores, numpy 2.4, 4 classes): the full table builds in 0.6-0.9 s
    and identifies a 320x240 frame in about 0.3 ms, 640x480 in 1-2 ms (the exact path:
    4 ms / 19 ms). A 6-bit table builds in 20 ms but identifies *slower* (0.6 / 3.4 ms: the
    shifts cost more than the cache misses they save) and disagrees with the exact path
    on about 0.05 % of shaded cloth pixels (near a threshold). So 8 bits is the default.
    """

    table: np.ndarray
    bits: int
    classes: tuple[str, ...]

    @classmethod
    def build(cls, model: ColourModel, *, bits: int = 8) -> ColourLUT:
        """Evaluate the eq. 2 decision for all colours (vectorised, one red level at a time)."""
        if not 1 <= bits <= 8:
            raise ValueError(f"bits: expected 1..8, got {bits}")
        pred, thr = _sum_tables(model)
        n = 1 << bits
        q = 8 - bits
        levels = (np.arange(n, dtype=np.int32) << q) + ((1 << q) >> 1)  # cell centres
        # The table is laid out r, g, b (slow to fast): one red level at a time is one
        # contiguous block over a (g, b) grid small enough to stay in cache.
        gg, bb = np.meshgrid(levels, levels, indexing="ij")
        g = gg.ravel().astype(np.float32)
        b = bb.ravel().astype(np.float32)
        gb = (gg + bb).ravel()
        r = np.empty(gb.shape, np.float32)
        table = np.empty(n**3, np.int8)
        for ri, rl in enumerate(levels):
            r.fill(rl)
            table[ri * n * n : (ri + 1) * n * n] = _classify(pred, thr, b, g, r, gb + rl)
        return cls(table, bits, model.classes)

    def identify(self, image: np.ndarray) -> np.ndarray:
        """image (H, W, 3) uint8 BGR → (H, W) int8 class index or -1 (see :func:`identify`)."""
        img = _check_image(image)
        return self.table[self._index(img)]

    def _index(self, img: np.ndarray) -> np.ndarray:
        if self.bits == 8 and np.little_endian:
            # BGRA as little-endian uint32 is b | g << 8 | r << 16 | a << 24: one cheap
            # OpenCV conversion, one view and one mask give the table index.
            bgra = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2BGRA)
            idx = bgra.view(np.uint32)[..., 0]
            np.bitwise_and(idx, 0xFFFFFF, out=idx)
            return idx
        q = 8 - self.bits
        c = img.astype(np.int32) >> q
        return (c[..., 2] << (2 * self.bits)) | (c[..., 1] << self.bits) | c[..., 0]


def build_lut(model: ColourModel, *, bits: int = 8) -> ColourLUT:
    """The look-up table of ``model`` (see :class:`ColourLUT`)."""
    return ColourLUT.build(model, bits=bits)


def identify(model: ColourModel | ColourLUT, image: np.ndarray) -> np.ndarray:
    """Colour identification (METHOD.md §2.2, eq. 2).

    model : a :class:`ColourLUT` (the fast path: one table look-up per pixel; build it once
        with :func:`build_lut`) or a :class:`ColourModel` (the exact per-pixel path,
        :func:`identify_exact`; slow, for tests and one-off images).
    image : (H, W, 3) uint8 BGR.
    Returns (H, W) int8, index into ``model.classes`` or -1 for unknown.
    """
    if isinstance(model, ColourLUT):
        return model.identify(image)
    if isinstance(model, ColourModel):
        return identify_exact(model, image)
    raise TypeError(f"model: expected ColourModel or ColourLUT, got {type(model).__name__}")


# --------------------------------------------------------------------------- learning


def _patch_pixels(patch: np.ndarray, where: str) -> np.ndarray:
    """Opaque pixels of one patch: (H, W, 4) or (H, W, 3) uint8 → (M, 3) uint8 BGR."""
    p = np.asarray(patch)
    if p.dtype != np.uint8 or p.ndim != 3 or p.shape[2] not in (3, 4):
        raise ValueError(f"{where}: expected (H, W, 4) uint8 BGRA, got {p.shape} {p.dtype}")
    if p.shape[2] == 3:
        return p.reshape(-1, 3)
    return p[p[..., 3] >= ALPHA_OPAQUE][:, :3]


def _class_pixels(
    patches: dict[str, list[np.ndarray]], classes: tuple[str, ...], dark_floor: float
) -> list[np.ndarray]:
    """Per class the (M, 3) uint8 BGR opaque training pixels at or above ``dark_floor``."""
    out = []
    for name in classes:
        parts = [_patch_pixels(p, f"patches[{name!r}][{j}]") for j, p in enumerate(patches[name])]
        px = np.concatenate(parts) if parts else np.empty((0, 3), np.uint8)
        px = px[px.astype(np.int32).sum(axis=1) >= 3 * dark_floor]
        if len(px) < MIN_PIXELS:
            raise ValueError(
                f"patches[{name!r}]: {len(px)} opaque pixels brighter than intensity {dark_floor:g}, "
                f"need at least {MIN_PIXELS}"
            )
        out.append(px)
    return out


def _in_range(model: ColourModel, k: int, bgr: np.ndarray) -> np.ndarray:
    i = bgr.astype(np.int32).sum(axis=1) / 3.0
    lo, hi = model.intensity_range[k]
    return (i >= lo) & (i <= hi)


def learn_colour_model(
    patches: dict[str, list[np.ndarray]],
    *,
    classes: tuple[str, ...] | None = None,
    dark_floor: float = DARK_FLOOR_INTENSITY,
) -> ColourModel:
    """Learn the eq. 1 colour models and eq. 2 thresholds from patches (METHOD.md §2.1).

    patches : class name → list of patches, each (H, W, 4) uint8 **BGRA** (alpha >=
        ALPHA_OPAQUE marks the class's pixels; (H, W, 3) BGR counts as all opaque).
    classes : class order of the model; default: the members of COLOR_CLASSES present,
        in that order, then any other names in the dict's order.
    dark_floor : intensity (DN) below which pixels are ignored in training and unknown
        at identification.

    Per class, on its training pixels brighter than ``dark_floor``:

    * coefficients: :func:`fit_eq1`;
    * intensity range: the 0.1 %..99.9 % intensity quantiles, widened by RANGE_WIDEN,
      clipped to [dark_floor, 255];
    * threshold on e (the rule, no hand tuning): start from THRESHOLD_MARGIN x the 99th
      percentile of the class's own training errors, at least THRESHOLD_FLOOR. Then make
      it consistent with the other classes: lower it to the FOREIGN_PASS_RATE quantile of
      the errors that the *other* classes' training pixels (in this class's intensity
      range) have against this class, so that a pixel of class A rarely passes class B's
      threshold — but never below the OWN_KEEP_RATE quantile of its own errors (where
      that is not possible the classes overlap, and :func:`separability_report` says so).
    """
    if classes is None:
        classes = tuple(c for c in COLOR_CLASSES if c in patches) + tuple(c for c in patches if c not in COLOR_CLASSES)
    classes = tuple(classes)
    missing = [c for c in classes if c not in patches]
    if missing:
        raise ValueError(f"patches: no entry for class(es) {missing}")
    if not classes:
        raise ValueError("patches: expected at least one class")
    pixels = _class_pixels(patches, classes, dark_floor)
    k = len(classes)
    coef = np.empty((k, 3, 2))
    rng = np.empty((k, 2))
    for c, px in enumerate(pixels):
        coef[c] = fit_eq1(px[:, ::-1])
        i = px.astype(np.float64).mean(axis=1)
        lo, hi = np.quantile(i, [0.001, 0.999])
        rng[c] = [max(dark_floor, lo * (1.0 - RANGE_WIDEN)), min(255.0, hi * (1.0 + RANGE_WIDEN))]
    # Provisional model (thresholds not yet known) to evaluate eq. 2 errors.
    model = ColourModel(classes, coef, np.zeros(k), rng)
    thr = np.empty(k)
    for c in range(k):
        own = colour_errors(model, pixels[c])[:, c].astype(np.float64)
        t = max(THRESHOLD_MARGIN * float(np.quantile(own, 0.99)), THRESHOLD_FLOOR)
        foreign = [px[_in_range(model, c, px)] for j, px in enumerate(pixels) if j != c]
        foreign = np.concatenate(foreign) if foreign else np.empty((0, 3), np.uint8)
        if len(foreign):
            cap = float(np.quantile(colour_errors(model, foreign)[:, c], FOREIGN_PASS_RATE))
            t = max(min(t, cap), float(np.quantile(own, OWN_KEEP_RATE)))
        thr[c] = t
    return ColourModel(classes, coef, thr, rng)


# --------------------------------------------------------------------------- report


def _curve_gap(model: ColourModel, a: int, b: int) -> tuple[float, float] | None:
    """Closest approach (distance DN, at intensity DN) of two eq. 1 curves over their
    common intensity range, or None when the ranges do not overlap."""
    lo = max(model.intensity_range[a, 0], model.intensity_range[b, 0])
    hi = min(model.intensity_range[a, 1], model.intensity_range[b, 1])
    if lo > hi:
        return None
    i = np.linspace(lo, hi, 256)
    m = model.model_rgb(i)
    d = np.linalg.norm(m[a] - m[b], axis=1)
    j = int(np.argmin(d))
    return float(d[j]), float(i[j])


def separability_report(model: ColourModel, patches: dict[str, list[np.ndarray]]) -> tuple[str, np.ndarray]:
    """How well the classes separate on their training pixels (METHOD.md §2 asks for
    clothes "as different from skin colour as possible"; this checks it).

    patches : as for :func:`learn_colour_model`, keyed by ``model.classes``.
    Returns the report text and confusion (K, K + 1) int64 pixel counts: rows the true
    class, columns the identified class then "unknown" (pixels above the dark floor).

    A line starting ``WARNING:`` is written for each pair of classes (a, b) when

    * more than CONFUSION_WARN (2 %) of a's pixels are identified as b, or of b's as a; or
    * their eq. 1 curves come closer than sqrt(T_a) + sqrt(T_b) at some intensity both
      accept — the colour balls the two thresholds accept touch there, so the decision
      between them rests on the smallest error alone and noise flips it;

    and for each class when fewer than RECALL_WARN (90 %) of its pixels are recognised.
    Pairs involving skin matter most (skin makes the head and hands blobs).
    """
    k = len(model.classes)
    missing = [c for c in model.classes if c not in patches]
    if missing:
        raise ValueError(f"patches: no entry for class(es) {missing}")
    floor = float(model.intensity_range[:, 0].min())
    pixels = _class_pixels(patches, model.classes, min(floor, DARK_FLOOR_INTENSITY))
    conf = np.zeros((k, k + 1), np.int64)
    for c, px in enumerate(pixels):
        ids = identify_exact(model, px[None])[0]
        conf[c] = np.bincount(np.where(ids < 0, k, ids).astype(np.int64), minlength=k + 1)
    lines = ["colour model separability (METHOD.md §2.1-2.2), training pixels"]
    head = "true \\ identified".ljust(18) + "".join(f"{c:>10}" for c in (*model.classes, "unknown"))
    lines.append(head)
    for c, name in enumerate(model.classes):
        lines.append(name.ljust(18) + "".join(f"{v:>10d}" for v in conf[c]))
    lines.append("")
    lines.append("class".ljust(18) + f"{'precision':>10}{'recall':>10}{'threshold':>11}  intensity")
    for c, name in enumerate(model.classes):
        tp = conf[c, c]
        called = conf[:, c].sum()
        prec = tp / called if called else float("nan")
        rec = tp / conf[c].sum()
        lo, hi = model.intensity_range[c]
        lines.append(f"{name.ljust(18)}{prec:>10.3f}{rec:>10.3f}{model.threshold[c]:>11.1f}  {lo:.0f}..{hi:.0f}")
    warnings = []
    frac = conf[:, :k] / conf.sum(axis=1, keepdims=True)
    for a in range(k):
        if frac[a, a] < RECALL_WARN:
            warnings.append(
                f"WARNING: only {100 * frac[a, a]:.1f}% of {model.classes[a]} pixels are recognised "
                f"(< {100 * RECALL_WARN:.0f}%)"
            )
    for a in range(k):
        for b in range(a + 1, k):
            na, nb = model.classes[a], model.classes[b]
            if frac[a, b] > CONFUSION_WARN or frac[b, a] > CONFUSION_WARN:
                warnings.append(
                    f"WARNING: {na} and {nb} are too close: {100 * frac[a, b]:.1f}% of {na} pixels "
                    f"identified as {nb}, {100 * frac[b, a]:.1f}% of {nb} as {na} (> {100 * CONFUSION_WARN:.0f}%)"
                )
            gap = _curve_gap(model, a, b)
            reach = math.sqrt(model.threshold[a]) + math.sqrt(model.threshold[b])
            if gap is not None and gap[0] < reach:
                warnings.append(
                    f"WARNING: {na} and {nb} model colours come within {gap[0]:.1f} DN of each other "
                    f"at intensity {gap[1]:.0f} (their thresholds reach {reach:.1f} DN)"
                )
    lines.append("")
    lines.extend(warnings or ["no warnings: the classes separate"])
    return "\n".join(lines) + "\n", conf


# --------------------------------------------------------------------------- files

_FORMAT = "blobmocap colour model"
_VERSION = 1


def save_colour_model(model: ColourModel, path: str | Path, *, inputs_sha256: str | None = None) -> None:
    """Write ``model`` as TOML (``colors.toml`` of a session folder).

    Layout: ``[meta]`` (equation, format, version, class order, and ``inputs_sha256``,
    the :func:`colour_inputs_sha256` of what it was learnt from, when given) and one
    ``[classes.<name>]`` table per class with ``r = [R1, R2]``, ``g``, ``b``,
    ``threshold`` (DN²) and ``intensity_range = [lo, hi]`` (DN). Floats round-trip exactly.
    """
    doc: dict = {
        "meta": {
            "equation": "METHOD.md eq. 1",
            "model": "r(i) = R1 i^2 + R2 i (same for g, b), i = (r + g + b) / 3, DN 0..255",
            "identification": "METHOD.md eq. 2: e = (r - r(i))^2 + (g - g(i))^2 + (b - b(i))^2 <= threshold",
            "format": _FORMAT,
            "version": _VERSION,
            "classes": list(model.classes),
        },
        "classes": {},
    }
    if inputs_sha256 is not None:
        # what it was learnt from: a run that finds other inputs relearns (io/inputs.py)
        doc["meta"]["inputs"] = "colors/<class>/*.png and session.toml [colors_rgb]"
        doc["meta"]["inputs_sha256"] = inputs_sha256
    for k, name in enumerate(model.classes):
        doc["classes"][name] = {
            "r": [float(v) for v in model.coef[k, 0]],
            "g": [float(v) for v in model.coef[k, 1]],
            "b": [float(v) for v in model.coef[k, 2]],
            "threshold": float(model.threshold[k]),
            "intensity_range": [float(v) for v in model.intensity_range[k]],
        }
    with open(path, "wb") as f:
        tomli_w.dump(doc, f)


def _pair(table: dict, key: str, path: Path, where: str) -> list[float]:
    v = table.get(key)
    numbers = isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    if not (numbers and len(v) == 2):
        raise InputError(path, f"{where}.{key} must be a list of two numbers, got {v!r}")
    return [float(x) for x in v]


def load_colour_model(path: str | Path) -> ColourModel:
    """Read a colour model written by :func:`save_colour_model`.

    Raises InputError(path, problem) for a missing, non-TOML or malformed file.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(path, "colour model file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    meta = doc.get("meta")
    if not isinstance(meta, dict) or meta.get("equation") != "METHOD.md eq. 1":
        raise InputError(path, 'not a colour model: [meta] equation = "METHOD.md eq. 1" missing')
    table = doc.get("classes")
    if not isinstance(table, dict) or not table:
        raise InputError(path, "no [classes.<name>] tables")
    order = meta.get("classes", list(table))
    if not (isinstance(order, list) and all(isinstance(c, str) for c in order)) or sorted(order) != sorted(table):
        raise InputError(path, f"meta.classes {order!r} does not match the [classes.*] tables {list(table)}")
    coef, thr, rng = [], [], []
    for name in order:
        t = table[name]
        where = f"classes.{name}"
        if not isinstance(t, dict):
            raise InputError(path, f"{where} must be a table")
        coef.append([_pair(t, ch, path, where) for ch in "rgb"])
        th = t.get("threshold")
        if not isinstance(th, (int, float)) or isinstance(th, bool) or not th >= 0:
            raise InputError(path, f"{where}.threshold must be a number >= 0, got {th!r}")
        thr.append(float(th))
        rng.append(_pair(t, "intensity_range", path, where))
    try:
        return ColourModel(tuple(order), np.array(coef), np.array(thr), np.array(rng))
    except ValueError as exc:
        raise InputError(path, str(exc)) from None


def stored_inputs_sha256(path: str | Path) -> str | None:
    """The ``[meta] inputs_sha256`` of a colors.toml, or None (a model written before the
    hash was recorded, or by hand). The file must be readable TOML (load it first)."""
    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return None
    meta = doc.get("meta")
    value = meta.get("inputs_sha256") if isinstance(meta, dict) else None
    return value if isinstance(value, str) else None


def colour_inputs_sha256(colors_dir: str | Path, colors_rgb: dict | None = None,
                         classes: tuple[str, ...] = COLOR_CLASSES) -> str | None:
    """SHA-256 (hex) of what a colour model is learnt from: every ``colors/<class>/*.png``
    (class, file name and bytes, in :func:`load_patches`'s order) and session.toml's
    ``[colors_rgb]`` entries (the clothing the patches are meant to show; the issue counts
    a change there as a stale model too). None when ``colors_dir`` is not a folder: a
    model without patches (written by hand) cannot be relearnt and has no inputs to hash.
    """
    root = Path(colors_dir)
    if not root.is_dir():
        return None
    import hashlib  # noqa: PLC0415

    h = hashlib.sha256(b"blobmocap colour inputs v1\0")
    for name in classes:
        d = root / name
        for f in sorted(d.glob("*.png")) if d.is_dir() else []:
            try:
                data = f.read_bytes()
            except OSError as exc:
                raise InputError(f, f"cannot read ({exc.strerror})") from None
            h.update(f"{name}/{f.name}\0{len(data)}\0".encode())
            h.update(data)
    for name in sorted(colors_rgb or {}):
        h.update(f"rgb:{name}={','.join(str(int(v)) for v in colors_rgb[name])}\0".encode())
    return h.hexdigest()


def _read_patch(path: Path) -> np.ndarray:
    """One patch PNG → (H, W, 4) uint8 BGRA (images without alpha are all opaque)."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(path, "cannot read the image")
    if img.dtype != np.uint8:
        raise InputError(path, f"expected an 8-bit image, got {img.dtype}")
    if img.ndim == 2 or img.shape[2] not in (3, 4):
        raise InputError(path, "expected a colour image (BGR or BGRA), got a grey one")
    if img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    return img


def load_patches(colors_dir: str | Path, classes: tuple[str, ...] = COLOR_CLASSES) -> dict[str, list[np.ndarray]]:
    """Read the colour patches of a session folder: ``colors/<class>/*.png``.

    Returns class name → list of (H, W, 4) uint8 BGRA patches (sorted by file name).
    Raises InputError naming the folder or file when ``colors_dir`` or a class folder is
    missing, a class has no PNG or no opaque pixel (alpha >= ALPHA_OPAQUE) in any patch,
    or an image is unreadable.
    """
    root = Path(colors_dir)
    if not root.is_dir():
        raise InputError(root, "colour patch folder not found (expected colors/<class>/*.png)")
    out: dict[str, list[np.ndarray]] = {}
    for name in classes:
        d = root / name
        if not d.is_dir():
            raise InputError(d, f"no patch folder for colour class {name!r}")
        files = sorted(d.glob("*.png"))
        if not files:
            raise InputError(d, f"no *.png patches for colour class {name!r}")
        imgs = [_read_patch(f) for f in files]
        if not any(np.any(im[..., 3] >= ALPHA_OPAQUE) for im in imgs):
            raise InputError(d, f"all patches of {name!r} are empty (alpha 0 everywhere)")
        out[name] = imgs
    return out
