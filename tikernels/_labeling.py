"""Connected-component labelling with per-component stats: run-length union-find in Taichi.

One kernel launch (a serial start, then one parallel loop whose first
iteration per thread does that thread's part of every pass) does everything.
Each pass hands out blocks of rows from a counter; a thread that runs out of
blocks waits until every block of the pass is *done* (a second counter)
before starting the next pass.  It only ever waits for blocks that running
threads have taken, so a thread the OS wakes late is not waited for: it finds
nothing left.  One parallel loop instead of three saves two thread-pool
wake-ups (~20-40 us each here): ``label`` of a 16x64 mask 101 us instead of
144, ``candidate_regions`` of one such image 241-250 us instead of 284
(medians of 3000 calls, ``/tmp`` script).  (The fused kernel's own passes
done the same way, one parallel loop for everything, gave 200 us but made
the first call of ``detect`` 60 ms slower: they keep one loop each.)  The
passes:

1. *Runs and merges*, per block of rows (blocks handed out dynamically, see
   below).  Each row is read 64 pixels at a time (8 little-endian uint64
   words turned into a 64-bit mask, SWAR), and the transitions of the mask
   (found with ``ctz``) give the runs of nonzero pixels.  Run ``k`` of row
   ``y`` gets the id ``h + y * cap + k`` (``cap = ceil(W / 2)``, the most runs
   a row can hold), so ids follow raster order with no prefix sum, and
   ``parent[id] = id``.  Then the runs of each pair of adjacent rows of the
   block are merged by a two-pointer sweep (overlapping runs, for
   8-connectivity also diagonal neighbours): the larger root goes under the
   smaller.  Those trees stay inside the block, which one thread owns, so
   plain stores do.  The boundary between two blocks is merged by whichever
   of the two threads finishes its block second, with lock-free unions: the
   larger root is linked under the smaller with ``ti.atomic_min`` and, when
   another thread got there first, the union is retried from the value it
   returned.  ``parent[x] <= x`` always holds, so concurrent finds (with path
   halving) terminate, and every component's root ends as its smallest id:
   the run holding its first pixel in raster order.
2. *Flatten*: ``parent[r] = root``; the roots of each row are counted and
   ranked, and every other run is added to its root's box and area (integer
   atomics, summed first over consecutive runs of a row with the same root).
3. *Prefix sum* (serial over rows, by the first thread there) of the root
   counts: component numbers follow raster order of first pixels; the count
   goes to ``out[0, 0]``.
4. *Output*: ``x, y, w, h, area`` of each root to ``out[1 + number]`` and,
   with ``return_labels``, the label of each run into the (zeroed) label
   image, two pixels per int64 store.

The result is deterministic: it depends on neither the thread count nor the
order in which threads happen to run.  Scratch memory (32 bytes per possible
run, ``h * (1 + ceil(W / 2))`` entries) is one ``ti.ndarray`` grown to the
largest image seen; the kernels never need recompiling for a new size.  The
stats leave through a cached NumPy buffer copied out under the launch lock.
"""

# No ``from __future__ import annotations``: Taichi reads the kernels' annotations as objects.
import functools
import numbers
import sys
import types

import numpy as np

from ._runtime import LOCK, launch, runtime_info, ti_module
from ._swar import _macro, funcs
from ._validate import as_u8_image

__all__ = ["label"]

_GRAIN = 1 << 16  # scratch entries are allocated in multiples of this
_MAX_ENTRIES = 2**31 - 1  # ids are int32
_MIN_BLOCK = 32  # rows per unit of parallel work: at least this, and
_BLOCKS_PER_THREAD = 4  # about this many units per thread (measured: 8-row blocks were 15-25% slower)
# The scratch ``runs`` is int32 x 8 per entry.  Entries 0..h-1 are the rows
# (COUNT: number of runs; OFFSET: roots in the row, then roots before it);
# entry h + y * cap + k is run k of row y: its pixels X0..X1, its union-find
# PARENT, its RANK among the roots of its row and, for a root, the running
# stats of its component: min x, max x, max y, area.
X0, X1, PARENT, RANK, SX0, SX1, SY1, AREA = range(8)
COUNT, OFFSET = range(2)


@functools.lru_cache(maxsize=None)
def _kernels(nthreads: int, min_block: int, blocks_per_thread: int, packed: bool = False) -> types.SimpleNamespace:
    """The two kernels (stats only; stats and label image), built once per process.

    ``min_block`` and ``blocks_per_thread`` are :data:`_MIN_BLOCK` and
    :data:`_BLOCKS_PER_THREAD`, parameters so that tests can make small
    images span many blocks.  With ``packed`` the mask ``words`` hold 64
    pixels each, one bit per pixel (bit k of word j: pixel ``64 j + k``), as
    the candidate kernel makes them, instead of 8 bytes (one per pixel).
    """
    if sys.byteorder != "little":  # the run scan reads pixel k of a word from its byte k
        raise RuntimeError("tikernels.label needs a little-endian machine")
    ti = ti_module()

    # Taichi 1.7 (make_cpu_multithreading_loop) cuts a parallel loop of n
    # iterations into one contiguous chunk of max(ceil(n / threads), 512)
    # iterations per thread: a 480-row loop would run on one thread.  The
    # parallel loop therefore runs over 512 * threads iterations, so every
    # thread gets a chunk, and the first iteration of each chunk takes blocks
    # of rows, in order, from a shared counter until none is left (blocks of
    # at least _MIN_BLOCK rows, about _BLOCKS_PER_THREAD per thread), pass by
    # pass.  A thread that the OS wakes late (on this 2-vCPU VM often 0.1-1 ms)
    # or holds up simply takes fewer blocks instead of keeping the other
    # waiting.  The counters (blocks taken per pass: the last row; blocks done
    # per pass, the prefix's claim and end: the row before) are in ``out``, a
    # plain int32 ndarray (a serial store and an atomic on one element of the
    # vector ndarray ``runs`` trip an assertion in Taichi 1.7.4's scalarize
    # pass and abort the process).
    niter = 512 * nthreads
    PIXELS_PER_WORD = 64 if packed else 8  # pixels per mask word
    WORDS_PER_CHUNK = 64 // PIXELS_PER_WORD  # words per 64-pixel chunk of a row

    @ti.func
    def take(out: ti.template(), h, block, counter):
        # first row of the next free block of rows, or h when none is left
        return ti.min(ti.atomic_add(out[out.shape[0] - 1, counter], 1) * block, h)

    @ti.func
    def done(out: ti.template(), counter):
        # one more block of pass `counter` finished (its stores are visible before this atomic)
        ti.atomic_add(out[out.shape[0] - 2, counter], 1)

    @ti.func
    def wait(out: ti.template(), counter, target):
        # spin until `target` blocks of pass `counter` have finished: the blocks are taken by
        # running threads, so a thread woken late is never waited for (it finds no block left)
        while ti.atomic_add(out[out.shape[0] - 2, counter], 0) < target:
            pass

    @ti.func
    def find(runs: ti.template(), x0):
        # path halving: parent only ever points at an ancestor, and each write
        # stores a node's grandparent, so no set is ever split
        x = x0
        while True:
            p = runs[x][PARENT]
            if p == x:
                break
            g = runs[p][PARENT]
            if g == p:
                x = p
                break
            runs[x][PARENT] = g
            x = g
        return x

    @ti.func
    def link(runs: ti.template(), a0, b0):
        # union of two sets no other thread can touch: larger root under the smaller
        a = find(runs, a0)
        b = b0
        if runs[b][PARENT] != b:  # else b is a run of the current row met for the first time
            b = find(runs, b)
        if a < b:
            runs[b][PARENT] = a
        elif b < a:
            runs[a][PARENT] = b

    @ti.func
    def unite(runs: ti.template(), a0, b0):
        # lock-free union of sets other threads may be uniting too
        a = a0
        b = b0
        while True:
            a = find(runs, a)
            b = find(runs, b)
            if a == b:
                break
            if a < b:
                t = a
                a = b
                b = t
            old = ti.atomic_min(runs[a][PARENT], b)  # link root a under b if a is still a root
            if old == a:
                break
            a = old  # another thread linked a under old first: unite old with b

    # plain functions run at compile time on Taichi expressions (see tikernels._swar._macro): no
    # AST transform at their call sites
    sw = funcs(8)

    @_macro
    def nz_bits(v):
        # bit k set iff byte k of v is nonzero (little-endian: byte k = pixel k)
        lo7 = sw.k64(0x7F7F7F7F7F7F7F7F)
        hb = (((v & lo7) + lo7) | v) & ~lo7
        return ((hb >> sw.k64(7)) * sw.k64(0x0102040810204080)) >> sw.k64(56)

    @_macro
    def ctz(t):
        return ti.cast(ti.math.popcnt((t & (~t + sw.k64(1))) - sw.k64(1)), ti.i32)

    @ti.func
    def new_run(runs: ti.template(), r, y, x0, x1):
        runs[r][X0] = x0
        runs[r][X1] = x1
        runs[r][PARENT] = r
        runs[r][SX0] = x0
        runs[r][SX1] = x1
        runs[r][SY1] = y
        runs[r][AREA] = x1 - x0 + 1

    @ti.func
    def scan_row(words: ti.template(), runs: ti.template(), h, cap, y):
        # the runs of row y: 64 pixels at a time as a bit mask whose
        # transitions are found with ctz
        nw = words.shape[1]
        nchunks = (nw + WORDS_PER_CHUNK - 1) // WORDS_PER_CHUNK
        base = h + y * cap
        n = 0
        inrun = 0
        s = 0
        for c in range(nchunks):
            bits = ti.u64(0)
            if ti.static(packed):
                bits = words[y, c]
            else:
                w0 = c * 8
                for q in range(ti.min(8, nw - w0)):
                    bits |= nz_bits(words[y, w0 + q]) << ti.cast(8 * q, ti.u64)
            # bit j of t: pixel c * 64 + j differs from its left neighbour
            t = bits ^ ((bits << ti.u64(1)) | ti.cast(inrun, ti.u64))
            while t != 0:
                pos = c * 64 + ctz(t)
                t &= t - ti.u64(1)
                if inrun == 0:
                    s = pos
                    inrun = 1
                else:
                    new_run(runs, base + n, y, s, pos - 1)
                    n += 1
                    inrun = 0
        if inrun == 1:
            new_run(runs, base + n, y, s, nchunks * 64 - 1)
            n += 1
        runs[y][COUNT] = n

    @ti.func
    def sweep(runs: ti.template(), h, y, cap, d, shared: ti.template()):
        # unite the touching runs of rows y - 1 and y (two-pointer sweep)
        a = h + (y - 1) * cap
        aend = a + runs[y - 1][COUNT]
        b = a + cap
        bend = b + runs[y][COUNT]
        while a < aend and b < bend:
            a1 = runs[a][X1]
            b1 = runs[b][X1]
            if runs[a][X0] <= b1 + d and runs[b][X0] <= a1 + d:
                if ti.static(shared):
                    unite(runs, a, b)
                else:
                    link(runs, a, b)
            step = ti.cast(a1 < b1, ti.i32)
            a += step
            b += 1 - step

    @ti.func
    def runs_merge_pass(words: ti.template(), runs: ti.template(), out: ti.template(), h, cap, d, block):
        # per block of rows: its runs, then the unions among its own rows,
        # whose trees stay inside the block (one thread owns it: plain
        # stores).  The boundary between blocks b - 1 and b is merged, with
        # lock-free unions, by whichever of the two finishes second (its
        # counter out[1 + b, 0] reaches 2): both blocks are complete then, and
        # trees only reach other blocks through such merges of complete ones.
        nblocks = (h + block - 1) // block
        y0 = take(out, h, block, 0)
        while y0 < h:
            y1 = ti.min(y0 + block, h)
            for y in range(y0, y1):
                scan_row(words, runs, h, cap, y)
            for y in range(y0 + 1, y1):
                sweep(runs, h, y, cap, d, False)
            b = y0 // block
            for side in range(2):  # the boundary above the block, then below
                nb = b + side  # boundary nb: between blocks nb - 1 and nb
                if 0 < nb and nb < nblocks:
                    if ti.atomic_add(out[1 + nb, 0], 1) == 1:
                        sweep(runs, h, nb * block, cap, d, True)
            done(out, 0)
            y0 = take(out, h, block, 0)

    @ti.func
    def flush(runs: ti.template(), r, y, ax0, ax1, area):
        if ax0 < runs[r][SX0]:  # SX0 only decreases: a stale read can only cost an atomic
            ti.atomic_min(runs[r][SX0], ax0)
        if ax1 > runs[r][SX1]:
            ti.atomic_max(runs[r][SX1], ax1)
        if y > runs[r][SY1]:
            ti.atomic_max(runs[r][SY1], y)
        ti.atomic_add(runs[r][AREA], area)

    @ti.func
    def flatten_pass(runs: ti.template(), out: ti.template(), h, cap, block):
        # parent = root; rank the roots of each row; add each other run to its
        # root's stats (consecutive runs of a row with one root summed first)
        y0 = take(out, h, block, 1)
        while y0 < h:
            for y in range(y0, ti.min(y0 + block, h)):
                base = h + y * cap
                nroots = 0
                cur = -1
                ax0 = 0
                ax1 = 0
                area = 0
                for j in range(runs[y][COUNT]):
                    r = base + j
                    p = find(runs, r)
                    if p == r:
                        runs[r][RANK] = nroots
                        nroots += 1
                    else:
                        runs[r][PARENT] = p
                        if p != cur:
                            if cur >= 0:
                                flush(runs, cur, y, ax0, ax1, area)
                            cur = p
                            ax0 = runs[r][X0]
                            area = 0
                        ax1 = runs[r][X1]
                        area += runs[r][X1] - runs[r][X0] + 1
                if cur >= 0:
                    flush(runs, cur, y, ax0, ax1, area)
                runs[y][OFFSET] = nroots
            done(out, 1)
            y0 = take(out, h, block, 1)

    @ti.func
    def prefix_rows(runs: ti.template(), h, out: ti.template()):
        for y in range(h):  # (in a worker, not at the top level: serial)
            c = runs[y][OFFSET]
            runs[y][OFFSET] = out[0, 0]
            out[0, 0] += c

    @ti.func
    def paint_run(pairs: ti.template(), y, x0, x1, lab):
        # pixels x0..x1 of row y := lab, two int32 pixels per int64 store (a
        # store per pixel is slow: the narrow stores wait for their cache lines
        # and fill the store buffer).  A pair never holds pixels of two runs
        # (runs are at least one background pixel apart), so the half of an
        # end pair outside the run is background: 0, written as such.
        both = lab | (lab << 32)
        k0 = x0 // 2
        k1 = x1 // 2
        first = both
        if x0 % 2 == 1:
            first = lab << 32
        last = both
        if x1 % 2 == 0:
            last = lab
        if k0 == k1:
            pairs[y, k0] = first & last
        else:
            pairs[y, k0] = first
            for k in range(k0 + 1, k1):
                pairs[y, k] = both
            pairs[y, k1] = last

    @ti.func
    def output_pass(runs: ti.template(), h, cap, block, out: ti.template(),
                    labels: ti.template(), paint: ti.template()):
        # stats of each root to out[1 + its number]; with paint, the label of
        # every run (labels arrives zeroed: background is not written)
        inv_cap = 1.0 / ti.cast(cap, ti.f64)
        y0 = take(out, h, block, 2)
        while y0 < h:
            for y in range(y0, ti.min(y0 + block, h)):
                base = h + y * cap
                for j in range(runs[y][COUNT]):
                    r = base + j
                    p = runs[r][PARENT]
                    if p == r:
                        row = runs[y][OFFSET] + runs[r][RANK] + 1
                        out[row, 0] = runs[r][SX0]
                        out[row, 1] = y
                        out[row, 2] = runs[r][SX1] - runs[r][SX0] + 1
                        out[row, 3] = runs[r][SY1] - y + 1
                        out[row, 4] = runs[r][AREA]
                    if ti.static(paint):
                        # row of p: floor((p - h + 0.5) / cap), exact in f64
                        py = ti.cast((ti.cast(p - h, ti.f64) + 0.5) * inv_cap, ti.i32)
                        lab = ti.cast(runs[py][OFFSET] + runs[p][RANK] + 1, ti.i64)
                        paint_run(labels, y, runs[r][X0], runs[r][X1], lab)
            y0 = take(out, h, block, 2)

    @ti.func
    def geometry(words: ti.template()):
        h = words.shape[0]
        cap = words.shape[1] * (PIXELS_PER_WORD // 2)  # padded width / 2: the most runs a row can hold
        block = ti.max(min_block, (h + blocks_per_thread * nthreads - 1) // (blocks_per_thread * nthreads))
        return h, cap, block, (h + block - 1) // block

    @ti.func
    def label_start(words: ti.template(), out: ti.template()):
        # the serial start, at the caller's top level before its loop of label_worker calls
        h, cap, block, nblocks = geometry(words)
        out[0, 0] = 0
        for c in ti.static(range(5)):
            out[out.shape[0] - 1, c] = 0  # blocks taken, per pass
            out[out.shape[0] - 2, c] = 0  # blocks done per pass; the prefix's claim and end
        ti.loop_config(serialize=True)
        for b in range(nblocks):
            out[1 + b, 0] = 0  # boundary counters (the stats rows are written last)

    @ti.func
    def label_worker(words: ti.template(), runs: ti.template(), out: ti.template(),
                     labels: ti.template(), d, paint: ti.template()):
        # one thread's part: the caller runs it once per chunk of its top-level loop over
        # niter iterations (at the first iteration of each chunk of 512)
        h, cap, block, nblocks = geometry(words)
        runs_merge_pass(words, runs, out, h, cap, d, block)
        wait(out, 0, nblocks)
        flatten_pass(runs, out, h, cap, block)
        wait(out, 1, nblocks)
        if ti.atomic_add(out[out.shape[0] - 2, 3], 1) == 0:  # the first thread here numbers the roots
            prefix_rows(runs, h, out)
            done(out, 4)
        wait(out, 4, 1)
        output_pass(runs, h, cap, block, out, labels, paint)

    @ti.func
    def label_all(words: ti.template(), runs: ti.template(), out: ti.template(),
                  labels: ti.template(), d, paint: ti.template()):
        # the whole labelling at the caller's top level: a serial start and one parallel loop
        label_start(words, out)
        if ti.static(nthreads == 1):
            ti.loop_config(serialize=True)  # no thread pool: no wake-ups
        for it in range(niter):
            if it % 512 == 0:
                label_worker(words, runs, out, labels, d, paint)

    words_t = ti.types.ndarray(dtype=ti.u64, ndim=2)
    runs_t = ti.types.ndarray(dtype=ti.types.vector(8, ti.i32), ndim=1)
    i32_2d = ti.types.ndarray(dtype=ti.i32, ndim=2)
    i64_2d = ti.types.ndarray(dtype=ti.i64, ndim=2)

    @ti.kernel
    def stats_kernel(words: words_t, runs: runs_t, out: i32_2d, d: ti.i32):
        label_all(words, runs, out, out, d, False)

    @ti.kernel
    def labels_kernel(words: words_t, runs: runs_t, out: i32_2d, labels: i64_2d, d: ti.i32):
        label_all(words, runs, out, labels, d, True)

    return types.SimpleNamespace(stats=stats_kernel, labels=labels_kernel, label_all=label_all)


def label_kernels(packed: bool = False) -> types.SimpleNamespace:
    """The kernels of :func:`_kernels` for this runtime, and ``label_all(words, runs, out, labels, d,
    paint)``, the labelling as a ``ti.func`` for other kernels to end with (its loops are top-level
    loops of the caller: call it at the top level of a kernel).  ``packed``: the masks hold one bit
    per pixel (see :func:`_kernels`)."""
    return _kernels(runtime_info().num_threads, _MIN_BLOCK, _BLOCKS_PER_THREAD, packed)


class _Scratch:
    """Scratch buffers, grown (never shrunk) to the largest image seen; use under LOCK.

    ``runs``: the entries of the rows and of their run slots (see the
    constants above); ``out``: the component count, the stats rows and the
    block counters; ``pad``: a zero-padded copy of masks whose width is not a
    multiple of 8.
    """

    runs = out = pad = None
    cap = 0

    @classmethod
    def fit(cls, h: int, wp: int) -> "type[_Scratch]":
        need = h + h * (wp // 2)
        if need > cls.cap:
            cls.cap = min(-(-need // _GRAIN) * _GRAIN, _MAX_ENTRIES)
            cls.runs = None  # free the old buffer first
            cls.runs = np.empty((cls.cap, 8), np.int32)
            cls.out = np.empty((cls.cap + 2, 5), np.int32)  # count, stats rows, block counters
        return cls

    @classmethod
    def words(cls, m: np.ndarray) -> np.ndarray:
        """``m`` as (H, ceil(W / 8)) little-endian uint64 words, zero-padded on the right.

        A zero-copy view when W is a multiple of 8 and the data 8-byte
        aligned, else a copy into a cached zero-padded buffer.
        """
        h, w = m.shape
        if w % 8 == 0 and m.ctypes.data % 8 == 0:
            return m.view(np.uint64)
        wp = -(-w // 8) * 8
        if cls.pad is None or cls.pad.shape != (h, wp):
            cls.pad = np.zeros((h, wp), np.uint8)
        cls.pad[:, :w] = m
        cls.pad[:, w:] = 0  # the buffer may hold a wider image of the same padded width
        return cls.pad.view(np.uint64)


def _as_connectivity(connectivity) -> int:
    if (
        isinstance(connectivity, numbers.Integral)
        and not isinstance(connectivity, (bool, np.bool_))
        and int(connectivity) in (4, 8)
    ):
        return int(connectivity)
    raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")


def label(mask, *, connectivity=8, return_labels=False):
    """Connected components of ``mask != 0`` with their bounding boxes and areas.

    Equals :func:`tikernels.reference.label` (``cv2.connectedComponentsWithStats``)
    up to the numbering, which here is fixed: components are numbered
    ``1..n`` in raster order of their first (top-most, then left-most) pixel.

    Parameters
    ----------
    mask : (H, W) array
        Nonzero pixels are foreground.  ``uint8``, ``bool`` and any array
        losslessly convertible to ``uint8`` (see ``tikernels._validate``).
    connectivity : {8, 4}, optional
        8: pixels touching at an edge or a corner are connected; 4: at an edge.
    return_labels : bool, optional
        Also return the label image (not written at all when False).

    Returns
    -------
    stats : (n, 5) int32 ndarray
        ``x, y, w, h, area`` of component ``i + 1`` in row ``i`` (the
        background is not included; ``n`` may be 0).
    labels : (H, W) int32 ndarray or None
        0 for background, ``1..n`` for the components.

    Raises
    ------
    ValueError, TypeError
        For a mask that is not 2-D or not losslessly ``uint8``, a
        connectivity other than 4 or 8, or a non-bool ``return_labels``.

    Examples
    --------
    >>> import numpy as np
    >>> from tikernels import label
    >>> m = np.array([[1, 1, 0, 0],
    ...               [0, 0, 0, 1],
    ...               [1, 0, 0, 1]], np.uint8)
    >>> stats, labels = label(m, return_labels=True)
    >>> stats
    array([[0, 0, 2, 1, 2],
           [3, 1, 1, 2, 2],
           [0, 2, 1, 1, 1]], dtype=int32)
    >>> labels
    array([[1, 1, 0, 0],
           [0, 0, 0, 2],
           [3, 0, 0, 2]], dtype=int32)
    """
    conn = _as_connectivity(connectivity)
    if not isinstance(return_labels, (bool, np.bool_)):
        raise TypeError(f"return_labels must be a bool, got {return_labels!r}")
    m = as_u8_image(mask, "mask")
    h, w = m.shape
    if h + h * (-(-w // 8) * 4) > _MAX_ENTRIES:
        raise ValueError(f"mask is too large for int32 run ids, got shape {m.shape}")
    d = 1 if conn == 8 else 0
    with LOCK:
        k = label_kernels()  # starts the runtime if needed
        sc = _Scratch.fit(h, -(-w // 8) * 8)
        words = sc.words(m)
        if return_labels:
            # zeroed, written as int64 pixel pairs (an odd width gets one more column, cut off below)
            labels = np.zeros((h, w + w % 2), np.int32)
            launch(k.labels, words, sc.runs, sc.out, labels.view(np.int64), d)
            if w % 2:
                labels = np.ascontiguousarray(labels[:, :w])
        else:
            labels = None
            launch(k.stats, words, sc.runs, sc.out, d)
        n = int(sc.out[0, 0])
        stats = sc.out[1 : n + 1].copy()
    return stats, labels
