"""ROS bags: camera frames in, text detections out (``bag:PATH[:TOPIC]`` inputs, ``--bag-out``).

Reads ROS 1 bags (``.bag``) and ROS 2 bags (a folder with ``metadata.yaml`` and ``.db3`` or
``.mcap`` storage, or the storage file itself) through the pure-Python ``rosbags`` package, the
optional extra ``ros`` (:data:`ROS_INSTALL`); without it, :func:`open_bag` raises
:class:`~textloc.batch.ExtraUnavailable` naming the install command.

* Frames: ``sensor_msgs/Image`` (mono8, bgr8, rgb8, bgra8, rgba8 and their 8UC1/8UC3/8UC4 aliases)
  and ``sensor_msgs/CompressedImage`` (JPEG, PNG...: decoded as :func:`textloc.read_image` decodes
  files, the pixel limit checked in the header first). 16-bit images (depth, mono16) and other
  encodings are refused with one line naming what was received and what is accepted; so is a
  message of more than :data:`textloc._image.MAX_FILE_PIXELS` pixels (checked before its pixels are
  touched). A refused message is one line; the rest of the bag is read.
* Damaged bags: a bag that ``rosbags`` cannot open because it is cut short (a copy that stopped, a
  recorder killed before it wrote the index) is read record by record up to the cut (ROS 1 and MCAP
  by their record structure, SQLite by its pages), then :class:`BagDamaged` says where it ends
  and how many frames were read.
* Results: :class:`BagWriter` writes a bag of the input's format holding the image topic copied
  byte for byte (every message, in order, with its bag time) and ``vision_msgs/Detection2DArray``
  results stamped with each frame's header, written at the frame's bag time; the message types
  are registered from their ``.msg`` definitions (:data:`VISION_MSGS_ROS2`,
  :data:`VISION_MSGS_ROS1`). The bag is written under a temporary name beside ``OUT`` and renamed
  when complete: ``OUT`` is never half-written.

Examples
--------
>>> parse_bag_spec("bag:run.bag:/camera/image_raw")
('run.bag', '/camera/image_raw', None)
>>> parse_bag_spec("bag:run.bag@30")
('run.bag', None, 30.0)
"""

from ._common import (COMPRESSED, DEFAULT_ANNOTATED_TOPIC, DEFAULT_RESULT_TOPIC, IMAGE, RAW_ENCODINGS, ROS_INSTALL,
                      VISION_MSGS_ROS1, VISION_MSGS_ROS2, BagDamaged, BagError, parse_bag_spec)
from ._frames import BagSource, DetectUnit, decode_frame, detect_units, frame_name, is_bag_spec, open_for_detect
from ._storage import BagMessage, BagReader, open_bag
from ._writer import BagWriter

__all__ = ["ROS_INSTALL", "BagError", "BagDamaged", "BagMessage", "BagReader", "BagSource", "BagWriter", "open_bag",
           "parse_bag_spec", "decode_frame", "frame_name", "RAW_ENCODINGS", "DEFAULT_RESULT_TOPIC",
           "DEFAULT_ANNOTATED_TOPIC", "VISION_MSGS_ROS1", "VISION_MSGS_ROS2", "IMAGE", "COMPRESSED", "DetectUnit",
           "is_bag_spec", "open_for_detect", "detect_units"]
