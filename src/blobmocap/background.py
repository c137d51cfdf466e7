"""Background subtraction against a learnt background image (METHOD.md §2 "a background
image per camera, the background-subtraction threshold"; §3 step 1).

Per camera a :class:`BackgroundModel` holds the mean empty-room image, a per-pixel noise
scale and one threshold in units of that scale. A pixel is foreground when its colour
is farther from the background than the threshold and it is not a shadow; a small
opening removes speckle; :func:`bounding_rect` gives the rectangle that step 2 of §3
searches.

Our choices **[our choice]**, each documented where it is made: the noise model (one
image: robust MAD of a high-pass residual; several: per-pixel spread floored by the
global level), the threshold from a target false-positive rate (no per-session tuning),
shadow suppression (a Horprasert-style brightness/chromaticity test), and the rectangle
(the largest region plus the regions near it).

Images are ``(H, W, 3) uint8`` BGR (conventions.py); colour distances are Euclidean in
BGR, DN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from blobmocap.errors import InputError
from blobmocap.types import ImageSize

#: Target false-positive rate per pixel (before the opening) on empty-room frames.
FP_RATE: float = 1e-4
#: With one background image there is no second frame to measure the noise's tails on;
#: the Gaussian (chi-square, 3 dof) threshold is multiplied by this (on k²).
TAIL_MARGIN: float = 1.5
#: The global noise estimate never goes below this (DN): quantisation and the noise
#: that a high-pass residual misses (demosaicing and compression correlate neighbours).
SIGMA_FLOOR: float = 1.0
#: One background image: camera jitter of this many pixels adds |gradient| x jitter to a
#: pixel's noise, so strong edges of the room do not flicker into the foreground.
JITTER_PX: float = 0.1
#: Shadow: a pixel whose brightness relative to the background (alpha, the projection of
#: its colour onto the background colour) lies in this range ...
SHADOW_RATIO: tuple[float, float] = (0.4, 0.95)
#: ... and whose colour is within this fraction of the dimmed background's length of the
#: dimmed background colour (about 3 degrees of hue), combined in quadrature with ...
SHADOW_CHROMA_TOL: float = 0.05
#: ... the noise allowance of that test, in sigmas: a true shadow pixel's distance to
#: alpha·B is noise in 2 dimensions (99 % within 3.03 sigma). Tighter than the k of the
#: change test, so unsaturated colours before a grey wall (skin) are not taken as shadow;
#: the few shadow pixels it misses are speckle that the opening removes.
SHADOW_NOISE_K: float = 3.0
#: Side (px) of the square structuring element of the opening that drops speckle.
OPEN_PX: int = 3
#: :func:`bounding_rect`: regions whose box is within this fraction of (H + W) / 2 of
#: the body's box are part of it.
GAP_FRAC: float = 0.1
#: Leave-one-out folds used to measure the false-positive tail with several images.
MAX_FOLDS: int = 8
#: Slack (DN) of foreground_mask's integer pre-test, which must never reject a pixel
#: that the float test accepts: it covers float32 rounding of |I - B|² (about 0.01 DN²
#: near the threshold, i.e. < 0.002 DN on one channel).
_PRE_EPS: float = 0.01


def _chi2_3_isf(p: float) -> float:
    """The x at which the chi-square distribution with 3 degrees of freedom has survival
    probability p (bisection on sf(x) = erfc(sqrt(x/2)) + sqrt(2x/pi) exp(-x/2))."""
    lo, hi = 0.0, 400.0
    for _ in range(100):
        x = 0.5 * (lo + hi)
        sf = math.erfc(math.sqrt(x / 2)) + math.sqrt(2 * x / math.pi) * math.exp(-x / 2)
        lo, hi = (x, hi) if sf > p else (lo, x)
    return 0.5 * (lo + hi)


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """The empty room seen by one camera.

    mean : (H, W, 3) float32 BGR, DN, the background colour.
    sigma : (H, W) float32 DN, the standard deviation per channel of (new empty-room
        frame − mean) at each pixel (so |frame − mean|² / sigma² is chi-square with 3
        degrees of freedom under Gaussian noise).
    k : float, the threshold in units of sigma: foreground when |frame − mean| > k·sigma.
    n_images : how many images it was learnt from.
    """

    mean: np.ndarray
    sigma: np.ndarray
    k: float
    n_images: int = 1
    # Precomputed for foreground_mask (not part of the model's identity).
    _thr2: np.ndarray = field(init=False, repr=False)
    _mean2: np.ndarray = field(init=False, repr=False)
    _pre_ok: bool = field(init=False, repr=False)
    _mean_u8: np.ndarray = field(init=False, repr=False)
    _pre_thr: np.ndarray = field(init=False, repr=False)
    _pixels: np.ndarray = field(init=False, repr=False)
    _index: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mean = np.ascontiguousarray(self.mean, dtype=np.float32)
        sigma = np.ascontiguousarray(self.sigma, dtype=np.float32)
        if mean.ndim != 3 or mean.shape[2] != 3:
            raise ValueError(f"mean: expected (H, W, 3), got {mean.shape}")
        if sigma.shape != mean.shape[:2]:
            raise ValueError(f"sigma: expected {mean.shape[:2]}, got {sigma.shape}")
        if not (np.all(sigma > 0) and math.isfinite(self.k) and self.k > 0):
            raise ValueError("sigma and k must be positive and finite")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "sigma", sigma)
        thr2 = (np.float32(self.k) * sigma) ** 2
        object.__setattr__(self, "_thr2", thr2)
        object.__setattr__(self, "_mean2", np.maximum(np.einsum("hwc,hwc->hw", mean, mean), 1.0))
        # The integer pre-test of foreground_mask (see _PRE_EPS): a pixel can only be
        # changed (|I - B|² > thr²) when some channel differs from B by more than
        # thr / sqrt(3), so by more than thr / sqrt(3) - 0.5 from round(B). Stored BGRA as
        # (H, W * 4) single-channel planes for cv2.absdiff / cv2.compare; the alpha
        # threshold 255 never passes.
        h, w = sigma.shape
        pre = np.floor(np.sqrt(thr2 / 3.0) - 0.5 - _PRE_EPS)
        bgra = np.full((h, w, 4), 255, np.uint8)
        bgra[..., :3] = np.clip(np.rint(mean), 0, 255)
        thr4 = np.full((h, w, 4), 255, np.uint8)
        thr4[..., :3] = np.clip(pre, 0, 254)[..., None]
        object.__setattr__(self, "_pre_ok", bool(np.all(pre >= 0)))
        object.__setattr__(self, "_mean_u8", bgra.reshape(h, w * 4))
        object.__setattr__(self, "_pre_thr", thr4.reshape(h, w * 4))
        pixels = np.zeros((h * w, 8), np.float32)
        pixels[:, :3] = mean.reshape(-1, 3)
        pixels[:, 4] = self._mean2.ravel()
        pixels[:, 5] = thr2.ravel()
        pixels[:, 6] = sigma.ravel()
        pixels[:, 7] = ((SHADOW_NOISE_K * sigma) ** 2).ravel()
        object.__setattr__(self, "_pixels", pixels)
        object.__setattr__(self, "_index", np.arange(h * w).reshape(h, w))

    @property
    def size(self) -> ImageSize:
        return ImageSize(*self.mean.shape[:2])


def _check_images(images: list[np.ndarray]) -> list[np.ndarray]:
    if len(images) == 0:
        raise ValueError("images: expected at least one background image")
    out = []
    for j, im in enumerate(images):
        a = np.asarray(im)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"images[{j}]: expected (H, W, 3) uint8 BGR, got {a.shape} {a.dtype}")
        if a.shape != np.shape(images[0]):
            raise ValueError(f"images[{j}]: expected {np.shape(images[0])} like images[0], got {a.shape}")
        out.append(a)
    return out


def _mad_sigma(x: np.ndarray) -> float:
    """Robust standard deviation: 1.4826 x the median absolute deviation."""
    x = x.ravel()
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


# The 8-neighbour high-pass x - mean(neighbours): for white noise of std s its std is
# s * sqrt(1 + 1/8), so the noise is recovered exactly from a texture-free region.
_HIGH_PASS = np.full((3, 3), -1.0 / 8.0, np.float32)
_HIGH_PASS[1, 1] = 1.0
_HIGH_PASS_GAIN = math.sqrt(1.0 + 1.0 / 8.0)


def _fit(stack: np.ndarray, jitter_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean (H, W, 3) float32 and sigma (H, W) float32 of (N, H, W, 3) float32 images."""
    n = stack.shape[0]
    mean = stack.mean(axis=0)
    if n == 1:
        # One image: the noise from the image itself, robustly (edges and texture are a
        # minority of pixels and MAD ignores them), plus a jitter term at edges.
        hp = cv2.filter2D(mean, -1, _HIGH_PASS, borderType=cv2.BORDER_REFLECT)
        s_glob = max(_mad_sigma(hp) / _HIGH_PASS_GAIN, SIGMA_FLOOR)
        grey = mean.mean(axis=2)
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        var = s_glob**2 + (jitter_px**2) * (gx * gx + gy * gy)
    else:
        dev = stack - mean
        # Per-pixel variance pooled over channels and a 3x3 neighbourhood (unbiased; 27 (N-1)
        # degrees of freedom, so a few images give a steady estimate), floored by the
        # global level.
        var_pix = np.einsum("nhwc,nhwc->hw", dev, dev) / (3.0 * (n - 1))
        var_pix = cv2.blur(var_pix, (3, 3), borderType=cv2.BORDER_REFLECT)
        s_glob = max(_mad_sigma(dev * math.sqrt(n / (n - 1))), SIGMA_FLOOR)
        var = np.maximum(var_pix, s_glob**2)
    # A new frame differs from the *mean* by its own noise plus the mean's (var / n).
    sigma = np.sqrt(var * (1.0 + 1.0 / n)).astype(np.float32)
    return mean.astype(np.float32), sigma


def learn_background(
    images: list[np.ndarray],
    *,
    fp_rate: float = FP_RATE,
    jitter_px: float = JITTER_PX,
) -> BackgroundModel:
    """Learn one camera's background model from one or several empty-room images.

    images : list of N >= 1 arrays (H, W, 3) uint8 BGR, all the same size.
    fp_rate : target false-positive rate per pixel before the opening.
    jitter_px : one image only: assumed camera jitter (px), see JITTER_PX.

    Noise (sigma): one image — the robust (MAD) standard deviation of an 8-neighbour
    high-pass residual of the image, corrected for the filter's gain, plus jitter x
    |gradient| at edges; several — the per-pixel spread over the images, floored by the
    global (MAD) level; either way at least SIGMA_FLOOR, and inflated by (1 + 1/N) for
    the mean's own noise.

    Threshold (k): the chi-square (3 dof) quantile at 1 - fp_rate, i.e. Gaussian noise
    would give that false-positive rate. One image: times TAIL_MARGIN (real noise has
    heavier tails and there is no second frame to measure them on). Several images:
    leave-one-out — a model from the other images is applied to each held-out image and
    k² is raised to the empirical (1 - fp_rate) quantile where the tails are heavier.
    """
    imgs = _check_images(images)
    if not 0 < fp_rate < 0.5:
        raise ValueError(f"fp_rate: expected in (0, 0.5), got {fp_rate}")
    stack = np.stack(imgs).astype(np.float32)
    n = stack.shape[0]
    mean, sigma = _fit(stack, jitter_px)
    k2 = _chi2_3_isf(fp_rate)
    if n == 1:
        k2 *= TAIL_MARGIN
    else:
        scores = []
        for j in range(min(n, MAX_FOLDS)):
            m_j, s_j = _fit(np.delete(stack, j, axis=0), jitter_px)
            d = stack[j] - m_j
            scores.append((np.einsum("hwc,hwc->hw", d, d) / (s_j * s_j)).ravel())
        k2 = max(k2, float(np.quantile(np.concatenate(scores), 1.0 - fp_rate)))
    return BackgroundModel(mean, sigma, math.sqrt(k2), n)


_ONES3 = np.ones((1, 3), np.float32)
_RGB0 = np.array([1, 1, 1, 0], np.float32)  # sums the colour channels of BGRA rows


def _window(model: BackgroundModel, window) -> tuple[int, int, int, int]:
    h, w = model.sigma.shape
    if window is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = (int(v) for v in window)
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"window: expected (x0, y0, x1, y1) inside the model's {w}x{h} px, got {tuple(window)}")
    return x0, y0, x1, y1


def foreground_mask(
    model: BackgroundModel,
    image: np.ndarray,
    *,
    window: tuple[int, int, int, int] | None = None,
    shadow_ratio: tuple[float, float] = SHADOW_RATIO,
    shadow_chroma_tol: float = SHADOW_CHROMA_TOL,
    open_px: int = OPEN_PX,
    not_shadow: np.ndarray | None = None,
) -> np.ndarray:
    """Foreground pixels of one frame (METHOD.md §3 step 1).

    image : (H, W, 3) uint8 BGR, the model's size; or, with ``window``, the
        (y1 - y0, x1 - x0, 3) part ``frame[y0:y1, x0:x1]`` of such a frame.
    window : optional (x0, y0, x1, y1) px of the model's grid (x1, y1 exclusive): test only
        that rectangle. The result is the full-frame mask's part there, except within
        ``open_px`` of a window edge that is not an image edge (the opening treats the
        outside like the image's outside).
    shadow_ratio, shadow_chroma_tol : the shadow test (SHADOW_RATIO, SHADOW_CHROMA_TOL);
        ``shadow_ratio=None`` turns shadow suppression off.
    open_px : side of the opening's square element, px (0 or 1: no opening).
    not_shadow : optional (H, W) bool (the window's shape with ``window``): pixels the
        shadow test must not drop (Track2D: the upper body's colours where no shadow of
        the subject can fall, see ``stages/track2d.py``). Those it would have dropped are
        opened by themselves (``open_px``) before they join the foreground.
    Returns (H, W) bool (the window's shape with ``window``).

    A pixel I with background colour B is *changed* when |I − B|² > (k·sigma)². It is a
    *shadow*, not foreground, when it is a dimmed copy of the background: its brightness
    alpha = I·B / |B|² lies in ``shadow_ratio`` and its distance to alpha·B (the
    chromaticity distortion, sqrt(|I|² − (I·B)² / |B|²)) is at most
    sqrt((SHADOW_NOISE_K sigma)² + (shadow_chroma_tol alpha|B|)²). Darker than 0.4 is not a soft shadow but likely
    dark cloth. A colour close to a dimmed background (unsaturated skin before a grey
    wall) can still be lost to this test — the price of dropping the subject's shadows
    (Track2D keeps such pixels of the upper body's colours where no shadow of the subject
    can fall, through ``not_shadow``);
    the studio's grey floor and off-white walls keep skin at about 0.14-0.25 relative
    chromaticity distortion, well outside the tolerance.

    Speed: an integer pre-test (|I - round(B)| per channel against a per-pixel bound, on
    uint8 planes) passes every pixel that can be changed and only a few percent of the
    background; the float tests run on those pixels only. The decisions are the float
    tests', so the pre-test changes the speed, not the mask.
    """
    wx0, wy0, wx1, wy1 = _window(model, window)
    h, w = wy1 - wy0, wx1 - wx0
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.shape != (h, w, 3):
        raise ValueError(f"image: expected {(h, w, 3)} uint8 BGR, got {img.shape} {img.dtype}")
    if not_shadow is not None and np.shape(not_shadow) != (h, w):
        raise ValueError(f"not_shadow: expected {(h, w)} bool, got {np.shape(not_shadow)}")
    mask = np.zeros((h, w), np.uint8)
    rescued = None
    if model._pre_ok:
        # Candidates: some channel of |I - round(B)| above its bound (BGRA planes: one
        # uint32 per pixel is non-zero when any channel passed).
        bgra = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2BGRA).reshape(h, w * 4)
        over = cv2.compare(
            cv2.absdiff(bgra, model._mean_u8[wy0:wy1, 4 * wx0 : 4 * wx1]),
            model._pre_thr[wy0:wy1, 4 * wx0 : 4 * wx1],
            cv2.CMP_GT,
        )
        cand = cv2.compare(over.view(np.int32), 0, cv2.CMP_NE)  # (h, w) uint8 0 / 255
        local = np.flatnonzero(cand.view(bool))  # index into the window's pixels
        if local.size == 0:
            return mask.view(bool)
        flat = local if (h, w) == model.sigma.shape else np.take(model._index[wy0:wy1, wx0:wx1], local)
        # Gathers of whole rows (one uint32 per BGRA pixel, one 32-byte row of the model)
        # and no boolean selections: on this data those cost more than the arithmetic.
        c = np.take(bgra.view(np.uint32).ravel(), local).view(np.uint8).reshape(-1, 4).astype(np.float32)
        px = np.take(model._pixels, flat, axis=0)  # (N, 8): b g r 0 |B|² thr² sigma (3 sigma)²
        fb, fg, fr = c[:, 0], c[:, 1], c[:, 2]
        ii = fb * fb + fg * fg + fr * fr
        ib = fb * px[:, 0] + fg * px[:, 1] + fr * px[:, 2]
        bb = px[:, 4]
        d2 = (ii - np.float32(2.0) * ib) + bb  # |I - B|², as the full-frame formula
        keep = d2 > px[:, 5]
        if shadow_ratio is not None:
            shade = _is_shadow(ii, ib, bb, px[:, 7], shadow_ratio, shadow_chroma_tol)
            if not_shadow is not None:
                rescued = local[keep & shade & np.take(np.asarray(not_shadow, dtype=bool).ravel(), local)]
            keep &= ~shade
        mask.ravel()[local] = keep.view(np.uint8)
    else:
        # Bounds below zero (a threshold under ~0.9 DN): the float test on every pixel.
        f = img.astype(np.float32)
        mean = np.ascontiguousarray(model.mean[wy0:wy1, wx0:wx1])
        ii = cv2.transform(cv2.multiply(f, f), _ONES3)
        ib = cv2.transform(cv2.multiply(f, mean), _ONES3)
        bb = np.ascontiguousarray(model._mean2[wy0:wy1, wx0:wx1])
        d2 = cv2.add(cv2.scaleAdd(ib, -2.0, ii), bb)  # |I - B|²
        sel = np.flatnonzero(d2 > model._thr2[wy0:wy1, wx0:wx1])
        keep = np.ones(sel.size, bool)
        if shadow_ratio is not None and sel.size:
            noise2 = np.take(model._pixels[:, 7], np.take(model._index[wy0:wy1, wx0:wx1], sel))
            shade = _is_shadow(ii.ravel()[sel], ib.ravel()[sel], bb.ravel()[sel], noise2, shadow_ratio, shadow_chroma_tol)
            if not_shadow is not None:
                rescued = sel[shade & np.take(np.asarray(not_shadow, dtype=bool).ravel(), sel)]
            keep = ~shade
        mask.ravel()[sel] = keep.view(np.uint8)
    if rescued is not None and rescued.size:
        # the shadow-like pixels ``not_shadow`` keeps, opened by themselves: a body part
        # before a floor that dims to its colour is a region, a silhouette's mixed rim is
        # a line a pixel or two wide
        kept = np.zeros((h, w), np.uint8)
        kept.ravel()[rescued] = 1
        if open_px > 1:
            kept = cv2.morphologyEx(kept, cv2.MORPH_OPEN, _open_kernel(open_px))
        mask |= kept
    if open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _open_kernel(open_px))
    return mask.view(bool)


def _is_shadow(ii, ib, bb, noise2, shadow_ratio, shadow_chroma_tol) -> np.ndarray:
    """The shadow test of :func:`foreground_mask`: |I|², I·B, |B|² and (SHADOW_NOISE_K
    sigma)² per pixel, (N,) float32 each. Returns (N,) bool."""
    alpha = ib / bb
    cd2 = ii - ib * alpha  # |I - alpha B|², the chromaticity distortion
    tol2 = noise2 + (shadow_chroma_tol * shadow_chroma_tol) * (alpha * alpha) * bb
    return (alpha >= shadow_ratio[0]) & (alpha <= shadow_ratio[1]) & (cd2 <= tol2)


_KERNELS: dict[int, np.ndarray] = {}


def _open_kernel(n: int) -> np.ndarray:
    k = _KERNELS.get(n)
    if k is None:
        k = _KERNELS[n] = np.ones((n, n), np.uint8)
    return k


def bounding_rect(
    mask: np.ndarray, *, gap_frac: float = GAP_FRAC, gap_px: float | None = None
) -> tuple[int, int, int, int] | None:
    """The foreground's bounding rectangle (METHOD.md §3 step 1).

    mask : (H, W) bool, e.g. from :func:`foreground_mask`.
    gap_px : px, overrides ``gap_frac`` x (H + W) / 2 (for a mask of a window of a
        frame, whose gap is the frame's).
    Returns (x0, y0, x1, y1) int px, columns x0..x1-1 and rows y0..y1-1 (x1, y1
    exclusive, so ``image[y0:y1, x0:x1]`` is the rectangle), or None when there is no
    foreground.

    The body is the largest 8-connected region plus every region whose box comes within
    ``gap_frac`` x (H + W) / 2 of the body's box (repeated until nothing is added): hands
    and feet come apart from the torso where a forearm is thin or a shin is in shadow,
    while a stray region far away (a moved chair, a flicker) stays out.
    """
    m = np.asarray(mask)
    if m.ndim != 2 or m.dtype != bool:
        raise ValueError(f"mask: expected (H, W) bool, got {m.shape} {m.dtype}")
    # Labelling with statistics costs about 6 ns a pixel: label only the box of the
    # foreground pixels (same regions, shifted), with Grana's block-based algorithm (the
    # same regions and statistics as the default, measured 3x faster on one thread).
    u8 = m.view(np.uint8)
    ox, oy, bw, bh = cv2.boundingRect(u8)
    if bw == 0:
        return None
    n, _, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(u8[oy : oy + bh, ox : ox + bw], 8, cv2.CV_32S, cv2.CCL_GRANA)
    st = stats[1:]
    if len(st) == 1:
        return ox, oy, ox + bw, oy + bh
    boxes = np.stack([st[:, 0] + ox, st[:, 1] + oy, st[:, 0] + st[:, 2] + ox, st[:, 1] + st[:, 3] + oy], axis=1)
    gap = gap_frac * (m.shape[0] + m.shape[1]) / 2.0 if gap_px is None else float(gap_px)
    inside = np.zeros(len(st), bool)
    inside[int(np.argmax(st[:, cv2.CC_STAT_AREA]))] = True
    while True:
        x0, y0 = boxes[inside, 0].min(), boxes[inside, 1].min()
        x1, y1 = boxes[inside, 2].max(), boxes[inside, 3].max()
        dx = np.maximum(0, np.maximum(x0 - boxes[:, 2], boxes[:, 0] - x1))
        dy = np.maximum(0, np.maximum(y0 - boxes[:, 3], boxes[:, 1] - y1))
        near = ~inside & (np.hypot(dx, dy) <= gap)
        if not near.any():
            return int(x0), int(y0), int(x1), int(y1)
        inside |= near


def _read_bgr(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(path, "cannot read the image")
    return img


def load_backgrounds(
    background_dir: str | Path,
    camera_names: list[str] | tuple[str, ...],
    *,
    size: ImageSize | None = None,
    fp_rate: float = FP_RATE,
) -> dict[str, BackgroundModel]:
    """Learn the background model of every camera from a session's ``background/`` folder.

    Reads ``background/<cam>.png`` or, when that does not exist, ``background/<cam>/*.png``
    (several empty-room frames). ``size``: resize the images (INTER_AREA) to the size the
    tracker works at before learning, so the noise is measured at that resolution.
    Returns camera name → BackgroundModel. Raises InputError naming the missing folder or
    file, an unreadable image, or images of different sizes.
    """
    root = Path(background_dir)
    if not root.is_dir():
        raise InputError(root, "background folder not found (expected background/<cam>.png)")
    out = {}
    for cam in camera_names:
        file = root / f"{cam}.png"
        folder = root / cam
        if file.is_file():
            files = [file]
        elif folder.is_dir() and any(folder.glob("*.png")):
            files = sorted(folder.glob("*.png"))
        else:
            raise InputError(file, f"background image of camera {cam!r} not found (nor {folder}/*.png)")
        imgs = []
        for f in files:
            img = _read_bgr(f)
            if imgs and img.shape != imgs[0].shape:
                raise InputError(f, f"size {img.shape[1]}x{img.shape[0]} differs from {files[0].name}'s "
                                    f"{imgs[0].shape[1]}x{imgs[0].shape[0]}")
            imgs.append(img)
        if size is not None and imgs[0].shape[:2] != tuple(size):
            imgs = [cv2.resize(im, (size.width, size.height), interpolation=cv2.INTER_AREA) for im in imgs]
        out[cam] = learn_background(imgs, fp_rate=fp_rate)
    return out
