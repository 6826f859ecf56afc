"""ROS-independent MCAP I/O: write bags exactly as rosbag2's MCAP storage does, read, check and repair them.

Nothing here imports rclpy; message bytes come serialized (CDR) from the caller, and reading
decodes them with the schemas stored in the file (mcap + mcap-ros2-support).

- :mod:`.msg_defs` - ``ros2msg`` schema text and RIHS01 type hash of a message type
- :mod:`.qos` - QoS profiles in rosbag2's version-9 format
- :mod:`.bag_metadata` - ``metadata.yaml``
- :mod:`.bag_writer` - :class:`BagWriter`
- :mod:`.bag_reader` - :func:`read_bag`, :func:`topic_summary`
- :mod:`.bag_check` - :func:`check_bag`, :func:`recover_bag`
- :mod:`.odom_cdr` - nav_msgs/Odometry read and written as CDR bytes (the graph's hot path)
"""

import importlib

_EXPORTS = {
    'CheckReport': 'bag_check', 'check_bag': 'bag_check', 'recover_bag': 'bag_check',
    'BagMessage': 'bag_reader', 'read_bag': 'bag_reader', 'topic_summary': 'bag_reader',
    'BagWriter': 'bag_writer',
    'BagError': 'errors', 'BagReadError': 'errors', 'BagWriteError': 'errors', 'MessageDefinitionError': 'errors',
    'schema_text': 'msg_defs', 'type_hash': 'msg_defs',
}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    """The names above, imported on first use (PEP 562): every node imports :mod:`.odom_cdr`, and the
    bag stack (mcap, yaml, zstd) would otherwise add ~80 ms to each process's start-up.
    """
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    return getattr(importlib.import_module(f'.{module}', __name__), name)
