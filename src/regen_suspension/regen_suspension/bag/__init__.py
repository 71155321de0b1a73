"""Rosbag2-compatible MCAP bags: write, read, check and recover them without ROS.

A bag is a directory holding ``metadata.yaml`` (rosbag2's format, version 9) and one
``<bag name>_0.mcap`` file in the ``ros2`` MCAP profile, as ``ros2 bag record -s mcap``
writes on Jazzy, so ``ros2 bag info`` / ``ros2 bag play``, rosbags' ``AnyReader``, the
``mcap`` library and Rerun all open it. The MCAP format is the ``mcap`` library's; this
package keeps what it cannot do:

* :mod:`~regen_suspension.bag.rosbag2`: the bag directory, ``metadata.yaml`` v9 with QoS,
  message definitions and type hashes;
* :mod:`~regen_suspension.bag.writer`: chunks closed with ``Writer.flush()`` every 0.5 s of
  sim time, so a SIGKILL loses at most that; a full disk closes the bag as far as it got;
* :mod:`~regen_suspension.bag.reader`: messages in log-time order, every damaged chunk
  skipped and reported with what it held;
* :mod:`~regen_suspension.bag.index` and :mod:`~regen_suspension.bag.limits`: the summary
  or a record-by-record scan with the library's ``StreamReader``, within stated memory
  bounds on hostile length fields and decompressed sizes;
* :mod:`~regen_suspension.bag.recovery`: ``record --recover`` and closing a cut file.

Times. ``log_time`` (rosbag2's receive time) is *sim time* (ns): the recorder stamps a
message with its own ``header.stamp`` (or, for ``rosgraph_msgs/Clock``, its ``clock``), read
straight from the serialized bytes (:func:`leading_stamp_reader`); ``publish_time`` holds
the same. Messages are indexed by it, so readers and replay see them in sim-time order.

Nothing here imports rclpy: the recorder and the replayer wire these classes to ROS.
"""

from regen_suspension.bag.index import Loss
from regen_suspension.bag.limits import MAGIC as MCAP_MAGIC
from regen_suspension.bag.limits import (
    MAX_CHUNK_BYTES,
    MAX_CHUNK_RATIO,
    MAX_PENDING_BYTES,
    MIN_CHUNK_LIMIT,
    chunk_size_limit,
)
from regen_suspension.bag.reader import BagMessage, BagReader
from regen_suspension.bag.recovery import RecoveryReport, close_in_place, recover_bag
from regen_suspension.bag.rosbag2 import (
    COMPRESSIONS,
    METADATA_FILE,
    NS_PER_S,
    BagError,
    StampReader,
    TopicInfo,
    bag_metadata,
    default_bag_name,
    leading_stamp_reader,
    message_definition,
    parse_topic_list,
    qos_profile_dict,
    write_metadata_file,
)
from regen_suspension.bag.writer import (
    BagWriteError,
    BagWriter,
    McapFileWriter,
    StorageOptions,
    check_bag_dir,
)

__all__ = [
    "COMPRESSIONS",
    "MAX_CHUNK_BYTES",
    "MAX_CHUNK_RATIO",
    "MAX_PENDING_BYTES",
    "MCAP_MAGIC",
    "METADATA_FILE",
    "MIN_CHUNK_LIMIT",
    "NS_PER_S",
    "BagError",
    "BagMessage",
    "BagReader",
    "BagWriteError",
    "BagWriter",
    "Loss",
    "McapFileWriter",
    "RecoveryReport",
    "StampReader",
    "StorageOptions",
    "TopicInfo",
    "bag_metadata",
    "check_bag_dir",
    "chunk_size_limit",
    "close_in_place",
    "default_bag_name",
    "leading_stamp_reader",
    "message_definition",
    "parse_topic_list",
    "qos_profile_dict",
    "recover_bag",
    "write_metadata_file",
]
