"""rosbag2's ``metadata.yaml`` (version 9, ROS 2 Jazzy) for a single-file MCAP bag.

Field order and content follow ``convert<rosbag2_storage::BagMetadata>::encode`` in
``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: the file is
``{rosbag2_bagfile_information: <BagMetadata>}``; the MCAP ``rosbag2`` metadata record carries the
inner ``<BagMetadata>`` as ``serialized_metadata``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .atomic import write_atomic
from .rosbag2_yaml import dump

__all__ = ['METADATA_VERSION', 'ROS_DISTRO', 'NO_MESSAGES_START_NS', 'TopicRecord', 'bag_metadata',
           'metadata_file_text', 'write_metadata_file']

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
NO_MESSAGES_START_NS = 2**63 - 1
"""``starting_time`` rosbag2 reports while a bag has no message (``nanoseconds::max()``)."""


@dataclass
class TopicRecord:
    """One topic of a bag: its metadata and how many messages it holds.

    Parameters
    ----------
    name : str
        Topic name, e.g. ``/odom``.
    type : str
        ``pkg/msg/Type``.
    offered_qos_profiles : list of dict
        rosbag2 version-9 QoS dicts (see :mod:`drone_density_ros.io.qos`).
    type_description_hash : str
        ``RIHS01_...``.
    serialization_format : str
        Always ``cdr`` for ROS 2.
    message_count : int
        Messages of the topic counted in the metadata.
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ''
    serialization_format: str = 'cdr'
    message_count: int = 0


def bag_metadata(file_name: str, topics: list[TopicRecord], start_ns: int | None, end_ns: int | None,
                 custom_data: dict[str, str] | None = None, ros_distro: str = ROS_DISTRO) -> dict[str, Any]:
    """The ``BagMetadata`` mapping of a one-file MCAP bag.

    Parameters
    ----------
    file_name : str
        The MCAP file name relative to the bag folder (``<name>_0.mcap``).
    topics : list of TopicRecord
        Topics in the order they were created, with their message counts.
    start_ns, end_ns : int or None
        Log time of the first and last message [ns]; ``None`` when there is none.
    custom_data : dict of str to str, optional
        rosbag2's free key/value ``custom_data`` (``~`` when empty).
    ros_distro : str
        ROS distribution recorded in the bag.

    Returns
    -------
    dict
        Keys in rosbag2's order: version, storage_identifier, duration, starting_time,
        message_count, topics_with_message_count, compression_format, compression_mode,
        relative_file_paths, files, custom_data, ros_distro.
    """
    count = sum(t.message_count for t in topics)
    if start_ns is None or end_ns is None:
        start, duration = NO_MESSAGES_START_NS, 0
    else:
        start, duration = int(start_ns), max(0, int(end_ns) - int(start_ns))
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name, 'type': t.type, 'serialization_format': t.serialization_format,
                                'offered_qos_profiles': t.offered_qos_profiles,
                                'type_description_hash': t.type_description_hash},
             'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{'path': file_name, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': count}],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro,
    }


def metadata_file_text(metadata: dict[str, Any]) -> str:
    """The text of ``metadata.yaml`` for a ``BagMetadata`` mapping (yaml-cpp layout).

    Parameters
    ----------
    metadata : dict
        As returned by :func:`bag_metadata`.

    Returns
    -------
    str
        ``rosbag2_bagfile_information:`` and the indented mapping.
    """
    return dump({'rosbag2_bagfile_information': metadata})


def write_metadata_file(folder: str | os.PathLike, metadata: dict[str, Any]) -> Path:
    """Write ``<folder>/metadata.yaml`` atomically (temporary file, fsync, rename).

    A crash while writing leaves the previous ``metadata.yaml`` intact, and a failed write (a full disk, a
    vanished folder) leaves no temporary file behind (:func:`.atomic.atomic_path`).

    Parameters
    ----------
    folder : str or os.PathLike
        The bag folder.
    metadata : dict
        As returned by :func:`bag_metadata`.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    OSError
        If the file cannot be written (the caller wraps it in its own error).
    """
    return write_atomic(Path(folder) / 'metadata.yaml', metadata_file_text(metadata))
