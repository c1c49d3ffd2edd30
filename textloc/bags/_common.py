"""Names, errors and message types shared by the bag modules; ``bag:`` specs."""

from __future__ import annotations

import os
import re

import cv2

from ..batch import ExtraUnavailable
from ..errors import TextlocError

#: What ``bag:`` inputs and ``--bag-out`` need (the ``ros`` extra of pyproject.toml).
ROS_INSTALL = "pip install 'textloc[ros]' (from a checkout: pip install '.[ros]')"  # (as recognizers.INSTALL)
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
DEFAULT_RESULT_TOPIC = "/textloc/detections"
DEFAULT_ANNOTATED_TOPIC = "/textloc/annotated/compressed"
#: ``Image.encoding`` -> (channels, cv2 conversion to BGR or None)
RAW_ENCODINGS = {"mono8": (1, None), "8UC1": (1, None), "bgr8": (3, None), "8UC3": (3, None),
                 "rgb8": (3, cv2.COLOR_RGB2BGR), "bgra8": (4, cv2.COLOR_BGRA2BGR), "8UC4": (4, cv2.COLOR_BGRA2BGR),
                 "rgba8": (4, cv2.COLOR_RGBA2BGR)}
_ACCEPTED = ", ".join(RAW_ENCODINGS)
_SPEC_RATE = re.compile(r"@(\d+(?:\.\d+)?)$")

# vision_msgs 4.1 (ROS 2 Humble and later): the text can go in the hypothesis' string class_id
VISION_MSGS_ROS2 = {
    "vision_msgs/msg/Point2D": "float64 x\nfloat64 y\n",
    "vision_msgs/msg/Pose2D": "vision_msgs/Point2D position\nfloat64 theta\n",
    "vision_msgs/msg/BoundingBox2D": "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
                                                "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox2D bbox\nstring id\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}
# vision_msgs 0.0.2 (ROS 1 Noetic): the hypothesis id is an int64, so the text goes to a sibling topic
VISION_MSGS_ROS1 = {
    "vision_msgs/msg/BoundingBox2D": "geometry_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "int64 id\nfloat64 score\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/Detection2D": "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
                                   "vision_msgs/BoundingBox2D bbox\nsensor_msgs/Image source_img\n",
    "vision_msgs/msg/Detection2DArray": "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
}


class BagError(TextlocError, ValueError):
    """A bag that cannot be used: missing, not a bag, no such topic, several image topics..."""


class BagDamaged(TextlocError, OSError):
    """A bag cut short or damaged: the frames before the damage were read (``frames``)."""

    def __init__(self, message, frames=0):
        super().__init__(message)
        self.frames = frames


def _rosbags():
    try:
        import rosbags.rosbag1  # noqa: F401
        import rosbags.rosbag2  # noqa: F401
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise ExtraUnavailable(f"reading ROS bags needs the rosbags package; install it with: {ROS_INSTALL}") from None
    return rosbags


def parse_bag_spec(spec: str):
    """``bag:PATH[:TOPIC][@RATE]`` -> ``(path, topic or None, rate or None)``.

    The topic is what follows the last ``:`` when the text before it names an existing file or
    folder, or when it starts with ``/``; a topic without the leading ``/`` gets one.
    """
    spec = str(spec)
    if not spec.startswith("bag:"):
        raise BagError(f"a bag input starts with 'bag:', got {spec!r} (accepted: bag:PATH, bag:PATH:TOPIC)")
    rest, rate = spec[4:], None
    m = _SPEC_RATE.search(rest)
    if m and not os.path.exists(rest):
        rate = float(m.group(1))
        if not 0 < rate <= 1000:
            raise BagError(f"bag rate must be in (0, 1000] frames/s, got {m.group(1)!r}")
        rest = rest[: m.start()]
    path, topic = rest, None
    if not os.path.exists(rest) and ":" in rest:
        head, _, tail = rest.rpartition(":")
        if head and tail and (os.path.exists(head) or tail.startswith("/")):
            path, topic = head, tail if tail.startswith("/") else "/" + tail
    if not path:
        raise BagError(f"no bag path in {spec!r} (accepted: bag:PATH, bag:PATH:TOPIC)")
    return path, topic, rate


_TYPESTORES = {}


def _typestore(ros1: bool):
    """The standard type store of ROS 1 Noetic or ROS 2 Humble, with vision_msgs registered from the
    ``.msg`` definitions above (sensor_msgs/Image and CompressedImage are the same in every distro)."""
    ts = _TYPESTORES.get(ros1)
    if ts is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        types = {}
        for name, text in (VISION_MSGS_ROS1 if ros1 else VISION_MSGS_ROS2).items():
            types.update(get_types_from_msg(text, name))
        ts.register(types)
        _TYPESTORES[ros1] = ts
    return ts
