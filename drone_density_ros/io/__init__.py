"""ROS-independent MCAP I/O: write bags exactly as rosbag2's MCAP storage does, read, check and repair them.

Nothing here imports rclpy; message bytes come serialized (CDR) from the caller, and reading
decodes them with the schemas stored in the file (mcap + mcap-ros2-support).

- :mod:`.msg_defs` - ``ros2msg`` schema text and RIHS01 type hash of a message type
- :mod:`.qos` - QoS profiles in rosbag2's version-9 format
- :mod:`.bag_metadata` - ``metadata.yaml``
- :mod:`.bag_writer` - :class:`BagWriter`
- :mod:`.bag_reader` - :func:`read_bag`, :func:`topic_summary`
- :mod:`.bag_check` - :func:`check_bag`, :func:`recover_bag`
"""

from .bag_check import CheckReport, check_bag, recover_bag
from .bag_reader import BagMessage, read_bag, topic_summary
from .bag_writer import BagWriter
from .errors import BagError, BagReadError, BagWriteError, MessageDefinitionError
from .msg_defs import schema_text, type_hash

__all__ = ['BagWriter', 'BagMessage', 'read_bag', 'topic_summary', 'check_bag', 'recover_bag', 'CheckReport',
           'BagError', 'BagReadError', 'BagWriteError', 'MessageDefinitionError', 'schema_text', 'type_hash']
