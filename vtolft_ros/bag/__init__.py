# SPDX-License-Identifier: Apache-2.0
"""rosbag2 (Jazzy, MCAP storage) bags written and read without rosbag2.

* :mod:`.msgdefs` — complete ``ros2msg`` definitions and ``RIHS01`` hashes, as rosbag2 stores them.
* :mod:`.writer` — :class:`BagWriter` (serialized CDR in), :func:`write_metadata_from_mcap`
  (rebuild/recover ``metadata.yaml``).
* :mod:`.sim_bag` — an in-process run as the same bag the ROS loop records (the :mod:`vtolft_ros.wire` codecs).
* :mod:`.reader` — :func:`open_bag` / :class:`BagReader`: streaming, log-time ordered, decodes with
  the bag's own schemas, reads truncated (killed-writer) files.
* :mod:`.recorder` — the ``recorder`` node (``python -m vtolft_ros.bag.recorder``).

Importing this package does not import rclpy.
"""

from vtolft_ros.bag.msgdefs import message_definition, type_hash
from vtolft_ros.bag.reader import BagReader, open_bag, read_series
from vtolft_ros.bag.writer import (DEFAULT_QOS_PROFILES_YAML, BagWriter, qos_profile, qos_profiles_yaml,
                                   write_metadata_from_mcap)

__all__ = ["message_definition", "type_hash", "BagReader", "open_bag", "read_series", "BagWriter",
           "write_metadata_from_mcap", "qos_profile", "qos_profiles_yaml", "DEFAULT_QOS_PROFILES_YAML"]
