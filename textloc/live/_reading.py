"""Reading in the live demo (``textloc demo --read``): each track read once, on a worker thread.

The detect loop never waits for recognition: when a track is first confirmed (or its box has
grown by more than ``reread_scale`` in width or height since it was read: the sign came nearer, or
a word became its whole line; a smaller box is a piece, never read again), its line is extracted on the loop thread (a
fraction of a millisecond, and before the output thread draws on the frame) and queued; one
worker thread recognizes the queued crops and stores each track's latest text.  The queue is
bounded: when recognition falls behind, the oldest requests are dropped (a track still unread is
asked for again at its next frame).
"""

from __future__ import annotations

import collections
import threading
import time

from ..extraction import extract

__all__ = ["TrackReader"]


class TrackReader:
    """Read confirmed tracks' text with ``recognizer`` (a :class:`textloc.recognizers.Recognizer`).

    Parameters
    ----------
    recognizer : Recognizer
    reread_scale : float
        A track is read again when its box's width or height is more than this factor larger than
        when it was read (1.3); moving across the image or shrinking is not a change.
    max_pending : int
        At most this many crops wait for the worker (8).
    """

    def __init__(self, recognizer, *, reread_scale: float = 1.3, max_pending: int = 8):
        self.recognizer = recognizer
        self.reread_scale = float(reread_scale)
        self._pending = collections.OrderedDict()  # track id -> (crop, box), oldest first
        self._max_pending = int(max_pending)
        self._texts = {}  # track id -> (text, score)
        self._asked = {}  # track id -> box (x, y, w, h) it was last queued with
        self._cond = threading.Condition()
        self._stop = False
        self._busy = False
        self.reads = 0  # crops recognized
        self.error = None
        self._thread = threading.Thread(target=self._work, name="textloc-reader", daemon=True)
        self._thread.start()

    def submit(self, image, regions, tracks) -> None:
        """Queue the confirmed ``tracks`` of this frame that need reading (``regions``: the frame's
        detections, which the tracks' ``detection`` indices point into)."""
        for t in tracks:
            if t.detection is None or t.missed:
                continue
            box = (t.x, t.y, t.w, t.h)
            last = self._asked.get(t.track_id)
            if last is not None and t.w <= self.reread_scale * last[2] and t.h <= self.reread_scale * last[3]:
                continue
            crop = extract(image, regions[t.detection], height=self.recognizer.height)
            with self._cond:
                self._pending.pop(t.track_id, None)
                self._pending[t.track_id] = crop
                while len(self._pending) > self._max_pending:
                    dropped, _ = self._pending.popitem(last=False)
                    self._asked.pop(dropped, None)  # ask again next time
                self._asked[t.track_id] = box
                self._cond.notify()

    def texts(self) -> dict:
        """``{track id: (text, score)}`` of every track read so far (a copy)."""
        with self._cond:
            return dict(self._texts)

    def _work(self):
        from ._loop import _lower_priority

        _lower_priority()  # (recognition fills the gaps between frames; detection goes first)
        while True:
            with self._cond:
                while not self._pending and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                track_id, crop = self._pending.popitem(last=False)
                self._busy = True
            try:
                text, score = self.recognizer.recognize([crop])[0]
            except Exception as exc:  # reported by the loop; reading stops, detection goes on
                self.error = exc
                return
            finally:
                with self._cond:
                    self._busy = False
            with self._cond:
                self._texts[track_id] = (text, float(score))
                self.reads += 1

    def close(self, *, drain: bool = False, timeout: float = 10.0) -> None:
        """Stop the worker, after the queued and current crops when ``drain`` (at most ``timeout`` s)."""
        t_end = time.monotonic() + timeout
        while drain and time.monotonic() < t_end and self.error is None:
            with self._cond:
                if not self._pending and not self._busy:
                    break
            time.sleep(0.01)
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(max(0.0, t_end - time.monotonic()))
