"""Decode CDR messages of an MCAP file with the ``ros2msg`` schemas stored in it (mcap-ros2-support)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mcap_ros2.decoder import DecoderFactory

__all__ = ['decoder_cache']


def decoder_cache() -> Callable[[Any, Any, Any], Any]:
    """A function ``decode(schema, channel, message)`` with one cached mcap-ros2 decoder per schema.

    Returns
    -------
    callable
        ``decode(schema, channel, message) -> object``; raises ``ValueError`` for a channel
        without a ``ros2msg`` schema or without CDR encoding.
    """
    factory = DecoderFactory()

    def decode(schema, channel, message):
        decoder = factory.decoder_for(channel.message_encoding, schema)
        if decoder is None:
            encoding = schema.encoding if schema else 'no schema'
            raise ValueError(f'no ROS 2 decoder for topic {channel.topic!r} '
                             f'(message encoding {channel.message_encoding!r}, schema {encoding!r})')
        return decoder(message.data)

    return decode
