"""Live text localization on a stream of frames: sources, the real-time loop and the browser view.

``textloc demo`` (and ``examples/live_demo.py``) is :func:`main`.  The pieces
are public so that a robot program can use them without the command line:

>>> import textloc
>>> from textloc.live import SynthSource, run
>>> from textloc.tracking import Tracker
>>> summary = run(SynthSource(320, 240, frames=3), textloc.TextLocalizer(), tracker=Tracker())
>>> summary.frames, summary.end_reason
(3, 'end of input')

A ROS bag's image topic is a source too (:class:`BagSource`, ``--input bag:PATH[:TOPIC]``), and
:class:`BagWriter` (``--bag-out``) writes the results back into a bag beside it.

Threads: capture (:class:`FrameGrabber`), detection + tracking (the caller of
:func:`run`), output (drawing, video and MJPEG encoding, JSON Lines), and the
HTTP server's (:class:`LiveServer`).  See ``textloc/live/_loop.py``.
"""

from ._app import build_parser, main, make_localizer
from ._loop import RunSummary, VideoOutput, draw_frame, run
from ._server import LiveServer, parse_serve
from ._sources import Frame, FolderSource, FrameGrabber, SynthSource, VideoSource, open_source
from ..bags import BagSource, BagWriter

__all__ = ["main", "build_parser", "make_localizer", "run", "RunSummary", "VideoOutput", "draw_frame",
           "LiveServer", "parse_serve", "Frame", "FrameGrabber", "SynthSource", "VideoSource", "FolderSource",
           "open_source", "BagSource", "BagWriter"]
