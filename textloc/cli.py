"""The ``textloc`` command: ``detect``, ``train`` and ``eval``.

Stdout carries only results.  With ``--json -`` it carries exactly one JSON
object per image and nothing else: file descriptor 1 is pointed at stderr for
the whole run (Taichi and any library that prints go there), and the JSON is
written to the original stdout.

Errors are reported as one line on stderr, ``textloc: error: <what>``, with
no traceback unless ``--debug`` is given (before or after the command).  With
``detect``, each image that cannot be used gets that line and, with
``--json``, a record ``{"image": ..., "error": ...}``; the other images are
still processed.  Images are read with :func:`textloc.read_image` (format
sniffed from the bytes, pixel limit checked in the header before decoding,
EXIF orientation ignored).  ``--draw DIR`` writes ``DIR/<file name of the
input>`` (``_1``, ``_2``... appended on a clash) and nothing else: no input
name (``../x.png``, an absolute path) can make it write outside ``DIR``, and
a symbolic link already in ``DIR`` is replaced, not followed.

Exit status (also in ``textloc --help``)::

{EXIT_CODES}
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import os
import sys
import time

from ._files import expand_paths, one_line, say
from ._cmdline import (EXIT_BROKEN_PIPE, fraction, int_at_least, keep_fd1_taken, keep_freed_memory, max_side_arg,
                       printable, silence_stdout, stdout_closed, stdout_reserved)
from .errors import TextlocError
from .presets import PRESET_NAMES

__all__ = ["main", "expand_paths", "EXIT_OK", "EXIT_INPUTS_FAILED", "EXIT_USAGE", "EXIT_MODEL", "EXIT_DATA",
           "EXIT_INTERNAL", "EXIT_INTERRUPTED", "EXIT_BROKEN_PIPE"]

EXIT_OK = 0  #: every input was processed
EXIT_INPUTS_FAILED = 1  #: detect: some inputs could not be read, decoded or drawn (the others were processed)
EXIT_USAGE = 2  #: bad command line or option value (also argparse's own errors)
EXIT_MODEL = 3  #: the model file is missing, not a textloc model, corrupt, tampered or incompatible
EXIT_DATA = 4  #: a dataset, ground-truth, detections or output path (a closed stdout too) cannot be read or written
EXIT_INTERNAL = 70  #: an unexpected error (a bug: please report it with the --debug traceback)
EXIT_INTERRUPTED = 130  #: interrupted (Ctrl-C)

EXIT_CODES = """\
  0    success: every input was processed
  1    some inputs failed (unreadable, corrupt, too large...); the others were processed
  2    usage error: bad command line or option value
  3    model error: the model file is missing, invalid or incompatible
  4    data error: a dataset, ground-truth, detections or output path cannot be read or written
       (also stdout closed, 1>&-, when the results go there)
  70   internal error (a bug: rerun with --debug and report the traceback)
  130  interrupted
  141  stdout is a pipe whose reader went away (| head): the run stops quietly, as on SIGPIPE"""
__doc__ = __doc__.replace("{EXIT_CODES}", EXIT_CODES)


#: why a result cannot be written as JSON (SVMModel.load refuses models that could give such scores)
#: --preset's help, for every command that takes it
PRESET_HELP = ("configuration and model: 'default' (best measured), 'paper' (the paper's method) or 'fast' "
               "('default' without the stroke statistics: a little faster, a little less accurate)")


#: Runs of at most this many images use the reference calls only with ``--backend auto``: below it
#: they finish before loading the kernels (~3.4 s) pays; chosen by docs/studies/batch.md (addendum).
SMALL_RUN = 300

BACKEND_HELP = ("auto (default, or $TEXTLOC_BACKEND): the OpenCV reference calls until Taichi's kernels have loaded in the background, "
                f"then the kernels (runs of at most {SMALL_RUN} images: the reference calls only); taichi: load "
                "the kernels first; reference: never load them")


#: ``--workers auto``: one worker process per CPU for this many images or more (fewer: this process
#: alone, which decodes ahead on threads and so keeps two cores busy already).  Measured on 2 cores
#: (docs/studies/batch.md): 200 photos, 2 workers 0.65x one process (their start-up); 2,000, 1.18x.
AUTO_WORKERS_FROM = 2000
#: Images decoded ahead, on threads, while the current one is detected (one process).
DECODE_AHEAD = 3
#: Images detected at once, on threads, when the reference calls answer alone (at most one per CPU):
#: most of a call is in OpenCV, which releases the GIL, so two calls, with OpenCV on one thread
#: each, fill two cores (the kernels use every core in each launch and launch one at a time: one).
#: Chosen by docs/studies/reference-backend.md and batch.md (addendum 6).
REFERENCE_THREADS = 2


class UsageError(TextlocError, ValueError):
    """Options that do not go together (exit 2)."""


def workers_arg(text):
    """``--workers``: ``auto`` (None) or an int >= 1.

    >>> workers_arg("auto"), workers_arg("2")
    (None, 2)
    """
    if text == "auto":
        return None
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer >= 1, got {text!r}")
    return v


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _workers_for(asked, n_items: int) -> int:
    """The worker processes for ``n_items`` images: ``asked``, or with ``auto`` (None) one per CPU from
    :data:`AUTO_WORKERS_FROM` images on, else 1; never more than there are images."""
    if asked is None:
        asked = _cpus() if n_items >= AUTO_WORKERS_FROM else 1
    return max(1, min(asked, n_items))


def _check_detect_options(args) -> None:
    """Refuse option combinations that cannot work, before any work (exit 2)."""
    resume, dask = getattr(args, "resume", False), getattr(args, "dask", None)
    only_text = getattr(args, "only_text", False)
    if resume and (not args.json or args.json == "-"):
        raise UsageError(f"--resume takes up a JSON Lines file: give --json OUT.jsonl, got "
                         f"{'--json -' if args.json == '-' else 'no --json'}")
    if only_text and (args.draw or args.crops):
        raise UsageError("--only-text gives no regions to draw or cut out: drop --draw / --crops")
    if dask and (args.draw or args.crops):
        raise UsageError("--dask writes no drawings or crops (they would land on the workers' disks): "
                         "drop --draw / --crops")
    if dask and getattr(args, "workers", None) is not None:
        raise UsageError("--dask and --workers do not go together: the cluster's workers do the work")
    if getattr(args, "decode", "full") == "reduced" and (args.draw or args.crops):
        raise UsageError("--decode reduced gives no full image to draw on or cut from: drop --draw / --crops "
                         "or use --decode full")


def _cmd_detect(args) -> int:
    """``textloc detect`` and ``textloc read`` (``args.recognizer`` set): one loop over the images, in
    this process (decoding ahead on threads), in worker processes (``--workers``) or on a Dask cluster
    (``--dask``); the results are written in input order whichever runs them."""
    from .batch import JsonlWriter, Names, Options, Processor, finish_files, read_done, skip_done

    reading = args.command == "read"
    if stdout_closed() and (args.json == "-" or not args.json):  # before any work: it would be lost
        what = "--json -" if args.json == "-" else "the results (one line per image)"
        raise OSError(f"stdout is closed: cannot write {what} there; give --json OUT.jsonl")
    _check_detect_options(args)
    dask = getattr(args, "dask", None)
    if dask:
        from .batch import _dask

        _dask()  # (not installed: exit 2, naming the install command)
    from ._ops import default_backend

    backend = args.backend or default_backend()
    options = Options(preset=args.preset, max_side=args.max_side, model=args.model, backend=backend,
                      recognizer=args.recognizer if reading else None, only_text=getattr(args, "only_text", False),
                      decode=getattr(args, "decode", "full"), draw=args.draw, crops=args.crops,
                      crop_height=args.crop_height, debug=args.debug, json=bool(args.json), summary=args.json != "-")
    items = expand_paths(args.paths)
    names = Names()
    bag_readers = _open_bags(items, args)
    resume = getattr(args, "resume", False)
    done = None
    if resume:
        done, records, dropped = read_done(args.json)
        items, skipped = skip_done(items, done)
        if dropped:
            say(f"textloc: --resume: cut an incomplete last line ({dropped} bytes) off {printable(args.json)}")
        say(f"textloc: --resume: {len(skipped)} image(s) already in {printable(args.json)}, {len(items)} to do")
        ok = collections.Counter(r["image"] for r in records if "error" not in r)
        for shown, path in skipped:  # the names those images' drawings and crops took
            if ok[shown] > 0:
                ok[shown] -= 1
                if args.draw:
                    names.drawing(path)
                if args.crops:
                    names.crop_stem(path)
    workers = 1 if dask or bag_readers else _workers_for(getattr(args, "workers", 1), len(items))
    if workers == 1 and not dask:  # this process (also what checks the model and the recognizer)
        n_images = len(items) + sum(max(0, (r.topics[t][1] or SMALL_RUN + 1) - 1) for r, _, t in bag_readers)
        if backend == "auto" and n_images <= SMALL_RUN:  # done before Taichi's kernels would have loaded
            options = dataclasses.replace(options, backend="reference")
        proc = Processor(options)
        proc.warmup(kernels=options.backend == "taichi")
        if options.backend == "taichi":  # asked for: loaded before the first image, so that "ms" is the kernels'
            say(f"textloc: kernels ready in {proc.warmup_seconds:.1f} s")
    else:  # the model is checked here, before any worker starts (no Taichi in this process)
        from .localizer import TextLocalizer
        from .presets import config_for

        TextLocalizer(config_for(args.preset, args.max_side), model=args.model, preset=args.preset)
    for folder in (args.draw, args.crops):
        if folder:
            os.makedirs(folder, exist_ok=True)
    status = 0
    writer = None

    def emit(outcome):
        nonlocal status
        if outcome.error is not None:
            status = 1
            if outcome.tb:
                say(outcome.tb.rstrip("\n"))
            say(f"textloc: error: {printable(outcome.image)}: {outcome.error}")
            if writer is not None:
                writer.write(outcome.line)
            return
        if outcome.record is None:  # --only-text: no text
            return
        if writer is not None:
            writer.write(outcome.line)
        if outcome.summary is not None:
            print(outcome.summary)
        if outcome.files:
            finish_files(outcome, options, names)
        for problem in outcome.problems:
            status = 1
            say(problem)

    with contextlib.ExitStack() as stack:
        if args.json == "-":
            writer = JsonlWriter(stack.enter_context(stdout_reserved()))
        elif args.json:
            writer = stack.enter_context(JsonlWriter(args.json, append=resume))
        if dask:
            from .batch import _dask_outcomes

            outcomes = _dask_outcomes(items, options, client=dask, show_progress=False)
        elif workers > 1:
            from . import _pool

            outcomes = _pool.run(items, options, workers, on_ready=lambda n, secs: say(
                f"textloc: {n} worker processes ready in {secs:.1f} s"))
        else:
            outcomes = _serial_outcomes(proc, items, names, bag_readers=bag_readers, done=done)
        with contextlib.closing(outcomes):
            for outcome in outcomes:
                emit(outcome)
    return status


def _open_bags(items, args) -> "collections.deque":
    """The ``bag:PATH[:TOPIC]`` inputs among ``items``, opened (and their topic checked) before any
    work, in input order: ``(reader, path, topic)`` each. A bag or topic that cannot be used is a
    usage error (exit 2: several image topics are listed); so are --workers / --dask with bags."""
    from .bags import BagError, is_bag_spec, open_for_detect

    specs = [path for _, path in items if is_bag_spec(path)]
    opened = collections.deque()
    if not specs:
        return opened
    if getattr(args, "dask", None) or (getattr(args, "workers", None) or 1) > 1:
        raise UsageError("bag: inputs are read in this process, frame after frame: drop --workers / --dask")
    try:
        for spec in specs:
            opened.append(open_for_detect(spec))
    except BagError as exc:
        for reader, _, _ in opened:
            reader.close()
        raise UsageError(str(exc)) from None
    return opened


def _units(proc, items, bag_readers, done):
    """``(shown, path, load)`` of every image to process: a file, or a frame of a bag (read as asked for)."""
    import functools

    from .bags import detect_units, is_bag_spec

    for shown, path in items:
        if bag_readers and is_bag_spec(path):
            reader, bag, topic = bag_readers.popleft()
            units = detect_units(reader, bag, topic, done=done, on_skip=lambda n, bag=bag: say(
                f"textloc: --resume: {n} frame(s) of {printable(bag)} already done"))
            for u in units:
                yield u.shown, u.file_name, u.load
        else:
            yield shown, path, functools.partial(proc.load, path)


def _serial_outcomes(proc, items, names, *, bag_readers=None, done=None):
    """The outcomes of ``items`` in this process, in input order, the next :data:`DECODE_AHEAD` images
    decoded on two threads while the current one is detected (OpenCV's decoders release the GIL); a
    bag's frames are read in this thread and decoded on those.  With the reference calls alone and no
    drawings, crops, reading or bags, the images are detected :data:`REFERENCE_THREADS` at a time
    (each one's ``ms`` then includes the time the other call shares the cores)."""
    if len(items) < 2 and not bag_readers:
        for shown, path in items:
            yield proc.process(shown, path, names=names)
        return
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    ahead = collections.deque()
    todo = _units(proc, items, bag_readers, done)
    pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="textloc-decode")
    only_regions = not (proc.full_needed or bag_readers)
    n = min(REFERENCE_THREADS, _cpus()) if only_regions and proc.localizer.backend == "reference" else 1
    detecting = ThreadPoolExecutor(max_workers=n, thread_name_prefix="textloc-detect") if n > 1 else None
    cv_threads = cv2.getNumThreads()
    if detecting is not None:  # one core a call: OpenCV's own pool would only wake threads beside the calls'
        cv2.setNumThreads(1)
    try:
        def more():
            for shown, path, load in todo:
                loaded = pool.submit(load)
                if detecting is not None:
                    loaded = detecting.submit(proc.process, shown, path, loaded=loaded)
                ahead.append((shown, path, loaded))
                return

        for _ in range(DECODE_AHEAD + n - 1):
            more()
        while ahead:
            shown, path, loaded = ahead.popleft()
            more()
            yield loaded.result() if detecting is not None else proc.process(shown, path, loaded=loaded, names=names)
    finally:
        if detecting is not None:
            detecting.shutdown(wait=True, cancel_futures=True)
            cv2.setNumThreads(cv_threads)
        pool.shutdown(wait=True, cancel_futures=True)
        todo.close()
        for reader, _, _ in bag_readers or ():  # (not reached: a run that stopped early)
            reader.close()


def _cmd_train(args) -> int:
    from .datasets import read_dataset
    from .presets import get_preset, training_options
    from .training import collect, collect_synthetic, train

    samples = []
    for d in args.data:
        samples.extend(read_dataset(d))
    print(f"training images: {len(samples)} from {', '.join(args.data)}", file=sys.stderr)
    config = get_preset(args.preset)[0]
    t0 = time.monotonic()
    opts = training_options(args.preset)  # what a command-line option leaves unset
    min_extent = opts["min_extent"] if args.min_extent is None else args.min_extent
    min_complete = opts["min_complete"] if args.min_complete is None else args.min_complete
    max_per_class = opts["max_per_class"] if args.max_per_class is None else args.max_per_class
    ts = collect(samples, config, max_side=args.max_side, min_extent=min_extent, min_complete=min_complete,
                 show_progress=not args.quiet)
    syn = collect_synthetic(args.synthetic, config, seed=args.seed + 1)
    meta = {
        "trained_on": [os.path.normpath(d) for d in args.data],
        "n_images": len(samples),
        "max_side": args.max_side,
        "preset": args.preset,
        "config": config.to_dict(),
        "synthetic_negative_images": args.synthetic,
        "min_extent": min_extent,
        "min_complete": min_complete,
        "max_per_class": max_per_class,
    }
    model, summary = train(ts, synthetic=syn, seed=args.seed, folds=args.folds, max_per_class=max_per_class, metadata=meta,
                           show_progress=not args.quiet)
    model.save(args.out)
    total = time.monotonic() - t0
    print(f"candidates: {summary.n_positive} text, {summary.n_negative} non-text, {summary.n_ambiguous} ambiguous "
          f"(dropped), {summary.n_synthetic} synthetic non-text from {args.synthetic} images; "
          f"used {summary.n_used_per_class} per class")
    print(f"cross-validation ({args.folds}-fold, grouped by image, F1):")
    for r in summary.cv_results:
        mark = "  <- best" if (r["C"], r["gamma"]) == (summary.best_C, summary.best_gamma) else ""
        print(f"  C={r['C']:<6g} gamma={r['gamma']:<6g} F1 {r['f1_mean']:.3f} +- {r['f1_std']:.3f}{mark}")
    print(f"model: {summary.n_support} support vectors, training accuracy {summary.train_accuracy:.3f}, "
          f"written to {args.out}")
    cal = summary.calibration
    print(f"calibrated score: Platt P(text) = 1 / (1 + exp(-({cal['a']:.4f} score {cal['b']:+.4f}))), "
          f"text prior {cal['prior']:.3f}")
    print(f"time: {total:.1f} s (features {total - summary.seconds:.1f} s, SVM {summary.seconds:.1f} s)")
    return 0


def _cmd_eval(args) -> int:
    from .evalrun import run_eval

    return run_eval(args.data, detections=args.detections, preset=args.preset, max_side=args.max_side,
                    model=args.model, level=args.level, report=args.report, json_out=args.json, quiet=args.quiet)


def _cmd_demo(args) -> int:
    from .live import main as demo_main  # lazy: the live demo's machinery

    return demo_main(args.demo_args)


def _crop_options(p):
    p.add_argument("--crops", metavar="DIR",
                   help="write each line upright as DIR/<image>_<k>.png and its binarisation as <image>_<k>_bin.png")
    p.add_argument("--crop-height", type=int_at_least(8), default=32, metavar="H",
                   help="height of the --crops images in pixels (default 32)")


def _batch_options(p):
    p.add_argument("--workers", type=workers_arg, default=None, metavar="N",
                   help=f"worker processes, each with its own Taichi runtime; results still in input order "
                        f"(default auto: one per CPU from {AUTO_WORKERS_FROM} images on, else 1: below that, "
                        f"the workers' start-up costs more than they save, docs/studies/batch.md)")
    p.add_argument("--resume", action="store_true",
                   help="with --json OUT.jsonl: skip the images already in OUT (a run that was stopped or "
                        "killed) and append the others")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="textloc", description="Real-time scene-text localization (arXiv 1709.09634).",
                                 epilog="exit status:\n" + EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--debug", action="store_true", help="show Python tracebacks and decoder messages on errors")
    sub = ap.add_subparsers(dest="command", required=True)

    d = sub.add_parser("detect", help="find text regions in images")
    d.add_argument("paths", nargs="+", metavar="PATH",
                   help="image files, folders, glob patterns, or bag:BAG[:TOPIC] (each frame of a ROS bag's image "
                        "topic, named BAG:TOPIC@STAMP; pip install '.[ros]')")
    d.add_argument("--json", metavar="OUT.jsonl", help="write JSON Lines (one object per image); '-' = stdout")
    d.add_argument("--draw", metavar="DIR", help="write each image with its boxes into DIR")
    d.add_argument("--max-side", type=max_side_arg, metavar="N",
                   help="downscale so the longest side is <= N (default: the preset's, 800 for 'default', "
                        "none for 'paper'; 0 = never)")
    d.add_argument("--model", metavar="MODEL.npz", help="SVM model file (default: the preset's shipped model)")
    d.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help=PRESET_HELP)
    d.add_argument("--backend", choices=("auto", "taichi", "reference"), help=BACKEND_HELP)
    _crop_options(d)
    _batch_options(d)
    d.add_argument("--only-text", action="store_true",
                   help="write only the images that contain text (their path; with --json, their record "
                        "without regions), found as TextLocalizer.contains_text finds it")
    d.add_argument("--decode", default="full", choices=("full", "reduced"),
                   help="'reduced': decode JPEGs of at least twice the working side (--max-side) in grey at "
                        "1/2, 1/4 or 1/8 size: faster, slightly different regions (docs/studies/batch.md); "
                        "default 'full'")
    d.add_argument("--dask", metavar="ADDRESS",
                   help="run on the Dask cluster whose scheduler is at ADDRESS (tcp://host:8786; pip install "
                        "'.[dask]'); the workers read the files themselves, by the same paths")
    d.set_defaults(func=_cmd_detect)

    rd = sub.add_parser("read", help="read the text of images: detect, extract each line, recognize it")
    rd.add_argument("paths", nargs="+", metavar="PATH",
                    help="image files, folders, glob patterns, or bag:BAG[:TOPIC] (a ROS bag's frames)")
    rd.add_argument("--json", metavar="OUT.jsonl",
                    help="write JSON Lines (detect's, plus text / text_score per line and read_ms); '-' = stdout")
    rd.add_argument("--draw", metavar="DIR", help="write each image with its lines, words and text into DIR")
    rd.add_argument("--recognizer", default="auto", choices=("auto", "ppocr", "tesseract"),
                    help="text recognizer (pip install '.[ocr]'): PP-OCRv5 recognition on ONNX Runtime or Tesseract; "
                         "default auto: ppocr when installed")
    rd.add_argument("--max-side", type=max_side_arg, metavar="N",
                    help="downscale for detection so the longest side is <= N (default: the preset's; 0 = never); "
                         "lines are cut from the full image")
    rd.add_argument("--model", metavar="MODEL.npz", help="SVM model file (default: the preset's shipped model)")
    rd.add_argument("--preset", default="default", choices=PRESET_NAMES, help=PRESET_HELP)
    rd.add_argument("--backend", choices=("auto", "taichi", "reference"), help=BACKEND_HELP)
    _crop_options(rd)
    _batch_options(rd)
    rd.set_defaults(func=_cmd_detect)

    t = sub.add_parser("train", help="train the verification SVM on annotated datasets")
    t.add_argument("--data", nargs="+", required=True, metavar="DIR", help="dataset folders (images/ beside gt/)")
    t.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    t.add_argument("--seed", type=int_at_least(0), default=0, help="seed of the class sampling and the CV folds")
    t.add_argument("--folds", type=int_at_least(2), default=5, metavar="K",
                   help="K-fold cross-validation of C and gamma (default 5)")
    t.add_argument("--max-side", type=int_at_least(16), default=640, metavar="N",
                   help="images are downscaled to this longest side, as for detection (default 640)")
    t.add_argument("--max-per-class", type=int_at_least(16), default=None, metavar="N",
                   help="at most N samples of each class (default: the preset's, 4000 for 'default' and 'fast', "
                        "1000 for 'paper'; more support vectors as N grows)")
    t.add_argument("--synthetic", type=int_at_least(0), default=400, metavar="N",
                   help="text-free synthetic images (grilles, stripes...) whose candidates are hard negatives")
    t.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help="train the SVM for this preset's configuration (default: 'default')")
    t.add_argument("--min-extent", type=fraction, default=None, metavar="K",
                   help="label as non-text a candidate on text whose short side is < K x that text's height "
                        "(a fragment; default 0.4, 0 for --preset paper: see textloc.training)")
    t.add_argument("--min-complete", type=fraction, default=None, metavar="K",
                   help="label as non-text a candidate on text that, padded as detect pads it, covers < K of "
                        "every ground-truth box (a piece of a word or line; default 0.2, 0 for --preset paper: "
                        "see textloc.training.label_candidates)")
    t.add_argument("--quiet", action="store_true", help="no progress bars")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="evaluate detection on an annotated dataset and write a report")
    e.add_argument("--data", required=True, metavar="DIR", help="dataset folder (images/ beside gt/)")
    e.add_argument("--max-side", type=max_side_arg, metavar="N",
                   help="downscale so the longest side is <= N (default: the preset's, 800 for 'default', "
                        "none for 'paper'; 0 = never)")
    e.add_argument("--report", metavar="DIR",
                   help="write summary.md/.html, pr_curve.svg (and .png with matplotlib) and a gallery here")
    e.add_argument("--detections", metavar="FILE.jsonl",
                   help="score this JSON Lines file (textloc detect --json format) instead of running textloc")
    e.add_argument("--model", metavar="MODEL.npz", help="SVM model file (default: the preset's shipped model)")
    e.add_argument("--preset", default="default", choices=PRESET_NAMES,
                   help=PRESET_HELP)
    e.add_argument("--level", default="auto", choices=("auto", "line", "word"),
                   help="score the text lines or their words (default auto: the ground truth's level, lines for "
                        "MSRA-TD500, words for AU-MSTR and ICDAR 2013)")
    e.add_argument("--json", metavar="OUT.json", help="also write the totals and per-image results as JSON")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_cmd_eval)

    # the demo parses its own options (textloc.live): everything after "demo" is passed on as is
    m = sub.add_parser("demo", help="live demo: camera, video, folder or synth: (textloc demo --help)",
                       prefix_chars="+", add_help=False)
    m.add_argument("demo_args", nargs=argparse.REMAINDER)
    m.set_defaults(func=_cmd_demo)
    return ap


def _add_debug_to_commands(ap) -> None:
    """Accept ``--debug`` after the command name as well (``textloc detect x.png --debug``)."""
    for action in ap._actions:
        if isinstance(action, argparse._SubParsersAction):
            for p in action.choices.values():
                if "-" not in p.prefix_chars or any("--debug" in a.option_strings for a in p._actions):
                    continue  # a command that parses its own options (demo), or has --debug already
                p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                               help="show Python tracebacks and decoder messages on errors")


def main(argv=None) -> int:
    """Run the ``textloc`` command; returns the exit status (see the module docstring)."""
    keep_fd1_taken()
    keep_freed_memory()
    try:
        return _main(argv)
    except BrokenPipeError:  # `textloc detect ... | head`: the reader went away; nothing more to say
        silence_stdout()
        return EXIT_BROKEN_PIPE


def _main(argv) -> int:
    ap = build_parser()
    _add_debug_to_commands(ap)
    args = ap.parse_args(argv)
    debug = bool(getattr(args, "debug", False))
    args.debug = debug
    try:
        return args.func(args)
    except BrokenPipeError:
        raise
    except KeyboardInterrupt:
        print("textloc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from .errors import ConfigError, ModelError
        from tikernels import RuntimeSettingError

        from .batch import ExtraUnavailable
        from .recognizers import RecognizerUnavailable

        # a usage error: an option, an extra not installed, a bad TEXTLOC_* variable
        if isinstance(exc, (RecognizerUnavailable, ExtraUnavailable, UsageError, RuntimeSettingError)):
            code = EXIT_USAGE
        elif isinstance(exc, ModelError):
            code = EXIT_MODEL
        elif isinstance(exc, ConfigError):
            code = EXIT_USAGE
        elif isinstance(exc, (ValueError, TypeError, OSError)):  # TextlocError included
            code = EXIT_DATA
        else:
            code = EXIT_INTERNAL
        if debug:
            import traceback

            traceback.print_exc()
        msg = one_line(exc)
        if code == EXIT_INTERNAL:
            msg = f"internal error ({type(exc).__name__}: {msg}); rerun with --debug for the traceback"
        print(f"textloc: error: {msg}", file=sys.stderr)
        return code
