"""Batches of image files: the per-image work of ``textloc detect`` / ``read``, resumable JSON Lines
output, and :func:`detect_many` on a Dask cluster.

One :class:`Processor` does what ``textloc detect`` does for one file (read it, detect, format its
JSON line, write its drawing and crops) and returns an :class:`Outcome`; the command runs it in its
own process (decoding the next files on threads meanwhile), in a pool of worker processes
(``--workers N``, :mod:`textloc._pool`) or on Dask workers (``--dask ADDRESS``, :func:`detect_many`).
Whatever runs it, the outcomes are written in input order by :class:`JsonlWriter`: one ``write``
per line, ``fsync`` at most :data:`FSYNC_INTERVAL` seconds apart, so that a run killed at any
moment leaves complete lines that :func:`read_done` takes up again (``--resume``).

>>> opts = Options(json=True, summary=False)
>>> Processor(opts).process("none.png", "/nonexistent/none.png").error
'cannot read: No such file or directory'
"""

from __future__ import annotations

import collections
import dataclasses
import json
import os
import secrets
import stat
import sys
import threading
import time

from .errors import TextlocError

__all__ = ["Options", "Outcome", "Processor", "JsonlWriter", "read_done", "detect_many", "BatchSummary",
           "ExtraUnavailable", "DASK_INSTALL", "FSYNC_INTERVAL", "DECODE_MODES"]

#: What ``--dask`` / :func:`detect_many` need (the ``dask`` extra of pyproject.toml).
DASK_INSTALL = "pip install '.[dask]'"
#: Longest time between two ``fsync`` of the output (seconds): at most that much is lost on a power cut.
FSYNC_INTERVAL = 1.0
#: ``--decode``: ``full`` reads files as :func:`textloc.read_image`; ``reduced`` decodes large JPEGs
#: in grey at 1/2, 1/4 or 1/8 size (:func:`textloc._image.read_reduced`; not with read, --draw, --crops).
DECODE_MODES = ("full", "reduced")


class ExtraUnavailable(TextlocError, ImportError):
    """An optional extra is not installed; the message names the install command."""


@dataclasses.dataclass(frozen=True)
class Options:
    """What to do with each image (``textloc detect`` / ``read``'s options).

    ``max_side``: ``None`` = the preset's, 0 = never downscale (:func:`textloc.presets.config_for`).
    ``recognizer``: set for ``textloc read``.  ``json``: make each image's JSON line; ``summary``: its
    one-line human summary.  ``only_text``: only whether the image holds text
    (:meth:`~textloc.TextLocalizer.contains_text`): a record without ``regions`` for images with text,
    nothing for the others.
    """

    preset: str = "default"
    max_side: "int | None" = None
    model: "str | None" = None
    backend: "str | None" = None  # (None: $TEXTLOC_BACKEND, else auto)
    recognizer: "str | None" = None
    only_text: bool = False
    decode: str = "full"
    draw: "str | None" = None
    crops: "str | None" = None
    crop_height: int = 32
    debug: bool = False
    json: bool = True
    summary: bool = False

    def __post_init__(self):
        if self.decode not in DECODE_MODES:
            raise ValueError(f"unsupported decode, got {self.decode!r} (accepted: {', '.join(DECODE_MODES)})")
        if self.only_text and (self.draw or self.crops or self.recognizer is not None):
            raise ValueError("only_text gives no regions: it cannot be combined with draw, crops or a recognizer")


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What one image gave, ready to be written in order by whoever collects it (picklable).

    ``record`` is the JSON object (``{"image", "width", "height", "ms", "regions"}`` or ``{"image",
    "error"}``; ``None`` for an image without text under ``only_text``) and ``line`` its JSON line;
    ``error`` the one-line message of a failure (``tb`` its traceback with ``debug``); ``summary`` the
    human line; ``problems`` messages of a drawing or crops that failed after the detection; ``files``
    drawings and crops written under temporary names by a worker, which :func:`finish_files` renames.
    """

    image: str
    path: str
    record: "dict | None" = None
    line: "str | None" = None
    error: "str | None" = None
    tb: "str | None" = None
    summary: "str | None" = None
    problems: tuple = ()
    files: tuple = ()


class Names:
    """``--draw`` / ``--crops`` file names, given in input order to the images that were detected, as
    ``textloc detect`` has always named them (``textloc._files.output_name``: the input's base name, ``_1``... on a
    clash)."""

    def __init__(self):
        self._draw, self._crops = set(), set()

    def drawing(self, path) -> str:
        from ._files import output_name

        return output_name(path, self._draw)

    def crop_stem(self, path) -> str:
        from ._files import output_name

        return os.path.splitext(output_name(path, self._crops))[0]


class Processor:
    """Reads, detects and formats one image at a time with one localizer (and reader), made once."""

    def __init__(self, options: Options):
        from .localizer import TextLocalizer
        from .presets import config_for

        o = self.options = options
        self.localizer = TextLocalizer(config_for(o.preset, o.max_side), model=o.model, preset=o.preset,
                                       backend=o.backend)
        self.reader = None
        if o.recognizer is not None:
            from .reader import TextReader

            self.reader = TextReader(self.localizer, recognizer=o.recognizer)  # (missing: RecognizerUnavailable)
        #: a recognizer, drawings or crops: they read from / draw on the full image
        self.full_needed = bool(self.reader is not None or o.draw or o.crops)
        self._reduce_to = self.localizer.config.max_side if o.decode == "reduced" and not self.full_needed else None

    def warmup(self, *, kernels: bool = True) -> "Processor":
        """Load the recognizer's model and, with ``kernels``, the localizer's kernels (waiting for them);
        ``warmup_seconds`` is how long it took."""
        t0 = time.perf_counter()
        if self.reader is not None:
            self.reader.warmup(kernels=kernels)
        elif kernels:
            self.localizer.warmup()
        self.warmup_seconds = time.perf_counter() - t0
        return self

    def load(self, path):
        """The decoded image of ``path`` and the size its results are given in: ``(image, (w, h))``."""
        from ._files import folder_error, read_image_file

        if os.path.isdir(path):  # a folder in which expand_paths found no image, or cannot list
            raise folder_error(path)
        if self._reduce_to:
            return read_image_file(path, quiet=not self.options.debug, reduce_to=self._reduce_to)
        img = read_image_file(path, quiet=not self.options.debug)
        return img, (int(img.shape[1]), int(img.shape[0]))

    def process(self, shown: str, path: str, *, loaded=None, names: "Names | None" = None) -> Outcome:
        """The :class:`Outcome` of one image; never raises for a bad image.

        ``loaded``: a :class:`concurrent.futures.Future` of :meth:`load` (decoded ahead on a thread).
        ``names``: give drawings and crops their final names now (in-process, in input order); without,
        they are written under temporary names listed in ``Outcome.files``.
        """
        from ._cmdline import printable
        from ._files import json_line, one_line

        o = self.options
        try:
            img, (W, H) = loaded.result() if loaded is not None else self.load(path)
            res = None
            if self.reader is not None:
                res = self.reader.read(img)
                regions, ms = list(res.regions), res.detect_ms
            elif o.only_text:
                t0 = time.perf_counter()
                has = self.localizer.contains_text(img)
                ms = (time.perf_counter() - t0) * 1e3
                if not has:
                    return Outcome(shown, path)
                rec = {"image": shown, "width": W, "height": H, "ms": round(ms, 3)}
            else:
                t0 = time.perf_counter()
                reduced = (W, H) != (img.shape[1], img.shape[0])
                regions = self.localizer.detect_reduced(img, (W, H)) if reduced else self.localizer.detect(img)
                ms = (time.perf_counter() - t0) * 1e3
            if not o.only_text:
                rec = {"image": shown, "width": W, "height": H, "ms": round(ms, 3),
                       "regions": [r.to_dict() for r in regions]}
            if res is not None:
                rec["read_ms"] = round(res.read_ms, 3)
            line = json_line(rec) if o.json else None
        except Exception as exc:  # one bad file must not stop the others
            msg = str(exc)
            msg = one_line(msg[len(repr(path)) + 2 :] if msg.startswith(f"{path!r}: ") else msg)  # named by `shown`
            if not isinstance(exc, TextlocError):  # not a documented refusal: say so
                msg = f"{type(exc).__name__}: {msg}"
            tb = None
            if o.debug:
                import traceback

                tb = traceback.format_exc()
            rec = {"image": shown, "error": msg}
            return Outcome(shown, path, rec, json.dumps(rec) + "\n" if o.json else None, error=msg, tb=tb)
        summary = None
        if o.summary:
            if o.only_text:
                summary = printable(shown)
            elif self.reader is not None:
                texts = " | ".join(printable(r.text) for r in regions if r.text)
                summary = f"{printable(shown)}: {len(regions)} line(s) in {res.read_ms:.1f} ms" + (
                    f": {texts}" if texts else "")
            else:
                summary = f"{printable(shown)}: {len(regions)} region(s) in {ms:.1f} ms"
        problems, files = [], []
        if o.crops:
            from ._files import write_crops

            if names is not None:
                stem = names.crop_stem(path)
            else:
                stem = f".textloc-{secrets.token_hex(6)}"
                files.append(("crops", stem, len(regions)))
            try:
                write_crops(img, regions, o.crops, stem, o.crop_height)
            except Exception as exc:
                problems.append(f"textloc: error: {printable(shown)}: writing crops failed: {one_line(exc)}")
        if o.draw:
            from ._files import draw_regions, output_name

            if names is not None:
                name = names.drawing(path)
            else:  # (the extension is the final name's: the format the drawing is encoded in)
                name = f".textloc-{secrets.token_hex(6)}-{output_name(path, set())}"
                files.append(("draw", name))
            try:
                draw_regions(img, regions, os.path.join(o.draw, name))
            except Exception as exc:
                problems.append(f"textloc: error: {printable(shown)}: drawing failed: {one_line(exc)}")
        return Outcome(shown, path, rec, line, summary=summary, problems=tuple(problems), files=tuple(files))


def finish_files(outcome: Outcome, options: Options, names: Names) -> None:
    """Give the drawings and crops a worker wrote under temporary names their names in input order."""
    for entry in outcome.files:
        if entry[0] == "draw":
            tmp = os.path.join(options.draw, entry[1])
            final = os.path.join(options.draw, names.drawing(outcome.path))
            if os.path.lexists(tmp):
                os.replace(tmp, final)
        else:
            _, tmp_stem, n = entry
            stem = names.crop_stem(outcome.path)
            for k in range(n):
                for suffix in (".png", "_bin.png"):
                    tmp = os.path.join(options.crops, f"{tmp_stem}_{k}{suffix}")
                    if os.path.lexists(tmp):
                        os.replace(tmp, os.path.join(options.crops, f"{stem}_{k}{suffix}"))


# ------------------------------------------------------------------------------------ output
class JsonlWriter:
    """Lines to a JSON Lines file (or a text stream such as stdout), safe against a kill at any moment.

    Each line goes to the file in one ``write`` system call (an ``O_APPEND`` descriptor, no buffer in
    between): a process killed with SIGKILL leaves every line it wrote complete.  (Linux can stop a
    write of more than a page short when the kill lands inside that very call; :func:`read_done`
    drops such a last, incomplete line.)  ``fsync`` runs at most :data:`FSYNC_INTERVAL` seconds after
    a line, and at :meth:`close`, so that a power cut loses at most that much.
    """

    def __init__(self, target, *, append: bool = False):
        self._stream = None
        self._fd = None
        if isinstance(target, (str, bytes, os.PathLike)):
            flags = os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC)
            self._fd = os.open(target, flags | getattr(os, "O_BINARY", 0), 0o666)
            self._regular = stat.S_ISREG(os.fstat(self._fd).st_mode)  # (/dev/null, a pipe: nothing to fsync)
        else:
            self._stream = target
        self._synced = time.monotonic()
        self._dirty = False

    def write(self, line: str) -> None:
        if self._stream is not None:
            self._stream.write(line)
            self._stream.flush()
            return
        data = line.encode("utf-8")
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        self._dirty = True
        now = time.monotonic()
        if now - self._synced >= FSYNC_INTERVAL:
            self.sync()

    def sync(self) -> None:
        if self._fd is not None and self._dirty and self._regular:
            os.fsync(self._fd)
            self._dirty = False
        self._synced = time.monotonic()

    def close(self) -> None:
        if self._fd is not None:
            try:
                self.sync()
            finally:
                os.close(self._fd)
                self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_done(path) -> "tuple[collections.Counter, list, int]":
    """What a JSON Lines output already holds, for ``--resume``: ``(images, records, dropped)``.

    ``images`` counts the ``"image"`` of every complete line (an error line too: that image was
    done); ``records`` are the objects in file order; an incomplete last line (no newline: the run was
    killed inside its write) is cut off the file and its size returned as ``dropped``.  A missing or
    empty file holds nothing.  A complete line that is not a JSON object with a string ``"image"``
    raises ``ValueError`` naming the file and line: the file is not a ``textloc detect`` output, and is
    left as it is.
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        return collections.Counter(), [], 0
    end = data.rfind(b"\n") + 1
    records = []
    for lineno, raw in enumerate(data[:end].splitlines(), start=1):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            rec = None
        if not isinstance(rec, dict) or not isinstance(rec.get("image"), str):
            raise ValueError(f"{os.fspath(path)}, line {lineno}: not a textloc detect record "
                             f"({raw[:60].decode('utf-8', 'replace')!r}); --resume appends only to its own output")
        records.append(rec)
    dropped = len(data) - end
    if dropped:
        with open(path, "r+b") as f:
            f.truncate(end)
            f.flush()
            os.fsync(f.fileno())
    return collections.Counter(r["image"] for r in records), records, dropped


def skip_done(items, done: collections.Counter):
    """``(to_do, skipped)``: the ``(shown, path)`` items not yet in ``done`` (counted, so that an image
    given twice is done twice), and the ones that are."""
    left = collections.Counter(done)
    todo, skipped = [], []
    for item in items:
        if left[item[0]] > 0:
            left[item[0]] -= 1
            skipped.append(item)
        else:
            todo.append(item)
    return todo, skipped


# ------------------------------------------------------------------------------------ Dask
@dataclasses.dataclass(frozen=True)
class BatchSummary:
    """What :func:`detect_many` wrote: ``images`` processed, of which ``failed``; ``skipped`` (resumed)."""

    images: int
    failed: int
    skipped: int

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


_PROCESSORS: dict = {}
_PROCESSORS_LOCK = threading.Lock()


def _worker_processor(options: Options) -> Processor:
    """This process's :class:`Processor` for ``options``: made (and warmed up) by the first task that
    needs it on a worker, then reused by every later task there."""
    with _PROCESSORS_LOCK:
        proc = _PROCESSORS.get(options)
        if proc is None:
            proc = _PROCESSORS[options] = Processor(options).warmup()
        return proc


def _detect_chunk(options: Options, items) -> list:
    """A Dask task: the outcomes of ``items`` (``(shown, path)``), read by the worker itself."""
    proc = _worker_processor(options)
    return [proc.process(shown, path) for shown, path in items]


def _dask():
    try:
        import distributed
    except ImportError:
        raise ExtraUnavailable(f"Dask is not installed (dask.distributed); install it with: {DASK_INSTALL}") from None
    return distributed


def detect_many(paths, *, client=None, preset: str = "default", max_side=None, model=None, only_text: bool = False,
                decode: str = "full", out=None, resume: bool = False, chunk: int = 8, show_progress: bool = True,
                on_outcome=None):
    """Detect text in many image files on a Dask cluster; the results in input order.

    Parameters
    ----------
    paths : iterable of str
        Image files, folders (their images, recursively) and glob patterns, as ``textloc detect`` takes
        them (:func:`textloc._files.expand_paths`).  The workers read the files themselves: the paths must
        name the same files on every worker (a shared file system).
    client : distributed.Client or str, optional
        The cluster (a client, or a scheduler's address such as ``"tcp://10.0.0.5:8786"``).  Default:
        the current client (``distributed.get_client()``), else a ``LocalCluster`` of one worker
        process per CPU (one thread each), closed at the end.
    preset, max_side, model, only_text, decode
        As for ``textloc detect`` (:class:`Options`; ``max_side`` None = the preset's, 0 = never).
    out : path-like, optional
        Write the JSON Lines there (one line per image, as ``textloc detect --json OUT``) instead of
        returning the records.
    resume : bool
        With ``out``: skip the images already in it and append the rest (:func:`read_done`).
    chunk : int
        Images per Dask task (fewer, larger tasks: less scheduling overhead).
    show_progress : bool
        A progress bar on stderr.
    on_outcome : callable, optional
        Called with each :class:`Outcome`, in input order (the command prints and writes with it).

    Returns
    -------
    list of dict or BatchSummary
        Without ``out``: one record per image, in input order, as the JSON lines have them
        (``{"image", "width", "height", "ms", "regions"}`` or ``{"image", "error"}``; with
        ``only_text``, only the images with text).  With ``out``: a :class:`BatchSummary`.

    Each worker process makes one :class:`Processor` (one localizer) the first time it gets a task and
    keeps it for the following ones.  Raises :class:`ExtraUnavailable` without ``dask.distributed``
    (``pip install '.[dask]'``).
    """
    from ._files import expand_paths

    _dask()
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = list(paths)
    bags = [p for p in paths if isinstance(p, str) and p.startswith("bag:")]
    if bags:
        raise ValueError(f"detect_many reads image files on the workers; bag inputs are read by textloc detect in "
                         f"one process, got {bags[0]!r}")
    if resume and out is None:
        raise ValueError("resume needs out (the JSON Lines file to take up)")
    options = Options(preset=preset, max_side=max_side, model=model, only_text=only_text, decode=decode,
                      json=out is not None)
    items = expand_paths([os.fspath(p) for p in paths])
    skipped = []
    if resume:
        done, _, _ = read_done(out)
        items, skipped = skip_done(items, done)
    records, failed = [], 0
    writer = JsonlWriter(out, append=resume) if out is not None else None
    try:
        outcomes = _dask_outcomes(items, options, client=client, chunk=chunk, show_progress=show_progress)
        for outcome in outcomes:
            failed += outcome.error is not None
            if on_outcome is not None:
                on_outcome(outcome)
            if outcome.record is None:
                continue  # only_text: no text
            if writer is not None:
                writer.write(outcome.line)
            else:
                records.append(outcome.record)
    finally:
        if writer is not None:
            writer.close()
    if writer is not None:
        return BatchSummary(images=len(items), failed=failed, skipped=len(skipped))
    return records


def _dask_outcomes(items, options: Options, *, client=None, chunk: int = 8, show_progress: bool = False):
    """Yield the :class:`Outcome` of every ``(shown, path)`` of ``items`` in input order, computed on
    the Dask cluster of ``client`` (a ``distributed.Client``, an address, or None: see
    :func:`detect_many`), at most a few tasks per worker thread in flight."""
    distributed = _dask()
    from ._progress import progress

    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
    items = list(items)
    to_close = []  # what this call started, closed at its end (the client first)
    if client is None:
        try:
            client = distributed.get_client()
        except ValueError:
            cluster = distributed.LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                                               dashboard_address=None)
            client = distributed.Client(cluster)
            to_close += [client, cluster]
    elif isinstance(client, str):
        client = distributed.Client(client)
        to_close.append(client)
    try:
        chunks = [items[i : i + chunk] for i in range(0, len(items), chunk)]
        window = 4 * max(1, sum(client.nthreads().values()))  # tasks in flight: every worker kept busy
        todo = iter(enumerate(chunks))
        futures = distributed.as_completed()
        index, run = {}, secrets.token_hex(6)

        def submit():
            for k, c in todo:
                fut = client.submit(_detect_chunk, options, c, pure=False, key=f"textloc-detect-{run}-{k}")
                index[fut.key] = k
                futures.add(fut)
                return

        for _ in range(window):
            submit()
        finished, next_k = {}, 0
        bar = iter(progress(range(len(items)), desc="detect", enabled=show_progress))
        for fut in futures:
            finished[index.pop(fut.key)] = fut.result()
            fut.release()
            submit()
            while next_k in finished:
                for outcome in finished.pop(next_k):
                    next(bar, None)
                    yield outcome
                next_k += 1
        for _ in bar:  # (the bar's final state)
            pass
    finally:
        for thing in to_close:
            thing.close()
