"""A small YAML emitter reproducing the block style yaml-cpp gives rosbag2's ``metadata.yaml``.

rosbag2 writes its metadata and its QoS strings with ``YAML::Dump`` / ``operator<<`` of yaml-cpp:
block mappings and sequences indented by two spaces (a sequence under a key is indented too),
``~`` for null, ``""`` for an empty string, ``[]`` / ``{}`` for empty collections, ``true`` /
``false``, and no newline after the last line. Any YAML parser reads the result; emitting the
same layout keeps our bags byte-for-byte comparable with ``ros2 bag record`` output.
"""

from __future__ import annotations

import json
import re
from typing import Any

import yaml

__all__ = ['dump']

_PLAIN = re.compile(r'^[A-Za-z0-9_/.][A-Za-z0-9_./@+-]*$')


def _scalar(value: Any) -> str:
    """One scalar in yaml-cpp's spelling."""
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if _PLAIN.match(text) and yaml.safe_load(text) == text:
        return text
    return json.dumps(text)


def _lines(node: Any, indent: int) -> list[str]:
    """Lines of a non-empty mapping or sequence, starting at column ``indent``."""
    pad = ' ' * indent
    out: list[str] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if isinstance(value, (dict, list)) and value:
                out.append(f'{pad}{_scalar(key)}:')
                out += _lines(value, indent + 2)
            else:
                out.append(f'{pad}{_scalar(key)}: {_inline(value)}')
        return out
    for item in node:
        if isinstance(item, (dict, list)) and item:
            sub = _lines(item, indent + 2)
            out.append(f'{pad}- {sub[0][indent + 2:]}')
            out += sub[1:]
        else:
            out.append(f'{pad}- {_inline(item)}')
    return out


def _inline(value: Any) -> str:
    """A scalar or an empty collection on the line of its key."""
    if isinstance(value, dict):
        return '{}'
    if isinstance(value, list):
        return '[]'
    return _scalar(value)


def dump(node: Any) -> str:
    """Emit ``node`` as yaml-cpp's ``YAML::Dump`` would.

    Parameters
    ----------
    node : dict, list or scalar
        Plain data: dicts (their order is kept), lists, str, int, float, bool, None.

    Returns
    -------
    str
        The YAML text, without a trailing newline.
    """
    if isinstance(node, (dict, list)) and node:
        return '\n'.join(_lines(node, 0))
    return _inline(node)
