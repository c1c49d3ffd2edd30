"""One-level Haar DWT and the 9 per-rectangle DWT moment features (paper eqs. 10-12).

Both functions match :func:`tikernels.reference.haar_dwt` /
:func:`tikernels.reference.dwt_moments` (``pywt.dwt2(x, "haar",
mode="symmetric")``; an odd side repeats its last sample).

For a 2x2 block ``a b / c d`` of the (edge-extended) image, two times each
Haar coefficient is a small integer::

    2 LL = a + b + c + d        2 LH = a + b - c - d      (pywt cH)
    2 HL = a - b + c - d        2 HH = a - b - c + d      (pywt cV, cD)

so :func:`haar_dwt` writes the exact values (``integer * 0.5``; PyWavelets
agrees to ~1e-13) and :func:`dwt_moments` never materialises the sub-bands:
it sums the integer powers ``v, v**2, v**3, |v|, |v|**3`` of ``v = 2 *
coefficient`` exactly in int64 (|v| <= 510, so ``sum |v|**3`` fits for any
image with fewer than 7e10 sub-band samples) and derives the central moments
of the coefficients and of their magnitudes from those sums.
Integer sums make the result independent of the thread count and of the
order of work: it is bit-for-bit deterministic.
"""

# No ``from __future__ import annotations``: Taichi reads the kernels' annotations as objects.
import functools
import numbers
import types

import numpy as np

from ._runtime import LOCK, launch, runtime_info, ti_module
from ._validate import as_u8_image

__all__ = ["haar_dwt", "dwt_moments"]

#: Target sub-band samples per work item of :func:`dwt_moments` (whole band rows are
#: grouped until they reach about this many samples).  Small enough that one large
#: rectangle splits into many items, large enough that the per-item cost (a binary
#: search and 9 int64 stores) stays negligible.
_GRAIN = 512

#: Taichi 1.7.4 cuts a top-level CPU range-for into ``cpu_max_num_threads`` chunks of
#: ``max(ceil(n / threads), 512)`` iterations (pass ``make_cpu_multithreaded_range_for``),
#: so a loop over 240 band rows or 150 work items would run on one thread.  Our work
#: loops therefore run over ``threads * stride`` slots, ``stride = max(512, per)``,
#: ``per = ceil(n / threads)``, and slot ``s`` takes item ``(s // stride) * per + s %
#: stride`` when ``s % stride < per``: each of Taichi's chunks gets ``per`` consecutive
#: items.  The map is one-to-one onto the items whatever Taichi's chunking, so only
#: speed depends on this.
_MIN_CHUNK = 512

_HEAD = 1  # header rows of the dwt_moments work buffer

_RUN = 8192  # band samples summed in i32 before widening: 8192 * 510**2 < 2**31

_MAX_PIXELS = 2**31 - 1  # kernels index the flattened image with i32


def _as_image(image):
    img = as_u8_image(image)
    if img.size > _MAX_PIXELS:
        raise ValueError(f"image has {img.size} pixels, got shape {img.shape}; at most 2**31 - 1 are supported")
    return img


def _kernels():
    with LOCK:  # build once even when first called from many threads
        return _build_kernels()


@functools.lru_cache(maxsize=None)
def _build_kernels():
    ti = ti_module()
    threads = runtime_info().num_threads  # fixed for the process: one runtime
    u8_1d = ti.types.ndarray(dtype=ti.u8, ndim=1)
    i64_2d = ti.types.ndarray(dtype=ti.i64, ndim=2)
    f64_1d = ti.types.ndarray(dtype=ti.f64, ndim=1)
    # Images and DWT planes are passed flattened (1-D) and indexed by hand: with 2-D/3-D
    # ndarray arguments Taichi recomputed the strided address per access and the
    # stores ran 2-3x slower.

    @ti.func
    def slot_item(s, per, stride):
        k = s // stride
        j = s - k * stride
        return ti.select(j < per, k * per + j, -1)

    @ti.func
    def details(a, b, c, d):
        # 2*LH, 2*HL, 2*HH of the block (a b / c d), as i32.
        p = a + b
        q = c + d
        m = a - b
        n = c - d
        return ti.Vector([p - q, m + n, m - n])

    @ti.func
    def central(s1, s2, s3, cnt):
        # Mean, 2nd and 3rd central moment of c = v / 2 from the exact int64 sums of the
        # integers v, v**2, v**3 over cnt samples.  Shift by the integer K nearest the mean
        # of v, exactly in int64 (T1 = sum(v-K), T2 = sum((v-K)**2), T3 = sum((v-K)**3);
        # every term is below 2**63 for images under ~1e10 pixels).  Then f = T1/n is in
        # (-1/2, 1/2] and, v being integers, var(v) >= |f|(1-|f|) >= f**2: the subtraction
        # e2 - f**2 loses at most ~2 bits, where S2/n - (S1/n)**2 would cancel
        # catastrophically (11 digits for HH = 255 +- one sample in full HD).  e3's
        # rounding error is a few eps * max(|m3|, m2**1.5).
        nf = ti.cast(cnt, ti.f64)
        kk = (2 * s1 + cnt) // (2 * cnt)  # floor(S1/n + 1/2)
        t1 = s1 - cnt * kk
        t2 = s2 - 2 * kk * s1 + cnt * kk * kk
        t3 = s3 - 3 * kk * s2 + 3 * kk * kk * s1 - cnt * kk * kk * kk
        f = ti.cast(t1, ti.f64) / nf
        e2 = ti.cast(t2, ti.f64) / nf
        e3 = ti.cast(t3, ti.f64) / nf
        mean = ti.cast(s1, ti.f64) / (2.0 * nf)  # eq. 10 (v = 2 * coefficient)
        m2 = (e2 - f * f) * 0.25  # eq. 11
        m3 = (e3 - f * (3.0 * e2 - 2.0 * f * f)) * 0.125  # eq. 12
        return ti.Vector([mean, m2, m3])

    @ti.kernel
    def dwt(img: u8_1d, out: f64_1d, h: ti.i32, w: ti.i32):
        # out = (LL, LH, HL, HH) planes of (hb, wb), flattened.
        hb = (h + 1) // 2
        wb = (w + 1) // 2
        plane = hb * wb
        per = (hb + threads - 1) // threads
        stride = ti.max(per, _MIN_CHUNK)
        for s in range(threads * stride):
            i = slot_item(s, per, stride)
            if 0 <= i < hb:
                r0 = 2 * i * w
                r1 = ti.min(2 * i + 1, h - 1) * w  # odd H: repeat the last row
                o = i * wb
                for j in range(wb):
                    x0 = 2 * j
                    x1 = x0 + 1
                    if x1 == w:  # odd W: repeat the last column
                        x1 = x0
                    a = ti.cast(img[r0 + x0], ti.i32)
                    b = ti.cast(img[r0 + x1], ti.i32)
                    c = ti.cast(img[r1 + x0], ti.i32)
                    d = ti.cast(img[r1 + x1], ti.i32)
                    p = a + b
                    q = c + d
                    m = a - b
                    n = c - d
                    out[o + j] = ti.cast(p + q, ti.f64) * 0.5
                    out[plane + o + j] = ti.cast(p - q, ti.f64) * 0.5
                    out[2 * plane + o + j] = ti.cast(m + n, ti.f64) * 0.5
                    out[3 * plane + o + j] = ti.cast(m - n, ti.f64) * 0.5

    @ti.kernel
    def moments(img: u8_1d, buf: i64_2d):
        # buf row 0: [h, w, n_rects, n_items (0 until pass 0), overflow flag].
        # Rows _HEAD + i: rectangle i, given as [x, y, w, h], rewritten by pass 0 as
        # the sub-band descriptor [r0, c0, hb, wb, rows_per_item, first_item,
        # end_item] and by pass 2 as the 18 float64 results (bit_cast: a separate
        # output argument would cost ~25-50 us a call, more than passes 0 and 2).
        # Rows _HEAD + n_rects + t: the 15 int64 power sums of work item t (at most
        # sum(hb) items, which sizes buf).
        h = ti.cast(buf[0, 0], ti.i32)
        w = ti.cast(buf[0, 1], ti.i32)
        n_rects = ti.cast(buf[0, 2], ti.i32)
        # Pass 0 (serial): sub-band rectangles (reference.band_rect) and work items,
        # whole band rows of about _GRAIN samples each.
        ti.loop_config(serialize=True)
        for i in range(_HEAD, _HEAD + n_rects):
            x = buf[i, 0]
            y = buf[i, 1]
            r0 = y // 2
            c0 = x // 2
            hb = (y + buf[i, 3] + 1) // 2 - r0
            wb = (x + buf[i, 2] + 1) // 2 - c0
            g = ti.max(1, _GRAIN // wb)
            first = buf[0, 3]  # items so far (0 from the host)
            buf[0, 3] = first + (hb + g - 1) // g
            buf[i, 0] = r0
            buf[i, 1] = c0
            buf[i, 2] = hb
            buf[i, 3] = wb
            buf[i, 4] = g
            buf[i, 5] = first
            buf[i, 6] = buf[0, 3]
        n_items = ti.cast(buf[0, 3], ti.i32)
        if _HEAD + n_rects + n_items > buf.shape[0]:  # cannot happen (see dwt_moments)
            buf[0, 4] = 1
            n_items = 0
        per = (n_items + threads - 1) // threads
        stride = ti.max(per, _MIN_CHUNK)
        # Pass 1 (parallel): the 9 power sums of each work item.
        for s in range(threads * stride):
            t = slot_item(s, per, stride)
            if 0 <= t < n_items:
                lo = _HEAD  # descriptor row of the last rectangle starting at or before t
                hi = _HEAD + n_rects - 1
                while lo < hi:
                    mid = (lo + hi + 1) // 2
                    if buf[mid, 5] <= t:
                        lo = mid
                    else:
                        hi = mid - 1
                r0 = ti.cast(buf[lo, 0], ti.i32)
                c0 = ti.cast(buf[lo, 1], ti.i32)
                g = ti.cast(buf[lo, 4], ti.i32)
                ra = r0 + (t - ti.cast(buf[lo, 5], ti.i32)) * g
                rb = ti.min(ra + g, r0 + ti.cast(buf[lo, 2], ti.i32))
                c1 = c0 + ti.cast(buf[lo, 3], ti.i32)
                c1_full = ti.min(c1, w // 2)  # band columns with two image columns
                # acc: per band sum v, v**2, v**3, |v|, |v|**3 (5 * band + k)
                acc = ti.Vector.zero(ti.i64, 15)
                for br in range(ra, rb):
                    y0 = 2 * br * w
                    y1 = ti.min(2 * br + 1, h - 1) * w  # odd H: repeat the last row
                    # Sum v, v**2 and |v| in i32 over runs of <= _RUN samples (|v| <= 510:
                    # _RUN * 510**2 < 2**31), v**3 and |v|**3 (< 2**27 each) straight into
                    # i64: ~25% faster than all sums in i64.
                    for run in range((c1_full - c0 + _RUN - 1) // _RUN):
                        lo_sums = ti.Vector.zero(ti.i32, 9)
                        cs = c0 + run * _RUN
                        for bc in range(cs, ti.min(cs + _RUN, c1_full)):
                            x = 2 * bc
                            v = details(
                                ti.cast(img[y0 + x], ti.i32), ti.cast(img[y0 + x + 1], ti.i32),
                                ti.cast(img[y1 + x], ti.i32), ti.cast(img[y1 + x + 1], ti.i32),
                            )
                            v2 = v * v
                            a = ti.abs(v)
                            for z in ti.static(range(3)):
                                lo_sums[3 * z] += v[z]
                                lo_sums[3 * z + 1] += v2[z]
                                lo_sums[3 * z + 2] += a[z]
                                acc[5 * z + 2] += ti.cast(v2[z] * v[z], ti.i64)
                                acc[5 * z + 4] += ti.cast(v2[z] * a[z], ti.i64)
                        for z in ti.static(range(3)):
                            acc[5 * z] += ti.cast(lo_sums[3 * z], ti.i64)
                            acc[5 * z + 1] += ti.cast(lo_sums[3 * z + 1], ti.i64)
                            acc[5 * z + 3] += ti.cast(lo_sums[3 * z + 2], ti.i64)
                    if c1 > c1_full:  # odd W: the last band column repeats the last column
                        a = ti.cast(img[y0 + w - 1], ti.i32)
                        c = ti.cast(img[y1 + w - 1], ti.i32)
                        v = details(a, a, c, c)
                        for z in ti.static(range(3)):
                            av = ti.abs(v[z])
                            acc[5 * z] += ti.cast(v[z], ti.i64)
                            acc[5 * z + 1] += ti.cast(v[z] * v[z], ti.i64)
                            acc[5 * z + 2] += ti.cast(v[z] * v[z] * v[z], ti.i64)
                            acc[5 * z + 3] += ti.cast(av, ti.i64)
                            acc[5 * z + 4] += ti.cast(av * av * av, ti.i64)
                for z in ti.static(range(15)):
                    buf[_HEAD + n_rects + t, z] = acc[z]
        # Pass 2 (serial): per rectangle, add its items' sums (in item order, so the
        # result does not depend on the thread count) and finish.  ~100 ns a rectangle:
        # cheaper on the launching thread than a thread-pool dispatch (~10-30 us).
        ti.loop_config(serialize=True)
        for i in range(_HEAD, _HEAD + n_rects):
            tot = ti.Vector.zero(ti.i64, 15)
            for t in range(ti.cast(buf[i, 5], ti.i32), ti.cast(buf[i, 6], ti.i32)):
                for z in ti.static(range(15)):
                    tot[z] += buf[_HEAD + n_rects + t, z]
            cnt = buf[i, 2] * buf[i, 3]
            for c in range(6):  # band z = c % 3 of v (c < 3) or of |v|; one call site: less to compile
                z = c % 3
                a = c // 3  # sums of v, v**2, v**3 at 5 z + 0, 1, 2; of |v|, |v|**3 at 5 z + 3, 4
                m = central(tot[5 * z + 3 * a], tot[5 * z + 1], tot[5 * z + 2 + 2 * a], cnt)
                for q in ti.static(range(3)):
                    buf[i, 9 * a + 3 * z + q] = ti.bit_cast(m[q], ti.i64)

    return types.SimpleNamespace(dwt=dwt, moments=moments)


def haar_dwt(image):
    """One-level 2-D Haar DWT of a grey image, as ``pywt.dwt2(image, "haar", mode="symmetric")``.

    Parameters
    ----------
    image : (H, W) array_like of uint8
        Grey image (other dtypes are accepted when losslessly convertible).

    Returns
    -------
    LL, LH, HL, HH : (ceil(H / 2), ceil(W / 2)) float64 arrays
        Approximation, horizontal detail (pywt ``cH``), vertical detail
        (``cV``) and diagonal detail (``cD``).  An odd side is extended by
        repeating its last sample.  The four arrays are C-contiguous views of
        one freshly allocated ``(4, ceil(H/2), ceil(W/2))`` block.

    Examples
    --------
    >>> import numpy as np
    >>> ll, lh, hl, hh = haar_dwt(np.array([[4, 2], [0, 0]], np.uint8))
    >>> float(ll[0, 0]), float(lh[0, 0]), float(hl[0, 0]), float(hh[0, 0])
    (3.0, 3.0, 1.0, 1.0)
    """
    img = _as_image(image)
    h, w = img.shape
    out = np.empty((4, (h + 1) // 2, (w + 1) // 2), np.float64)
    launch(_kernels().dwt, img.reshape(-1), out.reshape(-1), h, w)
    return out[0], out[1], out[2], out[3]


def _as_rects(rects, shape) -> np.ndarray:
    """Validate ``rects`` as an (N, 4) array of integer (x, y, w, h) inside ``shape``; return int64.

    >>> _as_rects([(0, 0, 3, 2)], (2, 3)).tolist()
    [[0, 0, 3, 2]]
    >>> _as_rects([(0, 0, 3, 2), (2, 1, 2, 1)], (2, 3))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: rects[1] = (x=2, y=1, w=2, h=1) is not a non-empty rectangle inside the 3x2 image; ...
    """
    accepted = "an (N, 4) integer array of (x, y, w, h)"
    if isinstance(rects, (str, bytes, numbers.Number)) or rects is None:
        raise TypeError(f"rects must be {accepted}, got {type(rects).__name__}")
    try:
        arr = np.asarray(rects)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(f"rects must be {accepted}, got {type(rects).__name__}") from exc
    if arr.size == 0 and arr.ndim in (1, 2) and (arr.ndim == 1 or arr.shape[1] in (0, 4)):
        return np.empty((0, 4), np.int64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise ValueError(f"rects must be {accepted}, got shape {arr.shape}")
    kind = arr.dtype.kind
    if kind in "iu":
        if kind == "u":  # huge unsigned values would wrap in int64; keep them invalid
            arr_i = np.minimum(arr, np.uint64(2**62)).astype(np.int64)
        else:
            arr_i = arr.astype(np.int64, copy=False)
    elif kind == "f":
        whole = np.isfinite(arr) & (np.floor(arr) == arr)
        if not whole.all():
            i = int(np.flatnonzero(~whole.all(axis=1))[0])
            raise TypeError(
                f"rects must hold whole numbers, got dtype {arr.dtype} with rects[{i}] = {arr[i].tolist()}; "
                f"expected {accepted}"
            )
        arr_i = np.clip(arr, -(2.0**62), 2.0**62).astype(np.int64)
    else:
        raise TypeError(f"rects has unsupported dtype {arr.dtype}; expected {accepted}")
    h_img, w_img = shape
    xy, wh = arr_i[:, :2], arr_i[:, 2:]
    if kind in "iu" and arr.dtype.itemsize <= 4:  # (x + w cannot overflow int64: two reductions, faster)
        (x0, y0, w0, h0), (x1, y1) = arr_i.min(axis=0).tolist(), (xy + wh).max(axis=0).tolist()
        if w0 >= 1 and h0 >= 1 and x0 >= 0 and y0 >= 0 and x1 <= w_img and y1 <= h_img:
            return arr_i
    room = np.array((w_img, h_img)) - wh  # no overflow once wh >= 1 holds
    if wh.min() >= 1 and xy.min() >= 0 and (xy <= room).all():
        return arr_i
    i = int(np.flatnonzero(((wh < 1) | (xy < 0) | (xy > room)).any(axis=1))[0])
    xi, yi, wi, hi = arr[i].tolist()
    raise ValueError(
        f"rects[{i}] = (x={xi}, y={yi}, w={wi}, h={hi}) is not a non-empty rectangle inside the "
        f"{w_img}x{h_img} image; need w, h >= 1, x, y >= 0, x + w <= {w_img}, y + h <= {h_img}"
    )


def dwt_moments(image, rects, *, magnitudes=False):
    """Mean, 2nd and 3rd central moments of the Haar detail bands inside each rectangle.

    The paper's 9 verification features (eqs. 10-12): for each image
    rectangle, the population mean, variance and third central moment of the
    LH, HL and HH coefficients of :func:`haar_dwt` over the sub-band samples
    whose 2x2 support touches the rectangle (rows ``y // 2`` to
    ``ceil((y + h) / 2)``, columns likewise; ``reference.band_rect``).  All
    rectangles are done in one kernel launch from exact integer power sums,
    without materialising the sub-bands; the result is deterministic (the
    same bits for any thread count) and within a few ulp of the exact value
    (the 3rd moment: of ``max(|m3|, m2**1.5)``).

    Parameters
    ----------
    image : (H, W) array_like of uint8
        Grey image (other dtypes are accepted when losslessly convertible).
    rects : (N, 4) array_like of int
        Rectangles ``(x, y, w, h)`` in image pixels, each with ``w, h >= 1``
        and inside the image.  ``N = 0`` is allowed.  Float arrays are accepted
        when every value is a whole number.
    magnitudes : bool, optional
        Also return the same three moments of the coefficient magnitudes
        ``|LH|, |HL|, |HH|`` (the same launch: it sums ``|v|`` and ``|v|**3``
        alongside).

    Returns
    -------
    (N, 9) float64 ndarray, or (N, 18) with ``magnitudes``
        ``[LH mean, LH m2, LH m3, HL mean, HL m2, HL m3, HH mean, HH m2, HH m3]``
        per rectangle, then with ``magnitudes`` the same for ``|LH|, |HL|, |HH|``.

    Raises
    ------
    ValueError
        If ``rects`` is not (N, 4) or a rectangle is empty or leaves the image
        (the message names the first offending row and its values).
    TypeError
        If ``rects`` does not hold whole numbers, ``magnitudes`` is not a bool,
        or ``image`` is unsupported.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.array([[4, 2], [0, 0]], np.uint8)
    >>> dwt_moments(img, [(0, 0, 2, 2)])[0].tolist()
    [3.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    >>> img = np.array([[0, 8, 0, 8]], np.uint8)  # HL = -8, -8 (the one row is repeated)
    >>> dwt_moments(img, [(0, 0, 4, 1)], magnitudes=True)[0, [3, 12]].tolist()
    [-8.0, 8.0]
    """
    if not isinstance(magnitudes, (bool, np.bool_)):
        raise TypeError(f"magnitudes must be a bool, got {magnitudes!r}")
    img = _as_image(image)
    r = _as_rects(rects, img.shape)
    n = len(r)
    cols = 18 if magnitudes else 9
    if n == 0:
        return np.empty((0, cols), np.float64)
    # Work items (whole band rows) number at most sum(hb) <= sum(h // 2 + 1).  The
    # rest of the bookkeeping is done in the kernel: small NumPy calls cost 1-10 us each.
    buf = np.empty((_HEAD + n + n + int(r[:, 3].sum()) // 2, 18), np.int64)
    buf[0, :5] = img.shape[0], img.shape[1], n, 0, 0
    buf[_HEAD : _HEAD + n, :4] = r
    launch(_kernels().moments, img.reshape(-1), buf)
    if buf[0, 4]:
        raise RuntimeError("internal error: dwt_moments work buffer too small")
    return buf[_HEAD : _HEAD + n, :cols].view(np.float64).copy()
