"""Numba kernels of the 2DPM (stages/track2d.py, METHOD.md §3 steps 1-4): the work of
one view in two compiled calls, ``find_body`` (step 1: resize, background subtraction,
opening, rectangle, colour classes) and ``track_view`` (steps 2-4: torso, regions,
blobs, cuff points, candidates, tracking state), instead of a chain of numpy / OpenCV
calls and Python bookkeeping.

They reproduce, bit for bit, what the numpy path of Track2D computes
(``Track2DConfig(kernel="numpy")``; tests/stages/test_track2d.py compares the two on
rendered sessions and on the rarer paths, and each piece against OpenCV):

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
- means over a mask are cv2.mean's: sum x (1 / n);
- the grouping, k-means, heuristics and candidates are Track2D's, with the same float64
  arithmetic in the same order, first-of-equals on ties and stable sorts. (One
  difference that cannot matter in practice: the k-means separation test uses libm's
  hypot, the numpy path Python's math.hypot; they could differ in the last bit, which
  flips the test only for centres exactly 2 px apart.)

Compilation: the kernels are compiled on first use and cached next to this file
(``cache=True``; where that folder is read-only numba uses its user-wide cache, and
where no cache folder is writable at all they are compiled once per process, see
``_jit``). From the cache they load in about 0.3 s; compiling them takes about 25 s
(numba's type inference dominates). Track2D.open calls them once on a tiny input.
Writing them: integer arguments that may be Python literals make numba compile extra
specialisations of the callee (hence the ``np.int64(0)`` initialisations), builtin
min/max on mixed integer types cost seconds of type inference (hence the conditional
expressions), slice assignment and np.argsort a few seconds each (hence the loops).

Speed (one core, 640x480 frames): about 0.25 ms for find_body on a ~30 000-pixel
window (its reads of the frame, from memory, are a fifth of that) and 0.06 ms for
track_view, against about 1.5 ms per view for the numpy path.
"""

from __future__ import annotations

import math

import llvmlite.binding as _llvm
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from blobmocap.stages._numba import helper as _helper
from blobmocap.stages._numba import jit as _jit

if not np.little_endian:  # the packed pixels are b | g << 8 | r << 16 as a uint32
    raise ImportError("stages._kernels: expected a little-endian machine")
#: llvm.prefetch's name: typed pointers before LLVM 15 (p0i8), opaque ones since (p0)
_PREFETCH = "llvm.prefetch.p0" if _llvm.llvm_version_info[0] >= 15 else "llvm.prefetch.p0i8"


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Ask the cache for element ``idx`` of ``arr`` (llvm.prefetch: read, keep)."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = builder.bitcast(builder.gep(ary.data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p.type, i32, i32, i32]),
                                            _PREFETCH)
        builder.call(fn, [i8p, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _load_u64(typingctx, arr, idx):
    """The uint64 (native byte order) at byte ``idx`` of the uint8 array ``arr``, unaligned."""
    sig = types.uint64(arr, idx)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        p64 = builder.bitcast(builder.gep(ary.data, [args[1]]), ir.IntType(64).as_pointer())
        return builder.load(p64, align=1)

    return sig, codegen


@intrinsic
def _store_u32(typingctx, arr, idx, val):
    """Store uint32 ``val`` (native byte order) at byte ``idx`` of the uint8 array ``arr``."""
    sig = types.void(arr, idx, types.uint32)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        p32 = builder.bitcast(builder.gep(ary.data, [args[1]]), ir.IntType(32).as_pointer())
        builder.store(args[2], p32, align=1)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _load_u32(typingctx, arr, idx):
    """The uint32 (native byte order) at byte ``idx`` of the uint8 array ``arr``, unaligned."""
    sig = types.uint32(arr, idx)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        p32 = builder.bitcast(builder.gep(ary.data, [args[1]]), ir.IntType(32).as_pointer())
        return builder.load(p32, align=1)

    return sig, codegen


# -- §3 step 1: resize, background test, opening, colour classes, rectangle ------------
#
# Foreground masks are kept as runs: per row, the maximal spans [start, end) of
# foreground pixels, in CSR form (starts, ends: (N,) int64; row_ptr: (h + 1,) int64,
# row y's runs are row_ptr[y]..row_ptr[y + 1]). The body is a few runs a row, so the
# opening and the labelling cost per run, not per pixel.


@_jit
def find_body(image, factor, wx0, wy0, wx1, wy1, model, pixels, model_w, use_pre, shadow,
              lo, hi, tol2, open_px, gap, table, bits, remap, use_remap, floor, near, near_r2, unshaded):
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
    floor : (H, W, 2) float32, each pixel's floor point (Track2D's floor map); near :
        (K, 2) float32 the feet's floor points; near_r2 : float32 m²; unshaded : (K + 1,)
        bool per LUT class (index cls + 1). With K > 0, the shadow-like pixels of an
        ``unshaded`` class whose floor point is farther than sqrt(near_r2) from every one
        of ``near`` (or has none) are kept where they survive the opening by themselves
        (Track2D's ``_not_shadow``, foreground_mask's ``not_shadow``).

    Returns (cls, rect, runs): rect (x0, y0, x1, y1) window px, bounding_rect's (x1 == 0:
    no foreground); cls (y1 - y0, x1 - x0) int8 the class of each foreground pixel of
    the rectangle, -1 elsewhere; runs (starts, ends, row_ptr), the foreground mask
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
    two = np.float32(2.0)
    px = np.empty((h, 4 * w), np.uint8)  # the window's pixels, B G R 0 (a uint32 each)
    v = np.empty(6 * w, np.uint16)  # a row pair's vertical sums
    p6 = np.zeros(6 * w + 8, np.uint8)  # the pixels in the row pair's lanes (8 bytes slack)
    nw = (w + 1) // 2  # 8-byte words of the lanes, two pixels each
    over = np.zeros(8 * nw, np.uint8)  # per lane of px: the pre-test passed
    cand = np.empty(w, np.int64)
    tt = np.empty(4 * w, np.uint8)  # a row's pre-test bounds per lane
    cap = h * ((w + 1) // 2) + 1
    rs = np.empty(cap, np.int64)
    re = np.empty(cap, np.int64)
    rp = np.zeros(h + 1, np.int64)
    nr = 0
    # the shadow-like pixels kept by the floor-point rule, as runs of their own (opened
    # alone before they join the rest)
    has_near = near.shape[0] > 0
    cap2 = cap if has_near else 1
    ks = np.empty(cap2, np.int64)
    ke = np.empty(cap2, np.int64)
    kp = np.zeros(h + 1, np.int64)
    nk = 0
    for y in range(h):
        my = wy0 + y
        q = px[y]
        m = model[my, 4 * wx0 :]
        if factor == 2:
            if y + 2 < h:  # the frame comes from memory: ask for the row pair after next
                for k in range(6 * wx0, 6 * wx1 + 63, 64):
                    kk = k if k < 6 * wx1 - 1 else 6 * wx1 - 1
                    _prefetch(image[2 * my + 4], kk)
                    _prefetch(image[2 * my + 5], kk)
            r0 = image[2 * my, 6 * wx0 :]
            r1 = image[2 * my + 1, 6 * wx0 :]
            for k in range(6 * w):
                v[k] = np.uint16(r0[k]) + np.uint16(r1[k])
            for k in range(6 * w - 3):
                p6[k] = np.uint8((v[k] + v[k + 3] + np.uint16(2)) >> np.uint16(2))
            # pixel x is lanes 6x..6x+2: one unaligned 4-byte load, alpha cleared
            for x in range(w):
                _store_u32(q, 4 * x, _load_u32(p6, 6 * x) & np.uint32(0xFFFFFF))
        else:
            r0 = image[my, 3 * wx0 :]
            for x in range(w - 1):
                _store_u32(q, 4 * x, _load_u32(r0, 3 * x) & np.uint32(0xFFFFFF))
            q[4 * (w - 1)] = r0[3 * (w - 1)]  # the last without reading past the row
            q[4 * (w - 1) + 1] = r0[3 * (w - 1) + 1]
            q[4 * (w - 1) + 2] = r0[3 * (w - 1) + 2]
            q[4 * (w - 1) + 3] = 0
        n = 0
        if use_pre:
            # per lane: |pixel - mean| > bound (the pixel's bound, lane 3 of its model, in
            # lanes 0-2 and 255 in lane 3 first: an index like k | 3 would not vectorise)
            for x in range(w):
                t = m[4 * x + 3]
                tt[4 * x] = t
                tt[4 * x + 1] = t
                tt[4 * x + 2] = t
                tt[4 * x + 3] = 255
            for k in range(4 * w):
                a = q[k]
                b = m[k]
                d = np.uint8(a - b) if a >= b else np.uint8(b - a)
                over[k] = np.uint8(d > tt[k])
            # the pixels with a lane passed: 8-byte words of two pixels, most of them 0
            for i in range(nw):
                word = _load_u64(over, 8 * i)
                if word == 0:
                    continue
                if word & np.uint64(0xFFFFFFFF):
                    cand[n] = 2 * i
                    n += 1
                if word >> np.uint64(32):  # (over is 0 past the last pixel)
                    cand[n] = 2 * i + 1
                    n += 1
        else:
            for x in range(w):
                cand[x] = x
            n = w
        base = my * model_w + wx0
        for j in range(n):
            x = cand[j]
            i = base + x
            fb = np.float32(q[4 * x])
            fg = np.float32(q[4 * x + 1])
            fr = np.float32(q[4 * x + 2])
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
                if not keep and has_near:
                    fx = floor[my, wx0 + x, 0]
                    fy = floor[my, wx0 + x, 1]
                    close = False
                    for k in range(near.shape[0]):
                        dx = fx - near[k, 0]
                        dy = fy - near[k, 1]
                        if dx * dx + dy * dy <= near_r2:
                            close = True
                            break
                    if not close and unshaded[table[_lut_index(_load_u32(q, 4 * x), bits)] + 1]:
                        nk = _add_to_runs(ks, ke, nk, kp[y], x)
            if keep:
                nr = _add_to_runs(rs, re, nr, rp[y], x)
        rp[y + 1] = nr
        kp[y + 1] = nk
    if nk > 0:
        if open_px > 1:
            ks, ke, kp = _open_runs(ks, ke, kp, w, open_px)
        rs, re, rp = _union_rows(rs, re, rp, ks, ke, kp, w)
        nr = rp[h]
    empty = np.zeros(0, np.int64)
    none = np.zeros((0, 0), np.int8)
    if nr == 0:
        return none, (0, 0, 0, 0), (empty, empty, rp)
    if open_px > 1:
        rs, re, rp = _open_runs(rs, re, rp, w, open_px)
        if rp[h] == 0:
            return none, (0, 0, 0, 0), (empty, empty, rp)
    rect = _group_rect(rs, re, rp, w, gap)
    # the classes of the foreground pixels in the rectangle (the rest is never asked)
    x0, y0, x1, y1 = rect
    cls = np.empty((y1 - y0, x1 - x0), np.int8)
    for y in range(y1 - y0):
        for x in range(x1 - x0):
            cls[y, x] = -1
    for y in range(y0, y1):
        c = cls[y - y0]
        qq = px[y]
        for j in range(rp[y], rp[y + 1]):
            a = rs[j] if rs[j] > x0 else x0
            b = re[j] if re[j] < x1 else x1
            for x in range(a, b):
                k = table[_lut_index(_load_u32(qq, 4 * x), bits)]
                c[x - x0] = remap[k + 1] if use_remap else k
    return cls, rect, (rs, re, rp)


@_helper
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


@_helper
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
    hs = np.empty(cap, np.int64)
    he = np.empty(cap, np.int64)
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
    # (the intersection of n lists of a + b + ... runs has fewer than a + b + ... runs)
    es = np.empty(n * k + h + 1, np.int64)
    ee = np.empty(n * k + h + 1, np.int64)
    ep = np.zeros(h + 1, np.int64)
    # two run buffers, used in turn (swapping array variables in a loop costs numba
    # reference counting on every iteration)
    bs_ = np.empty((2, w + 1), np.int64)
    be_ = np.empty((2, w + 1), np.int64)
    k = 0
    for y in range(h):
        # start from the full row (every row of the element outside the image)
        cur = np.int64(0)  # (not literals: they would get calls compiled for Literal[int])
        nt = np.int64(1)
        bs_[0, 0] = 0
        be_[0, 0] = w
        for d in range(lo, hi + 1):
            yy = y + d
            if yy < 0 or yy >= h:
                continue
            nt = _intersect(bs_, be_, cur, nt, hs, he, hp[yy], hp[yy + 1])
            cur = 1 - cur
            if nt == 0:
                break
        for j in range(nt):
            es[k] = bs_[cur, j]
            ee[k] = be_[cur, j]
            k += 1
        ep[y + 1] = k
    # 3. dilation along the rows: x is on when x + d is in a run for some offset d
    ds = np.empty(k + 1, np.int64)
    de = np.empty(k + 1, np.int64)
    dp = np.zeros(h + 1, np.int64)
    m = 0
    for y in range(h):
        first = m
        for j in range(ep[y], ep[y + 1]):
            s = es[j] - hi
            s = s if s > 0 else 0
            e = ee[j] - lo
            e = e if e < w else w
            if m > first and s <= de[m - 1]:  # touches the previous run: merge
                if e > de[m - 1]:
                    de[m - 1] = e
            else:
                ds[m] = s
                de[m] = e
                m += 1
        dp[y + 1] = m
    # 4. dilation along the columns: the union of rows y + d inside the image
    os_ = np.empty(n * m + 1, np.int64)
    oe = np.empty(n * m + 1, np.int64)
    op = np.zeros(h + 1, np.int64)
    k = 0
    for y in range(h):
        cur = np.int64(0)
        nt = np.int64(0)
        for d in range(lo, hi + 1):
            yy = y + d
            if yy < 0 or yy >= h or dp[yy] == dp[yy + 1]:
                continue
            nt = _union(bs_, be_, cur, nt, ds, de, dp[yy], dp[yy + 1])
            cur = 1 - cur
        for j in range(nt):
            os_[k] = bs_[cur, j]
            oe[k] = be_[cur, j]
            k += 1
        op[y + 1] = k
    return os_, oe, op


@_helper
def _add_to_runs(starts, ends, n, row_first, x):
    """Pixel x of the row whose runs begin at index ``row_first`` (pixels in increasing x):
    extends the row's last run or starts one; returns the runs' new count."""
    if n > row_first and ends[n - 1] == x:
        ends[n - 1] = x + 1
        return n
    starts[n] = x
    ends[n] = x + 1
    return n + 1


@_helper
def _union_rows(rs, re, rp, ks, ke, kp, w):
    """The union, row by row, of two run masks of the same rows; returns its runs."""
    h = rp.shape[0] - 1
    os_ = np.empty(rp[h] + kp[h] + 1, np.int64)
    oe = np.empty(rp[h] + kp[h] + 1, np.int64)
    op = np.zeros(h + 1, np.int64)
    bs_ = np.empty((2, w + 1), np.int64)
    be_ = np.empty((2, w + 1), np.int64)
    n = 0
    for y in range(h):
        na = np.int64(0)
        for j in range(rp[y], rp[y + 1]):
            bs_[0, na] = rs[j]
            be_[0, na] = re[j]
            na += 1
        nt = _union(bs_, be_, np.int64(0), na, ks, ke, kp[y], kp[y + 1])
        for j in range(nt):
            os_[n] = bs_[1, j]
            oe[n] = be_[1, j]
            n += 1
        op[y + 1] = n
    return os_, oe, op


@_helper
def _intersect(buf_s, buf_e, cur, na, bs, be, b0, b1):
    """Runs buf[cur][:na] ∩ (bs, be)[b0:b1] into buf[1 - cur]; returns their number."""
    o = 1 - cur
    i, j, n = 0, b0, 0
    while i < na and j < b1:
        s = bs[j] if bs[j] > buf_s[cur, i] else buf_s[cur, i]
        e = be[j] if be[j] < buf_e[cur, i] else buf_e[cur, i]
        if s < e:
            buf_s[o, n] = s
            buf_e[o, n] = e
            n += 1
        if buf_e[cur, i] < be[j]:
            i += 1
        else:
            j += 1
    return n


@_helper
def _union(buf_s, buf_e, cur, na, bs, be, b0, b1):
    """Runs buf[cur][:na] ∪ (bs, be)[b0:b1] into buf[1 - cur], touching runs merged;
    returns their number."""
    o = 1 - cur
    i, j, n = 0, b0, 0
    while i < na or j < b1:
        if j >= b1 or (i < na and buf_s[cur, i] <= bs[j]):
            s, e = buf_s[cur, i], buf_e[cur, i]
            i += 1
        else:
            s, e = bs[j], be[j]
            j += 1
        if n > 0 and s <= buf_e[o, n - 1]:
            if e > buf_e[o, n - 1]:
                buf_e[o, n - 1] = e
        else:
            buf_s[o, n] = s
            buf_e[o, n] = e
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


@_helper
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@_helper
def _label_runs(rs, re, rp, y0, y1, bx0, by0):
    """8-connected components of the runs of rows y0..y1-1, labelled in OpenCV
    CCL_GRANA's order on the box whose pixel (0, 0) is (bx0, by0) (see the module
    docstring).

    Returns (n, lab (runs,) int64 label of each run of those rows (1..n, in run order
    from rp[y0]), stats (n + 1, 5) int64 [left, top, width, height, area] box px (row 0
    unused), sums (n + 1, 2) int64 of the box px x and y).
    """
    r0, r1 = rp[y0], rp[y1]
    nr = r1 - r0
    parent = np.empty(nr, np.int64)
    for i in range(nr):
        parent[i] = i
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
    comp = np.empty(nr, np.int64)
    for i in range(nr):
        comp[i] = -1
    nc = 0
    for i in range(nr):
        r = _find(parent, i)
        if comp[r] < 0:
            comp[r] = nc
            nc += 1
        comp[i] = comp[r]
    # GRANA's order: a region's first 2x2 block of the box, in raster order of blocks
    nbx = 1 << 30
    key = np.empty(nc, np.int64)
    for c in range(nc):
        key[c] = 1 << 62
    for y in range(y0, y1):
        for i in range(rp[y], rp[y + 1]):
            kk = np.int64((y - by0) // 2) * nbx + (rs[i] - bx0) // 2
            c = comp[i - r0]
            if kk < key[c]:
                key[c] = kk
    order = np.empty(nc, np.int64)  # argsort of the (distinct) keys: insertion, few regions
    for c in range(nc):
        t = c
        while t > 0 and key[order[t - 1]] > key[c]:
            order[t] = order[t - 1]
            t -= 1
        order[t] = c
    final = np.empty(nc, np.int64)
    for j in range(nc):
        final[order[j]] = j + 1
    lab = np.empty(nr, np.int64)
    stats = np.zeros((nc + 1, 5), np.int64)
    sums = np.zeros((nc + 1, 2), np.int64)
    lx0 = np.empty(nc + 1, np.int64)
    ly0 = np.empty(nc + 1, np.int64)
    lx1 = np.empty(nc + 1, np.int64)
    ly1 = np.empty(nc + 1, np.int64)
    for c in range(nc + 1):
        lx0[c] = ly0[c] = 1 << 30
        lx1[c] = ly1[c] = -(1 << 30)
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
            if s < lx0[c]:
                lx0[c] = s
            if e > lx1[c]:
                lx1[c] = e
            if yb < ly0[c]:
                ly0[c] = yb
            if yb + 1 > ly1[c]:
                ly1[c] = yb + 1
    for c in range(1, nc + 1):
        stats[c, 0] = lx0[c]
        stats[c, 1] = ly0[c]
        stats[c, 2] = lx1[c] - lx0[c]
        stats[c, 3] = ly1[c] - ly0[c]
    return nc, lab, stats, sums


@_helper
def _group_rect(rs, re, rp, w, gap):
    """background.bounding_rect of a run mask: the largest region (the first in label
    order on a tie) plus every region whose box comes within ``gap`` px of the body's
    box, repeated until none is added. Labels are those of cv2 on the mask's bounding box
    (cv2.boundingRect), as bounding_rect computes them. Returns (x0, y0, x1, y1)."""
    h = rp.shape[0] - 1
    y0, y1 = h, np.int64(0)
    x0, x1 = w, np.int64(0)
    for y in range(h):
        if rp[y + 1] > rp[y]:
            y0 = y if y < y0 else y0
            y1 = y + 1
            x0 = rs[rp[y]] if rs[rp[y]] < x0 else x0
            x1 = re[rp[y + 1] - 1] if re[rp[y + 1] - 1] > x1 else x1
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
            dx = l - bx1 if l - bx1 > bx0 - r else bx0 - r
            dx = dx if dx > 0 else 0
            dy = t - by1 if t - by1 > by0 - b else by0 - b
            dy = dy if dy > 0 else 0
            if math.hypot(dx, dy) <= gap:
                inside[i] = True
                added = True
                nx0 = l if l < nx0 else nx0
                ny0 = t if t < ny0 else ny0
                nx1 = r if r > nx1 else nx1
                ny1 = b if b > ny1 else ny1
        if not added:
            return bx0 + x0, by0 + y0, bx1 + x0, by1 + y0
        bx0, by0, bx1, by1 = nx0, ny0, nx1, ny1


@_jit
def class_components(cls, rx0, ry0, rx1, ry1, klass):
    """cv2.boundingRect of ``cls == klass`` in the roi ``cls[ry0:ry1, rx0:rx1]`` (cls:
    (h, w) int8) and cv2.connectedComponentsWithStatsWithAlgorithm(8, CV_32S, CCL_GRANA)
    on that box.

    Returns (ox, oy, bw, bh, n + 1, labels (bh, bw) int64, stats (n + 1, 5) int64,
    centroids (n + 1, 2) float64), box and roi px; bw == 0 when there is no such pixel.
    """
    hh = ry1 - ry0
    ww = rx1 - rx0
    cap = hh * ((ww + 1) // 2) + 1
    rs = np.empty(cap, np.int64)
    re = np.empty(cap, np.int64)
    rp = np.zeros(hh + 1, np.int64)
    nr = 0
    x0, y0, x1, y1 = ww, hh, np.int64(0), np.int64(0)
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
            x0 = rs[rp[y]] if rs[rp[y]] < x0 else x0
            x1 = re[nr - 1] if re[nr - 1] > x1 else x1
            y0 = y if y < y0 else y0
            y1 = y + 1
        rp[y + 1] = nr
    if nr == 0:
        return 0, 0, 0, 0, 0, np.zeros((0, 0), np.int64), np.zeros((0, 5), np.int64), np.zeros((0, 2))
    n, lab, st, sums = _label_runs(rs, re, rp, y0, y1, x0, y0)
    labels = np.zeros((y1 - y0, x1 - x0), np.int64)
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


@_helper
def _row_span(pre, y, x, lo, hi, w):
    """(set pixels, width) of row ``y``'s columns ``x + lo .. x + hi`` clipped to the
    image [0, w), from the row's prefix sums ``pre[y]`` (pre[y, c]: set pixels left of
    column c); (0, 0) for an empty span."""
    a = x + lo if x + lo > 0 else 0
    b = x + hi if x + hi < w - 1 else w - 1
    if a > b:
        return 0, 0
    return pre[y, b + 1] - pre[y, a], b - a + 1


@_jit
def low_res_mean_open(cls, rx0, ry0, rx1, ry1, klass, open_lo, open_hi):
    """``low_res_mean`` after a binary opening of the subsampled mask, as
    cv2.morphologyEx(MORPH_OPEN) with the element whose row i (offset i - r, r = len // 2)
    spans the column offsets ``open_lo[i]..open_hi[i]`` and OpenCV's default border (the
    outside erodes nothing and dilates nothing). When the opening leaves no pixel, the
    unopened mask is used (Track2D's rule). An empty element (len 0): no opening.

    Each element row is a run of columns, so a row's test is one prefix-sum lookup:
    about 2 x 7 lookups a pixel for the 7 px ellipse instead of 2 x 33 pixel reads."""
    ne = open_lo.shape[0]
    if ne == 0:
        return low_res_mean(cls, rx0, ry0, rx1, ry1, klass)
    hl = (ry1 - ry0 + 1) // 2
    wl = (rx1 - rx0 + 1) // 2
    r = ne // 2
    pre = np.zeros((hl, wl + 1), np.int32)  # pre[y, x]: mask pixels in row y left of column x
    n_all = 0
    for y in range(hl):
        row = cls[ry0 + 2 * y]
        acc = 0
        for x in range(wl):
            if row[rx0 + 2 * x] == klass:
                acc += 1
            pre[y, x + 1] = acc
        n_all += acc
    if n_all == 0:
        return 0, 0.0, 0.0
    # erosion: every in-image pixel under the element is set
    ero = np.zeros((hl, wl + 1), np.int32)  # as prefix sums too, for the dilation
    for y in range(hl):
        acc = 0
        for x in range(wl):
            keep = pre[y, x + 1] - pre[y, x] == 1
            i = 0
            while keep and i < ne:
                yy = y + i - r
                if 0 <= yy < hl:
                    n_set, width = _row_span(pre, yy, x, open_lo[i], open_hi[i], wl)
                    keep = n_set == width
                i += 1
            if keep:
                acc += 1
            ero[y, x + 1] = acc
    # dilation of the erosion: some in-image pixel under the element is set
    n = 0
    sx = 0
    sy = 0
    for y in range(hl):
        for x in range(wl):
            hit = False
            i = 0
            while not hit and i < ne:
                yy = y + i - r
                if 0 <= yy < hl:
                    hit = _row_span(ero, yy, x, open_lo[i], open_hi[i], wl)[0] > 0
                i += 1
            if hit:
                n += 1
                sx += x
                sy += y
    if n == 0:
        return low_res_mean(cls, rx0, ry0, rx1, ry1, klass)
    inv = 1.0 / n
    return n, np.float64(sx) * inv, np.float64(sy) * inv


# -- cuff rings ---------------------------------------------------------------------------


@_jit
def ring_mean(labels, label, ox, oy, wx0, wy0, wx1, wy1, cls, rx0, ry0, klass, span_lo, span_hi, cu, cv,
              axis_ratio2):
    """The cuff ring of one part: pixels of class ``klass`` in the roi window [wx0, wx1) x
    [wy0, wy1) (the roi is ``cls[ry0:, rx0:]``) that the dilation (cv2.dilate, element rows ``span_lo[i]..span_hi[i]``
    column offsets at row offset i - r, r = len // 2) of the part reaches. The part is
    the pixels ``labels == label`` of a label image whose pixel (0, 0) is roi px (ox, oy).

    Returns (count, mean column, mean row, one-sidedness) roi px: the count and mean of
    the ring's pixels, and the mean resultant length of the unit vectors from (cu, cv)
    (roi px, the part's centroid) to them (Track2DConfig.cuff_min_side). With
    ``axis_ratio2`` > 0, a part elongated enough (the larger second moment about (cu, cv)
    over the smaller > axis_ratio2) keeps only the ring pixels on the side of its long
    axis the ring lies on (Track2DConfig.cuff_axis_ratio), when there are two or more.
    """
    ww = wx1 - wx0
    wh = wy1 - wy0
    lh, lw = labels.shape
    # prefix counts of the part's pixels along each window row
    pre = np.zeros((wh, ww + 1), np.int64)
    npart = 0
    mxx = 0.0
    myy = 0.0
    mxy = 0.0
    for y in range(wh):
        ly = wy0 + y - oy
        acc = 0
        for x in range(ww):
            lx = wx0 + x - ox
            if 0 <= ly < lh and 0 <= lx < lw and labels[ly, lx] == label:
                acc += 1
                ex = (wx0 + x) - cu
                ey = (wy0 + y) - cv
                mxx += ex * ex
                myy += ey * ey
                mxy += ex * ey
                npart += 1
            pre[y, x + 1] = acc
    r = span_lo.shape[0] // 2
    n = 0
    sx = 0
    sy = 0
    ux = 0.0
    uy = 0.0
    ring_x = np.empty(ww * wh, np.int64)
    ring_y = np.empty(ww * wh, np.int64)
    for y in range(wh):
        for x in range(ww):
            if cls[ry0 + wy0 + y, rx0 + wx0 + x] != klass:
                continue
            hit = False
            for i in range(span_lo.shape[0]):
                yy = y + i - r
                if yy < 0 or yy >= wh:
                    continue
                a = x + span_lo[i]
                a = a if a > 0 else 0
                b = x + span_hi[i] + 1
                b = b if b < ww else ww
                if a < b and pre[yy, b] > pre[yy, a]:
                    hit = True
                    break
            if hit:
                ring_x[n] = wx0 + x
                ring_y[n] = wy0 + y
                n += 1
                sx += wx0 + x
                sy += wy0 + y
                dx = wx0 + x - cu
                dy = wy0 + y - cv
                d = math.sqrt(dx * dx + dy * dy)
                if d > 0:
                    ux += dx / d
                    uy += dy / d
    if n == 0:
        return 0, 0.0, 0.0, 0.0
    inv = 1.0 / n
    side = math.sqrt(ux * ux + uy * uy) * inv
    if axis_ratio2 > 0 and npart >= 2:
        vx, vy = long_axis(mxx / npart, myy / npart, mxy / npart, axis_ratio2)
        if ux * vx + uy * vy < 0:
            vx, vy = -vx, -vy
        if vx != 0.0 or vy != 0.0:
            k = 0
            kx = 0
            ky = 0
            for t in range(n):
                if (ring_x[t] - cu) * vx + (ring_y[t] - cv) * vy >= 0:
                    k += 1
                    kx += ring_x[t]
                    ky += ring_y[t]
            if k >= 2:
                kinv = 1.0 / k
                return k, np.float64(kx) * kinv, np.float64(ky) * kinv, side
    return n, np.float64(sx) * inv, np.float64(sy) * inv, side


@_helper
def long_axis(a, c, b, ratio2):
    """The long axis (vx, vy), not normalised, of second moments [[a, b], [b, c]]: the
    eigenvector of the larger eigenvalue l1; (0, 0) unless l1 > ratio2 * l2 (a round part
    has no axis). Trigonometry-free, so that the numpy path computes the same floats."""
    h = 0.5 * (a + c)
    q = math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    l1 = h + q
    l2 = h - q
    if l2 < 0.0:
        l2 = 0.0
    if not l1 > ratio2 * l2:
        return 0.0, 0.0
    if a >= c:
        return l1 - c, b
    return b, l1 - a


# -- §3 steps 2-4: one view's blobs, cuff points and candidates ---------------------------
#
# track_view is Track2D.process after the foreground (the numpy path: Track2D._group,
# _split, _heuristic_labels, _cuff, _candidates, _update_state), with the same decisions
# in the same order: the same arithmetic on the same float64 values (region centroids
# are integer sums over a count, exact whichever way they are summed), first-of-equals
# on ties, stable sorts.

# ids: the COLOR_CLASSES and blob indices track_view needs, in this order
I_SKIN, I_SHIRT, I_TROUSERS, I_SOCKS, I_TORSO, I_HEAD, I_LH, I_RH, I_LF, I_RF = range(10)
# params: the Track2DConfig values, in this order
P_GATE, P_JUMP, P_MIN_REGION, P_N_MIN, P_ITERS, P_SCALE, P_CUFF_SIDE, P_CUFF_AXIS2 = range(8)
#: Flag rows of track_view: (kind, blob, blob, blob), -1 = none.
FLAG_MERGED, FLAG_JUMP = 1, 2


@_jit
def track_view(cls, rx0, ry0, rx1, ry1, rect, prior, prev, vel, usual, params, ids, span_lo, span_hi,
               trunk_lo, trunk_hi):
    """§3 steps 2-4 of one view, on find_body's classes.

    cls : (h, w) int8 window classes (-1 = background or unknown); the rectangle is
        cls[ry0:ry1, rx0:rx1], at internal px rect = (x0, y0, x1, y1) (int64 (4,)).
    prior : (B, 2) float64 full-resolution px predictions (NaN = none), or (0, 2).
    prev, vel, usual : (B, 2), (B, 2), (B,) float64, Track2D's state, updated in place.
    params : float64 (P_*), ids : int64 (I_*); span_lo, span_hi : the cuff element's
        column offsets per row (Track2D._span_lo / _span_hi); trunk_lo, trunk_hi : the
        torso opening's element the same way (length 0: no opening).

    Returns (uv (B, 2) full px, count (B,), reliability (B,), flags (F, 4) int64,
    cuffs_uv (4, 2) full px, cuffs_count (4,), hands, feet): hands and feet are
    (uv (n, 2) full px, count, cuff_uv (n, 2) full px, cuff_count, label).
    """
    nb = prev.shape[0]
    x0, y0 = rect[0], rect[1]
    scale = params[P_SCALE]
    gate = params[P_GATE]
    min_region = params[P_MIN_REGION]
    n_min = params[P_N_MIN]
    iters = np.int64(params[P_ITERS])
    uv = np.empty((nb, 2))
    for b in range(nb):
        uv[b, 0] = uv[b, 1] = np.nan
    count = np.zeros(nb, np.int64)
    flags = np.empty((32, 4), np.int64)
    for i in range(32):
        for c in range(4):
            flags[i, c] = -1
    nf = 0
    # (2) the torso from every 2nd pixel
    n_shirt, mu, mv = low_res_mean_open(cls, rx0, ry0, rx1, ry1, ids[I_SHIRT], trunk_lo, trunk_hi)
    if n_shirt:
        uv[ids[I_TORSO], 0] = mu * 2 + x0
        uv[ids[I_TORSO], 1] = mv * 2 + y0
        count[ids[I_TORSO]] = n_shirt * 4
    # predictions, internal px
    pred = np.empty((nb, 2))
    for b in range(nb):
        pred[b, 0] = prev[b, 0] + vel[b, 0]
        pred[b, 1] = prev[b, 1] + vel[b, 1]
    if prior.shape[0] == nb:
        for b in range(nb):
            for c in range(2):
                pu = (prior[b, c] + 0.5) * scale - 0.5
                if math.isfinite(pu):
                    pred[b, c] = pu
    tracked = np.zeros(nb, np.bool_)
    for b in range(nb):
        tracked[b] = math.isfinite(pred[b, 0]) and math.isfinite(pred[b, 1])

    # the regions of both classes
    ccs = (class_components(cls, rx0, ry0, rx1, ry1, ids[I_SKIN]),
           class_components(cls, rx0, ry0, rx1, ry1, ids[I_SOCKS]))
    comps = (ccs[0][5], ccs[1][5])
    cap = 8 + ccs[0][4] + ccs[1][4]
    # parts (whole regions or k-means shares) of both classes
    p_kind = np.zeros(cap, np.int64)  # 0: a whole region (label in comp), 1: a share
    p_class = np.zeros(cap, np.int64)  # 0: skin, 1: socks
    p_label = np.zeros(cap, np.int64)  # comp label, or the share's cluster
    p_blob = np.empty(cap, np.int64)
    for p in range(cap):
        p_blob[p] = -1
    p_count = np.zeros(cap, np.int64)
    p_uv = np.zeros((cap, 2))
    p_box = np.zeros((cap, 4), np.int64)  # roi px, x1 y1 exclusive
    p_pix = np.zeros((cap, 2), np.int64)  # a share's pixels: offset, length in pix_*
    p_cuff = np.zeros((cap, 3))  # count (-1: not computed), u, v internal px
    for p in range(cap):
        p_cuff[p, 0] = -1.0
    np_ = np.int64(0)
    npix = (rx1 - rx0) * (ry1 - ry0)
    pix_x = np.empty(npix, np.int64)  # roi px of the pixels of split regions
    pix_y = np.empty(npix, np.int64)
    pix_c = np.empty(npix, np.int64)  # their cluster
    pix_n = 0
    seen = np.zeros((2, cap), np.int64)
    nseen = np.zeros(2, np.int64)
    assigned = np.empty(nb, np.int64)
    for b in range(nb):
        assigned[b] = -1
    comp_ox = np.zeros(2, np.int64)
    comp_oy = np.zeros(2, np.int64)

    for ci in range(2):
        blob_ids = np.empty(3 if ci == 0 else 2, np.int64)
        if ci == 0:
            blob_ids[0], blob_ids[1], blob_ids[2] = ids[I_HEAD], ids[I_LH], ids[I_RH]
        else:
            blob_ids[0], blob_ids[1] = ids[I_LF], ids[I_RF]
        ox, oy, bw, bh, nlab, comp, st, ce = ccs[ci]
        comp_ox[ci] = ox
        comp_oy[ci] = oy
        if bw == 0:
            continue
        ex, ey = x0 + ox, y0 + oy
        # regions of min_region_px pixels or more
        R = 0
        r_lab = np.empty(nlab, np.int64)
        for i in range(1, nlab):
            if st[i, 4] >= min_region:
                r_lab[R] = i
                R += 1
        if R == 0:
            continue
        r_area = np.empty(R)
        r_cx = np.empty(R)
        r_cy = np.empty(R)
        r_rad = np.empty(R)
        for j in range(R):
            i = r_lab[j]
            r_area[j] = np.float64(st[i, 4])
            r_cx[j] = ce[i, 0] + ex
            r_cy[j] = ce[i, 1] + ey
            r_rad[j] = math.sqrt(r_area[j] / np.pi)
        nbl = blob_ids.shape[0]
        # distance from each blob's prediction to each region's edge
        D = np.empty((nbl, R))
        for a in range(nbl):
            for j in range(R):
                D[a, j] = np.nan
        for a in range(nbl):
            b = blob_ids[a]
            if tracked[b]:
                pu, pv = pred[b, 0], pred[b, 1]
                for j in range(R):
                    d = math.sqrt((r_cx[j] - pu) ** 2 + (r_cy[j] - pv) ** 2) - r_rad[j]
                    D[a, j] = 0.0 if 0.0 > d else d  # max(d, 0.0)
        # 1. tracked blobs claim the nearest region within the gate (claims in the order
        # first made, as the dict of the numpy path)
        cl_n = np.zeros(R, np.int64)
        cl_b = np.empty((R, 3), np.int64)  # blob positions a (index into blob_ids)
        for j in range(R):
            cl_b[j, 0] = cl_b[j, 1] = cl_b[j, 2] = -1
        order = np.empty(R, np.int64)
        no = 0
        for a in range(nbl):
            if tracked[blob_ids[a]]:
                j = np.argmin(D[a])
                if D[a, j] <= gate:
                    if cl_n[j] == 0:
                        order[no] = j
                        no += 1
                    cl_b[j, cl_n[j]] = a
                    cl_n[j] += 1
        # 2. a region claimed by several: split when large enough, else the nearest keeps it
        split = np.zeros(R, np.bool_)
        for q in range(no):
            j = order[q]
            if cl_n[j] == 1:
                continue
            ok = True
            tot = 0.0
            for k in range(cl_n[j]):
                u = usual[blob_ids[cl_b[j, k]]]
                ok = ok and math.isfinite(u)
                tot += u
            if ok and r_area[j] >= 0.85 * tot:
                split[j] = True
            else:
                keep = cl_b[j, 0]
                for k in range(1, cl_n[j]):
                    if D[cl_b[j, k], j] < D[keep, j]:
                        keep = cl_b[j, k]
                flags[nf, 0] = FLAG_MERGED
                for k in range(cl_n[j]):
                    flags[nf, 1 + k] = blob_ids[cl_b[j, k]]
                nf += 1
                cl_b[j, 0] = keep
                cl_b[j, 1] = cl_b[j, 2] = -1
                cl_n[j] = 1
        claimed = np.zeros(nbl, np.bool_)
        for j in range(R):
            for k in range(cl_n[j]):
                claimed[cl_b[j, k]] = True
        free = np.empty(R, np.int64)
        nfree = 0
        for j in range(R):
            if cl_n[j] == 0:
                free[nfree] = j
                nfree += 1
        # 3. unclaimed tracked blobs: the nearest free region within twice the gate
        for a in range(nbl):
            if claimed[a] or nfree == 0 or not tracked[blob_ids[a]]:
                continue
            best = 0
            for q in range(1, nfree):
                if D[a, free[q]] < D[a, free[best]]:
                    best = q
            j = free[best]
            if D[a, j] <= 2 * gate:
                order[no] = j
                no += 1
                cl_b[j, 0] = a
                cl_n[j] = 1
                claimed[a] = True
                for q in range(best, nfree - 1):
                    free[q] = free[q + 1]
                nfree -= 1
        # ... and the seed's heuristics for the rest
        nun = 0
        for a in range(nbl):
            if not claimed[a]:
                nun += 1
        if nun and nfree:
            # the largest free regions (stable), as many as blobs
            for q in range(1, nfree):
                j = free[q]
                p = q
                while p > 0 and r_area[free[p - 1]] < r_area[j]:
                    free[p] = free[p - 1]
                    p -= 1
                free[p] = j
            nfree = nun if nun < nfree else nfree
            hb, hj = _heuristic_labels(blob_ids, claimed, free[:nfree], r_cx, r_cy, rect, ids)
            for q in range(hb.shape[0]):
                j = free[hj[q]]
                if cl_n[j] == 0:
                    order[no] = j
                    no += 1
                for a in range(nbl):
                    if blob_ids[a] == hb[q]:
                        cl_b[j, cl_n[j]] = a
                cl_n[j] += 1
        # parts: unclaimed regions first, then the claims in the order made
        for j in range(R):
            if cl_n[j] == 0:
                i = r_lab[j]
                _add_region_part(np_, ci, i, np.int64(-1), st, ox, oy, r_area[j], r_cx[j], r_cy[j],
                                 p_kind, p_class, p_label, p_blob, p_count, p_uv, p_box)
                seen[ci, nseen[ci]] = np_
                nseen[ci] += 1
                np_ += 1
        for q in range(no):
            j = order[q]
            i = r_lab[j]
            if not split[j]:
                b = blob_ids[cl_b[j, 0]]
                _add_region_part(np_, ci, i, b, st, ox, oy, r_area[j], r_cx[j], r_cy[j],
                                 p_kind, p_class, p_label, p_blob, p_count, p_uv, p_box)
                uv[b, 0] = p_uv[np_, 0]
                uv[b, 1] = p_uv[np_, 1]
                count[b] = p_count[np_]
                assigned[b] = np_
                seen[ci, nseen[ci]] = np_
                nseen[ci] += 1
                np_ += 1
                continue
            # the region's pixels in raster order (np.nonzero's), roi px
            bx, by = st[i, 0], st[i, 1]
            npx = st[i, 4]
            xs = np.empty(npx, np.int64)
            ys = np.empty(npx, np.int64)
            t = 0
            for yy in range(by, by + st[i, 3]):
                for xx in range(bx, bx + st[i, 2]):
                    if comp[yy, xx] == i:
                        xs[t] = xx + ox
                        ys[t] = yy + oy
                        t += 1
            bs = np.empty(cl_n[j], np.int64)
            for k in range(cl_n[j]):
                bs[k] = blob_ids[cl_b[j, k]]
            lab, ok = _kmeans(xs, ys, x0, y0, bs, pred, iters)
            kk = bs.shape[0]
            keep = -1
            if ok:
                for k in range(kk):
                    nk = 0
                    for t in range(npx):
                        nk += lab[t] == k
                    if nk < 0.6 * usual[bs[k]]:
                        # a split must give each blob a plausible share of its usual size
                        keep = bs[0]
                        dk = math.sqrt((r_cx[j] - pred[keep, 0]) ** 2 + (r_cy[j] - pred[keep, 1]) ** 2)
                        for k2 in range(1, kk):
                            b2 = bs[k2]
                            d2 = math.sqrt((r_cx[j] - pred[b2, 0]) ** 2 + (r_cy[j] - pred[b2, 1]) ** 2)
                            if d2 < dk:
                                keep, dk = b2, d2
                        break
            if not ok:
                flags[nf, 0] = FLAG_MERGED
                for k in range(kk):
                    flags[nf, 1 + k] = bs[k]
                nf += 1
                _add_region_part(np_, ci, i, np.int64(-1), st, ox, oy, r_area[j], r_cx[j], r_cy[j],
                                 p_kind, p_class, p_label, p_blob, p_count, p_uv, p_box)
                seen[ci, nseen[ci]] = np_
                nseen[ci] += 1
                np_ += 1
                continue
            if keep >= 0:
                # the whole region to the nearest, its centroid as the mean of its pixels
                _add_region_part(np_, ci, i, keep, st, ox, oy, r_area[j], r_cx[j], r_cy[j],
                                 p_kind, p_class, p_label, p_blob, p_count, p_uv, p_box)
                sx = 0
                sy = 0
                for t in range(npx):
                    sx += xs[t] + x0
                    sy += ys[t] + y0
                p_uv[np_, 0] = np.float64(sx) / npx
                p_uv[np_, 1] = np.float64(sy) / npx
                uv[keep, 0] = p_uv[np_, 0]
                uv[keep, 1] = p_uv[np_, 1]
                count[keep] = p_count[np_]
                assigned[keep] = np_
                seen[ci, nseen[ci]] = np_
                nseen[ci] += 1
                np_ += 1
                continue
            # shares: keep the region's pixels and their clusters
            off = pix_n
            for t in range(npx):
                pix_x[off + t] = xs[t]
                pix_y[off + t] = ys[t]
                pix_c[off + t] = lab[t]
            pix_n += npx
            for k in range(kk):
                b = bs[k]
                n = 0
                sx = 0
                sy = 0
                bx0, by0, bx1, by1 = 1 << 30, 1 << 30, -1, -1
                for t in range(npx):
                    if lab[t] == k:
                        n += 1
                        sx += xs[t] + x0
                        sy += ys[t] + y0
                        bx0 = xs[t] if xs[t] < bx0 else bx0
                        bx1 = xs[t] + 1 if xs[t] + 1 > bx1 else bx1
                        by0 = ys[t] if ys[t] < by0 else by0
                        by1 = ys[t] + 1 if ys[t] + 1 > by1 else by1
                if n == 0:
                    continue
                p_kind[np_] = 1
                p_class[np_] = ci
                p_label[np_] = k
                p_blob[np_] = b
                p_count[np_] = n
                p_uv[np_, 0] = np.float64(sx) / n
                p_uv[np_, 1] = np.float64(sy) / n
                p_box[np_, 0], p_box[np_, 1], p_box[np_, 2], p_box[np_, 3] = bx0, by0, bx1, by1
                p_pix[np_, 0] = off
                p_pix[np_, 1] = npx
                uv[b, 0] = p_uv[np_, 0]
                uv[b, 1] = p_uv[np_, 1]
                count[b] = n
                assigned[b] = np_
                seen[ci, nseen[ci]] = np_
                nseen[ci] += 1
                np_ += 1

    # tracking failure: an implausible jump from the prediction
    for b in (ids[I_HEAD], ids[I_LH], ids[I_RH], ids[I_LF], ids[I_RF]):
        du = uv[b, 0] - pred[b, 0]
        dv = uv[b, 1] - pred[b, 1]
        if math.sqrt(du * du + dv * dv) > params[P_JUMP]:  # NaN: not both known
            flags[nf, 0] = FLAG_JUMP
            flags[nf, 1] = b
            nf += 1
            uv[b, 0] = np.nan
            uv[b, 1] = np.nan
            count[b] = 0
            assigned[b] = -1

    roi_h, roi_w = ry1 - ry0, rx1 - rx0
    cuff_of = (ids[I_LH], ids[I_RH], ids[I_LF], ids[I_RF])
    cuffs_uv = np.empty((4, 2))
    for k in range(4):
        cuffs_uv[k, 0] = cuffs_uv[k, 1] = np.nan
    cuffs_count = np.zeros(4, np.int64)
    for k in range(4):
        b = cuff_of[k]
        p = assigned[b]
        if math.isfinite(uv[b, 0]) and p >= 0:
            _part_cuff(p, cls, rx0, ry0, roi_w, roi_h, comps[p_class[p]], comp_ox[p_class[p]], comp_oy[p_class[p]],
                       p_kind, p_label, p_box, p_pix, pix_x, pix_y, pix_c, p_cuff,
                       ids[I_SHIRT] if p_class[p] == 0 else ids[I_TROUSERS], span_lo, span_hi, x0, y0,
                       p_uv, params[P_CUFF_SIDE], params[P_CUFF_AXIS2])
            if p_cuff[p, 0] > 0:
                cuffs_uv[k, 0] = (p_cuff[p, 1] + 0.5) / scale - 0.5
                cuffs_uv[k, 1] = (p_cuff[p, 2] + 0.5) / scale - 0.5
            cuffs_count[k] = np.int64(p_cuff[p, 0])

    # state: velocity, previous centroid, usual pixel counts (Track2D._update_state)
    for b in range(nb):
        u, v = uv[b, 0], uv[b, 1]
        if math.isfinite(u):
            pu, pv = prev[b, 0], prev[b, 1]
            vel[b, 0] = 0.5 * vel[b, 0] + 0.5 * (u - pu if math.isfinite(pu) else 0.0)
            vel[b, 1] = 0.5 * vel[b, 1] + 0.5 * (v - pv if math.isfinite(pv) else 0.0)
            prev[b, 0] = u
            prev[b, 1] = v
        else:
            vel[b, 0] = 0.0
            vel[b, 1] = 0.0
            prev[b, 0] = np.nan
            prev[b, 1] = np.nan
        if count[b] > 0:
            usual[b] = 0.8 * usual[b] + 0.2 * count[b] if math.isfinite(usual[b]) else np.float64(count[b])

    rel = np.zeros(nb)
    for b in range(nb):
        if count[b] >= n_min:
            rel[b] = 1.0 - n_min / (np.float64(count[b]) + 1.0)
    uv_full = np.empty((nb, 2))
    for b in range(nb):
        uv_full[b, 0] = (uv[b, 0] + 0.5) / scale - 0.5
        uv_full[b, 1] = (uv[b, 1] + 0.5) / scale - 0.5
    hands = _candidates(seen[0, : nseen[0]], ids[I_HEAD], ids[I_SHIRT], n_min, scale,
                        cls, rx0, ry0, roi_w, roi_h, comps[0], comp_ox[0], comp_oy[0],
                        p_kind, p_label, p_blob, p_count, p_uv, p_box, p_pix, pix_x, pix_y, pix_c, p_cuff,
                        span_lo, span_hi, x0, y0, params[P_CUFF_SIDE], params[P_CUFF_AXIS2])
    feet = _candidates(seen[1, : nseen[1]], np.int64(-1), ids[I_TROUSERS], n_min, scale,
                       cls, rx0, ry0, roi_w, roi_h, comps[1], comp_ox[1], comp_oy[1],
                       p_kind, p_label, p_blob, p_count, p_uv, p_box, p_pix, pix_x, pix_y, pix_c, p_cuff,
                       span_lo, span_hi, x0, y0, params[P_CUFF_SIDE], params[P_CUFF_AXIS2])
    fl = np.empty((nf, 4), np.int64)
    for i in range(nf):
        for c in range(4):
            fl[i, c] = flags[i, c]
    return uv_full, count, rel, fl, cuffs_uv, cuffs_count, hands, feet


@_jit
def track_frame(image, factor, int_w, int_h, last, margin, edge,
                model, pixels, model_w, use_pre, shadow, lo, hi, tol2, open_px, gap, table, bits, remap, use_remap,
                floor, near, near_r2, unshaded, prior, prev, vel, usual, params, ids, span_lo, span_hi, trunk_lo, trunk_hi):
    """Track2D.process of one frame on the numba path: find_body in the window around the
    last rectangle, or the whole frame (Track2D._find_body's rules), then track_view.

    image, factor and the arguments from model to unshaded: find_body's; int_w, int_h:
    the internal size; last : (4,) int64 the last rectangle (x1 <= 0: none); margin : the
    window's margin (< 0: always the whole frame); edge : Track2D._edge. The arguments
    from prior on: track_view's.

    Returns (found, windowed, rect (4,) int64 internal px, track_view's result); found
    False: no person (the rest is placeholders).
    """
    found = False
    windowed = False
    cls = np.zeros((0, 0), np.int8)
    ax0, ay0, ax1, ay1 = np.int64(0), np.int64(0), np.int64(0), np.int64(0)
    if last[2] > 0 and margin >= 0:
        wx0 = last[0] - margin if last[0] > margin else np.int64(0)
        wy0 = last[1] - margin if last[1] > margin else np.int64(0)
        wx1 = last[2] + margin if last[2] + margin < int_w else int_w
        wy1 = last[3] + margin if last[3] + margin < int_h else int_h
        if not (wx0 == 0 and wy0 == 0 and wx1 == int_w and wy1 == int_h):
            cls, r, _ = find_body(image, factor, wx0, wy0, wx1, wy1, model, pixels, model_w, use_pre, shadow,
                                  lo, hi, tol2, open_px, gap, table, bits, remap, use_remap, floor, near, near_r2,
                                  unshaded)
            if r[2] != 0:
                ax0, ay0, ax1, ay1 = r[0] + wx0, r[1] + wy0, r[2] + wx0, r[3] + wy0
                # the window stands for the whole frame unless the rectangle comes within
                # ``edge`` of an inner edge of it
                found = not ((wx0 > 0 and ax0 - wx0 <= edge) or (wy0 > 0 and ay0 - wy0 <= edge)
                             or (wx1 < int_w and wx1 - ax1 <= edge) or (wy1 < int_h and wy1 - ay1 <= edge))
                windowed = found
    if not found:
        cls, r, _ = find_body(image, factor, np.int64(0), np.int64(0), int_w, int_h, model, pixels, model_w,
                              use_pre, shadow, lo, hi, tol2, open_px, gap, table, bits, remap, use_remap, floor, near,
                              near_r2, unshaded)
        found = r[2] != 0
        ax0, ay0, ax1, ay1 = r[0], r[1], r[2], r[3]
    rect = np.empty(4, np.int64)
    rect[0], rect[1], rect[2], rect[3] = ax0, ay0, ax1, ay1
    if not found:
        nb = prev.shape[0]
        e2 = np.empty((0, 2))
        e1 = np.empty(0, np.int64)
        empty = (e2, e1, e2, e1, e1)
        return False, False, rect, (e2, e1, np.empty(0), np.empty((0, 4), np.int64), e2, e1, empty, empty)
    out = track_view(cls, np.int64(0), np.int64(0), ax1 - ax0, ay1 - ay0, rect, prior, prev, vel, usual, params,
                     ids, span_lo, span_hi, trunk_lo, trunk_hi)
    return True, windowed, rect, out


@_helper
def _add_region_part(p, ci, i, blob, st, ox, oy, area, cx, cy,
                     p_kind, p_class, p_label, p_blob, p_count, p_uv, p_box):
    """Part p: region label i (box from its stats, roi px) given to ``blob``."""
    p_kind[p] = 0
    p_class[p] = ci
    p_label[p] = i
    p_blob[p] = blob
    p_count[p] = st[i, 4]
    p_uv[p, 0] = cx
    p_uv[p, 1] = cy
    p_box[p, 0] = st[i, 0] + ox
    p_box[p, 1] = st[i, 1] + oy
    p_box[p, 2] = st[i, 0] + ox + st[i, 2]
    p_box[p, 3] = st[i, 1] + oy + st[i, 3]


@_helper
def _kmeans(xs, ys, x0, y0, bs, pred, iters):
    """Track2D._split: k-means of one region's pixels (roi px xs, ys; points at internal
    px xs + x0, ys + y0) into blobs ``bs``, seeded at their predictions. Returns (the
    cluster of each pixel, False when the centres end closer than 2 px)."""
    k = bs.shape[0]
    n = xs.shape[0]
    X = np.empty(n)
    Y = np.empty(n)
    for t in range(n):
        X[t] = np.float64(xs[t] + x0)
        Y[t] = np.float64(ys[t] + y0)
    cx = np.empty(k)
    cy = np.empty(k)
    for c in range(k):
        cx[c] = pred[bs[c], 0]
        cy[c] = pred[bs[c], 1]
    lab = np.zeros(n, np.int64)
    new = np.zeros(n, np.int64)
    have = False
    for _ in range(iters):
        for t in range(n):
            best = 0
            db = (X[t] - cx[0]) ** 2 + (Y[t] - cy[0]) ** 2
            for c in range(1, k):
                d = (X[t] - cx[c]) ** 2 + (Y[t] - cy[c]) ** 2
                if d < db:
                    best, db = c, d
            new[t] = best
        if have:
            same = True
            for t in range(n):
                if new[t] != lab[t]:
                    same = False
                    break
            if same:
                break
        for t in range(n):
            lab[t] = new[t]
        have = True
        for c in range(k):
            m = 0
            sx = 0.0
            sy = 0.0
            for t in range(n):
                if lab[t] == c:
                    m += 1
                    sx += X[t]
                    sy += Y[t]
            if m:
                cx[c] = sx / m
                cy[c] = sy / m
    sep = np.inf
    for i in range(k):
        for j in range(i + 1, k):
            d = math.hypot(cx[i] - cx[j], cy[i] - cy[j])
            sep = d if d < sep else sep
    return lab, not sep < 2.0


@_helper
def _heuristic_labels(blob_ids, claimed, free, r_cx, r_cy, rect, ids):
    """Track2D's _heuristic_labels for the unclaimed blobs and the regions ``free``.
    Returns (blob, index into free) pairs, in the order the numpy path assigns them."""
    out_b = np.empty(3, np.int64)
    out_j = np.empty(3, np.int64)
    no = 0
    nfree = free.shape[0]
    left = np.empty(nfree, np.int64)
    nl = nfree
    for q in range(nfree):
        left[q] = q
    head = ids[I_HEAD]
    want_head = False
    nside = 0
    for a in range(blob_ids.shape[0]):
        if not claimed[a]:
            if blob_ids[a] == head:
                want_head = True
            else:
                nside += 1
    if want_head and nl:
        best = 0
        for q in range(1, nl):
            if r_cy[free[left[q]]] < r_cy[free[left[best]]]:
                best = q
        out_b[no] = head
        out_j[no] = left[best]
        no += 1
        for q in range(best, nl - 1):
            left[q] = left[q + 1]
        nl -= 1
    if nside == 0 or nl == 0:
        return out_b[:no], out_j[:no]
    # left sorted by column, stable
    for q in range(1, nl):
        v = left[q]
        p = q
        while p > 0 and r_cx[free[left[p - 1]]] > r_cx[free[v]]:
            left[p] = left[p - 1]
            p -= 1
        left[p] = v
    for pair in range(2):
        lb = ids[I_LH] if pair == 0 else ids[I_LF]
        rb = ids[I_RH] if pair == 0 else ids[I_RF]
        want = np.empty(2, np.int64)
        nw = 0
        for bb in (lb, rb):
            for a in range(blob_ids.shape[0]):
                if blob_ids[a] == bb and not claimed[a] and bb != head:
                    want[nw] = bb
                    nw += 1
        if nw == 0:
            continue
        if nw == 2 and nl >= 2:
            out_b[no] = rb  # the subject's right = image left for a subject facing us
            out_j[no] = left[0]
            no += 1
            out_b[no] = lb
            out_j[no] = left[nl - 1]
            no += 1
        elif nl >= 1:
            j = left[0]
            nearer_right = r_cx[free[j]] > (rect[0] + rect[2]) / 2
            if (want[0] == lb) == nearer_right:
                out_b[no] = want[0]
                out_j[no] = j
                no += 1
    return out_b[:no], out_j[:no]


@_helper
def _part_cuff(p, cls, rx0, ry0, roi_w, roi_h, comp, ox, oy, p_kind, p_label, p_box, p_pix,
               pix_x, pix_y, pix_c, p_cuff, klass, span_lo, span_hi, x0, y0, p_uv, min_side, axis2):
    """Track2D._cuff of part p into p_cuff[p] (count, u, v internal px), once; min_side:
    Track2DConfig.cuff_min_side, axis2: cuff_axis_ratio squared (0 = off)."""
    if p_cuff[p, 0] >= 0:
        return
    r = span_lo.shape[0] // 2
    wx0 = p_box[p, 0] - r if p_box[p, 0] > r else 0
    wy0 = p_box[p, 1] - r if p_box[p, 1] > r else 0
    wx1 = p_box[p, 2] + r if p_box[p, 2] + r < roi_w else roi_w
    wy1 = p_box[p, 3] + r if p_box[p, 3] + r < roi_h else roi_h
    if p_kind[p] == 0:
        labels, label, lox, loy = comp, p_label[p], ox, oy
    else:  # a share: its pixels as a label image of the window
        labels = np.zeros((wy1 - wy0, wx1 - wx0), np.int64)
        off, n = p_pix[p, 0], p_pix[p, 1]
        for t in range(off, off + n):
            if pix_c[t] == p_label[p]:
                labels[pix_y[t] - wy0, pix_x[t] - wx0] = 1
        label, lox, loy = np.int64(1), wx0, wy0
    n, mu, mv, side = ring_mean(labels, label, lox, loy, wx0, wy0, wx1, wy1, cls, rx0, ry0, klass, span_lo, span_hi,
                                p_uv[p, 0] - x0, p_uv[p, 1] - y0, axis2)
    if n >= 2 and side >= min_side:
        p_cuff[p, 0] = n
        p_cuff[p, 1] = mu + x0
        p_cuff[p, 2] = mv + y0
    else:
        p_cuff[p, 0] = 0


@_helper
def _candidates(seen, exclude, klass, n_min, scale, cls, rx0, ry0, roi_w, roi_h, comp, ox, oy,
                p_kind, p_label, p_blob, p_count, p_uv, p_box, p_pix, pix_x, pix_y, pix_c, p_cuff,
                span_lo, span_hi, x0, y0, min_side, axis2):
    """Track2D._candidates: the largest four parts of n_min pixels or more (ties in the
    order seen) other than ``exclude``'s, with their cuff points (class ``klass``)."""
    keep = np.empty(seen.shape[0], np.int64)
    n = 0
    for q in range(seen.shape[0]):
        p = seen[q]
        if p_blob[p] != exclude and p_count[p] >= n_min:
            # stable insertion by decreasing count
            t = n
            while t > 0 and p_count[keep[t - 1]] < p_count[p]:
                keep[t] = keep[t - 1]
                t -= 1
            keep[t] = p
            n += 1
    n = n if n < 4 else 4
    uv = np.empty((n, 2))
    cnt = np.empty(n, np.int64)
    cuv = np.empty((n, 2))
    ccnt = np.empty(n, np.int64)
    lab = np.empty(n, np.int64)
    for q in range(n):
        p = keep[q]
        uv[q, 0] = (p_uv[p, 0] + 0.5) / scale - 0.5
        uv[q, 1] = (p_uv[p, 1] + 0.5) / scale - 0.5
        cnt[q] = p_count[p]
        lab[q] = p_blob[p]
        _part_cuff(p, cls, rx0, ry0, roi_w, roi_h, comp, ox, oy, p_kind, p_label, p_box, p_pix,
                   pix_x, pix_y, pix_c, p_cuff, klass, span_lo, span_hi, x0, y0, p_uv, min_side, axis2)
        if p_cuff[p, 0] > 0:
            cuv[q, 0] = (p_cuff[p, 1] + 0.5) / scale - 0.5
            cuv[q, 1] = (p_cuff[p, 2] + 0.5) / scale - 0.5
        else:
            cuv[q, 0] = np.nan
            cuv[q, 1] = np.nan
        ccnt[q] = np.int64(p_cuff[p, 0])
    return uv, cnt, cuv, ccnt, lab
