"""Numba kernels of the 2DPM (stages/track2d.py, METHOD.md §3 steps 1-3): the per-pixel
work of one view in a few compiled passes instead of a chain of numpy / OpenCV calls.

Each kernel reproduces, bit for bit, what the numpy path of Track2D computes with
OpenCV and numpy (``Track2DConfig(kernel="numpy")``; tests/stages/test_track2d.py
compares the two):

- the 2x2 area resize is OpenCV's INTER_AREA for an integer factor of 2 on uint8:
  ``(a + b + c + d + 2) >> 2`` per channel;
- the background test is background.foreground_mask's integer pre-test and float32
  tests, in the same float32 operations in the same order (numba does not contract
  ``a * b + c`` into a fused multiply-add without ``fastmath``), and its opening
  (cv2.morphologyEx MORPH_OPEN with a square element: erosion with the outside
  counted as foreground, then dilation with the outside counted as background);
- connected components (8-connectivity) carry OpenCV's labels: CCL_GRANA numbers the
  regions in the order of the first 2x2 block (of the labelled image, in raster order of
  blocks) that holds a pixel of theirs, and so do these; their statistics are OpenCV's
  (box, area, centroid = sum / area);
- means over a mask are cv2.mean's: sum x (1 / n).

The kernels are compiled on first use and cached next to this file (``cache=True``);
where that folder (and numba's user-wide cache) is not writable they are compiled
without a cache, once per process. ``warm_up`` compiles them on a tiny input.
"""

from __future__ import annotations

import warnings

import numba
import numpy as np


def _jit(func):
    """``numba.njit(cache=True, nogil=True)``, or without the cache where no cache folder
    is writable (numba raises RuntimeError at decoration then; a failed cache write later
    is a NumbaWarning, silenced here: the kernel still works, compiled per process)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", numba.NumbaWarning)
            return numba.njit(cache=True, nogil=True)(func)
    except RuntimeError:
        return numba.njit(cache=False, nogil=True)(func)


# -- §3 step 1: resize, background test, opening, colour classes, rectangle ------------
#
# Foreground masks are kept as runs: per row, the maximal spans [start, end) of
# foreground pixels, in CSR form (starts, ends: (N,) int32; row_ptr: (h + 1,) int64,
# row y's runs are row_ptr[y]..row_ptr[y + 1]). The body is a few runs a row, so the
# opening and the labelling cost per run, not per pixel.


@_jit
def find_body(image, factor, wx0, wy0, wx1, wy1, model, pixels, model_w, use_pre, shadow,
              lo, hi, tol2, open_px, gap, table, bits, remap, use_remap):
    """§3 step 1 in one window: foreground, its bounding rectangle, colour classes.

    image : (H·f, W·f·3) uint8, the BGR frame with a row's pixels side by side: the
        full-resolution frame (factor f = 2: each internal pixel is the 2x2 area mean) or
        the internal-resolution one (f = 1).
    wx0, wy0, wx1, wy1 : the window, internal px (x1, y1 exclusive).
    model : (H, 4 W) uint8, ``model_bytes``: per pixel of the background model B, G, R of
        its rounded mean and the integer pre-test's bound; the pre-test is valid when
        use_pre (the model's _pre_ok). pixels : the model's _pixels, row y·model_w + x.
    shadow : shadow suppression on; lo, hi : float32 shadow_ratio; tol2 : float32
        shadow_chroma_tol². open_px : side of the opening's square element (<= 1: none).
    gap : px, background.bounding_rect's grouping distance.
    table : ``lut_table``'s table, bits the ColourLUT's bits; remap : (K + 1,) int8 LUT
        class → COLOR_CLASSES class (index cls + 1), applied when use_remap.

    Returns (cls, rect, runs): cls (h, w) int8 the class of each foreground pixel of the
    window, -1 elsewhere; rect (x0, y0, x1, y1) window px, bounding_rect's (x1 == 0: no
    foreground); runs (starts, ends, row_ptr), the foreground mask
    (foreground_mask(..., window=...)'s).

    Speed: the dense steps are loops over contiguous row slices indexed by the loop
    variable (plus constants), which LLVM vectorises (an index like ``x0 + k`` gets
    numba's negative-index check and stays scalar). The resize works on a frame row
    pair as it lies: lane k = 6x + c of row0[k] + row0[k + 3] + row1[k] + row1[k + 3] is
    the 2x2 sum of internal pixel x's channel c. The model is 4 bytes a pixel, as the
    data read is what costs here (the frame comes from memory). The float tests run on
    the pixels that pass the pre-test, the opening and the labelling on runs, the table
    look-ups on the foreground.
    """
    h = wy1 - wy0
    w = wx1 - wx0
    cls = np.full((h, w), -1, np.int8)
    two = np.float32(2.0)
    px = np.empty((h, 4 * w), np.uint8)  # B G R 0 of the pixels the float tests saw
    v = np.empty(6 * w, np.uint16)  # a row pair's vertical sums
    sums = np.zeros(6 * w, np.uint16)  # and 2x2 sums
    nw = (w + 7) // 8
    flag = np.zeros(8 * nw, np.uint8)  # per pixel: the pre-test passed
    flag_w = flag.view(np.uint64)
    cand = np.empty(w, np.int64)
    cap = h * ((w + 1) // 2) + 1
    rs = np.empty(cap, np.int32)
    re = np.empty(cap, np.int32)
    rp = np.zeros(h + 1, np.int64)
    nr = 0
    for y in range(h):
        my = wy0 + y
        q = px[y]
        m = model[my, 4 * wx0 :]
        if factor == 2:
            r0 = image[2 * my, 6 * wx0 :]
            r1 = image[2 * my + 1, 6 * wx0 :]
            for k in range(6 * w):
                v[k] = np.uint16(r0[k]) + np.uint16(r1[k])
            for k in range(6 * w - 3):
                sums[k] = v[k] + v[k + 3]
        else:
            r0 = image[my, 3 * wx0 :]
        n = 0
        if use_pre:
            for x in range(w):
                d = np.uint8(0)
                for c in range(3):
                    if factor == 2:
                        a = np.uint8((sums[6 * x + c] + np.uint16(2)) >> np.uint16(2))
                    else:
                        a = r0[3 * x + c]
                    b = m[4 * x + c]
                    d = max(d, np.uint8(a - b) if a >= b else np.uint8(b - a))
                flag[x] = np.uint8(d > m[4 * x + 3])
            for i in range(nw):
                if flag_w[i] == 0:
                    continue
                for x in range(8 * i, 8 * i + 8):
                    cand[n] = x
                    n += flag[x]  # flag is 0 past w
        else:
            for x in range(w):
                cand[x] = x
            n = w
        base = my * model_w + wx0
        last = -2  # end of the row's last run
        for j in range(n):
            x = cand[j]
            if factor == 2:
                b = np.uint8((sums[6 * x] + np.uint16(2)) >> np.uint16(2))
                g = np.uint8((sums[6 * x + 1] + np.uint16(2)) >> np.uint16(2))
                r = np.uint8((sums[6 * x + 2] + np.uint16(2)) >> np.uint16(2))
            else:
                b, g, r = r0[3 * x], r0[3 * x + 1], r0[3 * x + 2]
            q[4 * x] = b
            q[4 * x + 1] = g
            q[4 * x + 2] = r
            q[4 * x + 3] = 0
            i = base + x
            fb = np.float32(b)
            fg = np.float32(g)
            fr = np.float32(r)
            ii = fb * fb + fg * fg + fr * fr
            ib = fb * pixels[i, 0] + fg * pixels[i, 1] + fr * pixels[i, 2]
            bb = pixels[i, 4]
            d2 = (ii - two * ib) + bb
            keep = d2 > pixels[i, 5]
            if shadow and keep:
                alpha = ib / bb
                cd2 = ii - ib * alpha
                t2 = pixels[i, 7] + tol2 * (alpha * alpha) * bb
                keep = not ((alpha >= lo) & (alpha <= hi) & (cd2 <= t2))
            if keep:
                if x == last:
                    re[nr - 1] = x + 1
                else:
                    rs[nr] = x
                    re[nr] = x + 1
                    nr += 1
                last = x + 1
        rp[y + 1] = nr
    empty = np.zeros(0, np.int32)
    if nr == 0:
        return cls, (0, 0, 0, 0), (empty, empty, rp)
    if open_px > 1:
        rs, re, rp = _open_runs(rs, re, rp, w, open_px)
        if rp[h] == 0:
            return cls, (0, 0, 0, 0), (empty, empty, rp)
    # classes of the foreground pixels (with an even element the opening can reach
    # pixels the float tests did not see: their colour from the frame)
    even = open_px > 1 and open_px % 2 == 0
    for y in range(h):
        c = cls[y]
        qq = px[y].view(np.uint32)
        for j in range(rp[y], rp[y + 1]):
            for x in range(rs[j], re[j]):
                if even:
                    k = table[_lut_index(_pixel(image, factor, wy0 + y, wx0 + x), bits)]
                else:
                    k = table[_lut_index(qq[x], bits)]
                c[x] = remap[k + 1] if use_remap else k
    rect = _group_rect(rs, re, rp, w, gap)
    nr = rp[h]
    return cls, rect, (rs[:nr].copy(), re[:nr].copy(), rp)


@numba.njit(cache=False, nogil=True, inline="always")
def _pixel(image, factor, my, mx):
    """b | g << 8 | r << 16 of internal pixel (mx, my), as find_body computes it."""
    if factor == 2:
        r0 = image[2 * my]
        r1 = image[2 * my + 1]
        k = 6 * mx
        b = np.int64(r0[k]) + np.int64(r0[k + 3]) + np.int64(r1[k]) + np.int64(r1[k + 3])
        g = np.int64(r0[k + 1]) + np.int64(r0[k + 4]) + np.int64(r1[k + 1]) + np.int64(r1[k + 4])
        r = np.int64(r0[k + 2]) + np.int64(r0[k + 5]) + np.int64(r1[k + 2]) + np.int64(r1[k + 5])
        return ((b + 2) >> 2) | ((g + 2) >> 2) << 8 | ((r + 2) >> 2) << 16
    row = image[my]
    return np.int64(row[3 * mx]) | np.int64(row[3 * mx + 1]) << 8 | np.int64(row[3 * mx + 2]) << 16


@numba.njit(cache=False, nogil=True, inline="always")
def _lut_index(bgr0, bits):
    """lut_table's index of one colour, ``bgr0`` = b | g << 8 | r << 16."""
    c = np.int64(bgr0)
    b = c & 255
    g = (c >> 8) & 255
    r = (c >> 16) & 255
    if bits == 8:
        return (((r >> 4) << 8 | (g >> 4) << 4 | (b >> 4)) << 12) | (r & 15) << 8 | (g & 15) << 4 | (b & 15)
    q = 8 - bits
    return ((r >> q) << (2 * bits)) | ((g >> q) << bits) | (b >> q)


def model_bytes(mean_u8: np.ndarray, pre_thr: np.ndarray) -> np.ndarray:
    """find_body's ``model`` from BackgroundModel._mean_u8 and _pre_thr ((H, W·4) BGRA
    planes, the bound the same in B, G and R): (H, W·4) uint8 B, G, R of the mean and
    the bound."""
    h = mean_u8.shape[0]
    if not np.array_equal(pre_thr.reshape(h, -1, 4)[..., 0], pre_thr.reshape(h, -1, 4)[..., 2]):
        raise ValueError("pre_thr: expected one bound for the three channels")
    out = mean_u8.copy()
    out.reshape(h, -1, 4)[..., 3] = pre_thr.reshape(h, -1, 4)[..., 0]
    return out


_TABLES: dict = {}


def lut_table(table: np.ndarray, bits: int) -> np.ndarray:
    """ColourLUT.table laid out for find_body: a full (8-bit) table in 16x16x16 blocks of
    colours (``_lut_index``), so that the colours of one cloth, which lie close together,
    fall into few 4 KiB pages (the flat table spreads them over a page per red level:
    measured 2x the look-up time); smaller tables as they are. Cached for the last table."""
    hit = _TABLES.get(id(table))
    if hit is not None and hit[0] is table:
        return hit[1]
    t = np.ascontiguousarray(table, dtype=np.int8)
    if bits == 8:
        # flat index r << 16 | g << 8 | b → (r_hi, g_hi, b_hi, r_lo, g_lo, b_lo)
        t = np.ascontiguousarray(t.reshape(16, 16, 16, 16, 16, 16).transpose(0, 2, 4, 1, 3, 5)).ravel()
    _TABLES.clear()
    _TABLES[id(table)] = (table, t)
    return t


# -- runs: opening -----------------------------------------------------------------------


@numba.njit(cache=False, nogil=True)
def _open_runs(rs, re, rp, w, n):
    """cv2.morphologyEx(mask, MORPH_OPEN, ones((n, n))) of a run mask (h = len(rp) - 1
    rows, w columns; anchor n // 2, OpenCV's default borders: the erosion counts the
    outside of the image as foreground, the dilation as background), separable: rows,
    then columns. Returns the result's runs."""
    h = rp.shape[0] - 1
    a = n // 2
    lo, hi = -a, n - 1 - a  # element offsets
    nr = rp[h]
    cap = nr + h + 1
    # 1. erosion along the rows: x stays when x + d is in the run or outside the image
    # for every offset d
    hs = np.empty(cap, np.int32)
    he = np.empty(cap, np.int32)
    hp = np.zeros(h + 1, np.int64)
    k = 0
    for y in range(h):
        for j in range(rp[y], rp[y + 1]):
            s = 0 if rs[j] == 0 else rs[j] - lo
            e = w if re[j] == w else re[j] - hi
            if s < e:
                hs[k] = s
                he[k] = e
                k += 1
        hp[y + 1] = k
    # 2. erosion along the columns: the intersection of rows y + d inside the image
    es = np.empty(k + h + 1, np.int32)
    ee = np.empty(k + h + 1, np.int32)
    ep = np.zeros(h + 1, np.int64)
    ts = np.empty(w + 1, np.int32)
    te = np.empty(w + 1, np.int32)
    us = np.empty(w + 1, np.int32)
    ue = np.empty(w + 1, np.int32)
    k = 0
    for y in range(h):
        # start from the full row (every row of the element outside the image)
        nt = 1
        ts[0] = 0
        te[0] = w
        for d in range(lo, hi + 1):
            yy = y + d
            if yy < 0 or yy >= h:
                continue
            nt = _intersect(ts, te, nt, hs, he, hp[yy], hp[yy + 1], us, ue)
            ts, us = us, ts
            te, ue = ue, te
            if nt == 0:
                break
        for j in range(nt):
            es[k] = ts[j]
            ee[k] = te[j]
            k += 1
        ep[y + 1] = k
    # 3. dilation along the rows: x is on when x + d is in a run for some offset d
    ds = np.empty(k + 1, np.int32)
    de = np.empty(k + 1, np.int32)
    dp = np.zeros(h + 1, np.int64)
    m = 0
    for y in range(h):
        first = m
        for j in range(ep[y], ep[y + 1]):
            s = max(es[j] - hi, 0)
            e = min(ee[j] - lo, w)
            if m > first and s <= de[m - 1]:  # touches the previous run: merge
                de[m - 1] = max(de[m - 1], e)
            else:
                ds[m] = s
                de[m] = e
                m += 1
        dp[y + 1] = m
    # 4. dilation along the columns: the union of rows y + d inside the image
    os_ = np.empty(n * m + 1, np.int32)
    oe = np.empty(n * m + 1, np.int32)
    op = np.zeros(h + 1, np.int64)
    k = 0
    for y in range(h):
        nt = 0
        for d in range(lo, hi + 1):
            yy = y + d
            if yy < 0 or yy >= h or dp[yy] == dp[yy + 1]:
                continue
            nt = _union(ts, te, nt, ds, de, dp[yy], dp[yy + 1], us, ue)
            ts, us = us, ts
            te, ue = ue, te
        for j in range(nt):
            os_[k] = ts[j]
            oe[k] = te[j]
            k += 1
        op[y + 1] = k
    return os_[:k].copy(), oe[:k].copy(), op


@numba.njit(cache=False, nogil=True, inline="always")
def _intersect(as_, ae, na, bs, be, b0, b1, out_s, out_e):
    """Runs of (as_, ae)[:na] ∩ (bs, be)[b0:b1] into out; returns their number."""
    i, j, n = 0, b0, 0
    while i < na and j < b1:
        s = max(as_[i], bs[j])
        e = min(ae[i], be[j])
        if s < e:
            out_s[n] = s
            out_e[n] = e
            n += 1
        if ae[i] < be[j]:
            i += 1
        else:
            j += 1
    return n


@numba.njit(cache=False, nogil=True, inline="always")
def _union(as_, ae, na, bs, be, b0, b1, out_s, out_e):
    """Runs of (as_, ae)[:na] ∪ (bs, be)[b0:b1] into out, touching runs merged; returns
    their number."""
    i, j, n = 0, b0, 0
    while i < na or j < b1:
        if j >= b1 or (i < na and as_[i] <= bs[j]):
            s, e = as_[i], ae[i]
            i += 1
        else:
            s, e = bs[j], be[j]
            j += 1
        if n > 0 and s <= out_e[n - 1]:
            out_e[n - 1] = max(out_e[n - 1], e)
        else:
            out_s[n] = s
            out_e[n] = e
            n += 1
    return n


def runs_to_mask(runs, h: int, w: int) -> np.ndarray:
    """(h, w) bool mask of find_body's runs (for tests and diagnostics)."""
    rs, re, rp = runs
    m = np.zeros((h, w), bool)
    for y in range(h):
        for j in range(rp[y], rp[y + 1]):
            m[y, rs[j] : re[j]] = True
    return m


# -- runs: connected components -------------------------------------------------------------


@numba.njit(cache=False, nogil=True, inline="always")
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@numba.njit(cache=False, nogil=True)
def _label_runs(rs, re, rp, y0, y1, bx0, by0):
    """8-connected components of the runs of rows y0..y1-1, labelled in OpenCV
    CCL_GRANA's order on the box whose pixel (0, 0) is (bx0, by0) (see the module
    docstring).

    Returns (n, lab (runs,) int32 label of each run of those rows (1..n, in run order
    from rp[y0]), stats (n + 1, 5) int32 [left, top, width, height, area] box px (row 0
    unused), sums (n + 1, 2) int64 of the box px x and y).
    """
    r0, r1 = rp[y0], rp[y1]
    nr = r1 - r0
    parent = np.arange(nr).astype(np.int32)
    for y in range(y0 + 1, y1):
        j0 = rp[y - 1]
        p1 = rp[y]
        for i in range(rp[y], rp[y + 1]):
            s, e = rs[i], re[i]
            # 8-connected to a previous-row run [ps, pe) when ps <= e and pe >= s; runs
            # ending before s cannot touch this or any later run of the row
            while j0 < p1 and re[j0] < s:
                j0 += 1
            for j in range(j0, p1):
                if rs[j] > e:
                    break
                a = _find(parent, i - r0)
                b = _find(parent, j - r0)
                if a < b:
                    parent[b] = a
                elif b < a:
                    parent[a] = b
    comp = np.full(nr, -1, np.int32)
    nc = 0
    for i in range(nr):
        r = _find(parent, i)
        if comp[r] < 0:
            comp[r] = nc
            nc += 1
        comp[i] = comp[r]
    # GRANA's order: a region's first 2x2 block of the box, in raster order of blocks
    nbx = 1 << 30
    key = np.full(nc, np.iinfo(np.int64).max, np.int64)
    for y in range(y0, y1):
        for i in range(rp[y], rp[y + 1]):
            kk = np.int64((y - by0) // 2) * nbx + (rs[i] - bx0) // 2
            c = comp[i - r0]
            if kk < key[c]:
                key[c] = kk
    order = np.argsort(key)
    final = np.empty(nc, np.int32)
    for j in range(nc):
        final[order[j]] = j + 1
    lab = np.empty(nr, np.int32)
    stats = np.zeros((nc + 1, 5), np.int32)
    sums = np.zeros((nc + 1, 2), np.int64)
    lx0 = np.full(nc + 1, np.iinfo(np.int32).max, np.int32)
    ly0 = np.full(nc + 1, np.iinfo(np.int32).max, np.int32)
    lx1 = np.full(nc + 1, np.iinfo(np.int32).min, np.int32)
    ly1 = np.full(nc + 1, np.iinfo(np.int32).min, np.int32)
    for y in range(y0, y1):
        yb = y - by0
        for i in range(rp[y], rp[y + 1]):
            c = final[comp[i - r0]]
            lab[i - r0] = c
            s, e = rs[i] - bx0, re[i] - bx0
            n = e - s
            stats[c, 4] += n
            sums[c, 0] += (s + e - 1) * n // 2
            sums[c, 1] += yb * n
            lx0[c] = min(lx0[c], s)
            lx1[c] = max(lx1[c], e)
            ly0[c] = min(ly0[c], yb)
            ly1[c] = max(ly1[c], yb + 1)
    for c in range(1, nc + 1):
        stats[c, 0] = lx0[c]
        stats[c, 1] = ly0[c]
        stats[c, 2] = lx1[c] - lx0[c]
        stats[c, 3] = ly1[c] - ly0[c]
    return nc, lab, stats, sums


@numba.njit(cache=False, nogil=True)
def _group_rect(rs, re, rp, w, gap):
    """background.bounding_rect of a run mask: the largest region (the first in label
    order on a tie) plus every region whose box comes within ``gap`` px of the body's
    box, repeated until none is added. Labels are those of cv2 on the mask's bounding box
    (cv2.boundingRect), as bounding_rect computes them. Returns (x0, y0, x1, y1)."""
    h = rp.shape[0] - 1
    y0, y1 = h, 0
    x0, x1 = w, 0
    for y in range(h):
        if rp[y + 1] > rp[y]:
            y0 = min(y0, y)
            y1 = y + 1
            x0 = min(x0, rs[rp[y]])
            x1 = max(x1, re[rp[y + 1] - 1])
    n, _, st, _ = _label_runs(rs, re, rp, y0, y1, x0, y0)
    if n == 1:
        return x0, y0, x1, y1
    best = 1
    for i in range(2, n + 1):
        if st[i, 4] > st[best, 4]:
            best = i
    inside = np.zeros(n + 1, np.bool_)
    inside[best] = True
    bx0, by0 = st[best, 0], st[best, 1]
    bx1, by1 = bx0 + st[best, 2], by0 + st[best, 3]
    while True:
        added = False
        nx0, ny0, nx1, ny1 = bx0, by0, bx1, by1
        for i in range(1, n + 1):
            if inside[i]:
                continue
            l, t = st[i, 0], st[i, 1]
            r, b = l + st[i, 2], t + st[i, 3]
            dx = max(0, max(bx0 - r, l - bx1))
            dy = max(0, max(by0 - b, t - by1))
            if np.hypot(np.float64(dx), np.float64(dy)) <= gap:
                inside[i] = True
                added = True
                nx0, ny0 = min(nx0, l), min(ny0, t)
                nx1, ny1 = max(nx1, r), max(ny1, b)
        if not added:
            return bx0 + x0, by0 + y0, bx1 + x0, by1 + y0
        bx0, by0, bx1, by1 = nx0, ny0, nx1, ny1


@_jit
def class_components(cls, rx0, ry0, rx1, ry1, klass):
    """cv2.boundingRect of ``cls == klass`` in the roi ``cls[ry0:ry1, rx0:rx1]`` (cls:
    (h, w) int8) and cv2.connectedComponentsWithStatsWithAlgorithm(8, CV_32S, CCL_GRANA)
    on that box.

    Returns (ox, oy, bw, bh, n + 1, labels (bh, bw) int32, stats (n + 1, 5) int32,
    centroids (n + 1, 2) float64), box and roi px; bw == 0 when there is no such pixel.
    """
    hh = ry1 - ry0
    ww = rx1 - rx0
    cap = hh * ((ww + 1) // 2) + 1
    rs = np.empty(cap, np.int32)
    re = np.empty(cap, np.int32)
    rp = np.zeros(hh + 1, np.int64)
    nr = 0
    x0, y0, x1, y1 = ww, hh, 0, 0
    for y in range(hh):
        row = cls[ry0 + y, rx0:]
        x = 0
        while x < ww:
            if row[x] != klass:
                x += 1
                continue
            s = x
            while x < ww and row[x] == klass:
                x += 1
            rs[nr] = s
            re[nr] = x
            nr += 1
        if nr > rp[y]:
            x0 = min(x0, rs[rp[y]])
            x1 = max(x1, re[nr - 1])
            y0 = min(y0, y)
            y1 = y + 1
        rp[y + 1] = nr
    if nr == 0:
        return 0, 0, 0, 0, 0, np.zeros((0, 0), np.int32), np.zeros((0, 5), np.int32), np.zeros((0, 2))
    n, lab, st, sums = _label_runs(rs, re, rp, y0, y1, x0, y0)
    labels = np.zeros((y1 - y0, x1 - x0), np.int32)
    r0 = rp[y0]
    for y in range(y0, y1):
        out = labels[y - y0]
        for i in range(rp[y], rp[y + 1]):
            c = lab[i - r0]
            for x in range(rs[i] - x0, re[i] - x0):
                out[x] = c
    cents = np.empty((n + 1, 2))
    cents[0, 0] = cents[0, 1] = np.nan
    for i in range(1, n + 1):
        a = np.float64(st[i, 4])
        cents[i, 0] = np.float64(sums[i, 0]) / a
        cents[i, 1] = np.float64(sums[i, 1]) / a
    return x0, y0, x1 - x0, y1 - y0, n + 1, labels, st, cents


# -- §3 step 2: the torso's low-resolution pass -------------------------------------------


@_jit
def low_res_mean(cls, rx0, ry0, rx1, ry1, klass):
    """Pixels of class ``klass`` among every 2nd pixel of the roi ``cls[ry0:ry1,
    rx0:rx1]``: (count, mean column, mean row) in the subsampled grid's px, as cv2.mean
    over that mask."""
    n = 0
    sx = 0
    sy = 0
    for y in range(0, ry1 - ry0, 2):
        row = cls[ry0 + y]
        for x in range(0, rx1 - rx0, 2):
            if row[rx0 + x] == klass:
                n += 1
                sx += x // 2
                sy += y // 2
    if n == 0:
        return 0, 0.0, 0.0
    inv = 1.0 / n
    return n, np.float64(sx) * inv, np.float64(sy) * inv


# -- cuff rings ---------------------------------------------------------------------------


@_jit
def ring_mean(labels, label, ox, oy, wx0, wy0, wx1, wy1, cls, rx0, ry0, klass, span_lo, span_hi):
    """The cuff ring of one part: pixels of class ``klass`` in the roi window [wx0, wx1) x
    [wy0, wy1) (the roi is ``cls[ry0:, rx0:]``) that the dilation (cv2.dilate, element rows ``span_lo[i]..span_hi[i]``
    column offsets at row offset i - r, r = len // 2) of the part reaches. The part is
    the pixels ``labels == label`` of a label image whose pixel (0, 0) is roi px (ox, oy).

    Returns (count, mean column, mean row) roi px, as cv2.mean over the ring.
    """
    ww = wx1 - wx0
    wh = wy1 - wy0
    lh, lw = labels.shape
    # prefix counts of the part's pixels along each window row
    pre = np.zeros((wh, ww + 1), np.int32)
    for y in range(wh):
        ly = wy0 + y - oy
        acc = 0
        for x in range(ww):
            lx = wx0 + x - ox
            if 0 <= ly < lh and 0 <= lx < lw and labels[ly, lx] == label:
                acc += 1
            pre[y, x + 1] = acc
    r = span_lo.shape[0] // 2
    n = 0
    sx = 0
    sy = 0
    for y in range(wh):
        for x in range(ww):
            if cls[ry0 + wy0 + y, rx0 + wx0 + x] != klass:
                continue
            hit = False
            for i in range(span_lo.shape[0]):
                yy = y + i - r
                if yy < 0 or yy >= wh:
                    continue
                a = max(x + span_lo[i], 0)
                b = min(x + span_hi[i] + 1, ww)
                if a < b and pre[yy, b] > pre[yy, a]:
                    hit = True
                    break
            if hit:
                n += 1
                sx += wx0 + x
                sy += wy0 + y
    if n == 0:
        return 0, 0.0, 0.0
    inv = 1.0 / n
    return n, np.float64(sx) * inv, np.float64(sy) * inv
