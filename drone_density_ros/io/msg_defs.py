"""Message definitions for MCAP schemas, exactly as rosbag2 writes them (no ROS graph, no rclpy).

rosbag2's MCAP plugin (``rosbag2_storage_mcap/src/message_definition_cache.cpp``) stores a
``ros2msg`` schema whose text is the type's own ``.msg`` file followed, for every dependency, by
a newline, a line of 80 ``=``, a line ``MSG: pkg/Type`` and that dependency's ``.msg`` file. Dependencies are
taken depth first, each once; within one definition they are visited in the sorted order of a
``std::set<std::string>``, which is what this module reproduces. The type hash (``RIHS01_...``)
comes from the ``<share>/<pkg>/msg/<Type>.json`` file the rosidl generators install next to the
``.msg`` file.
"""

from __future__ import annotations

import functools
import json
import os
import re
from pathlib import Path

from .errors import MessageDefinitionError

__all__ = ['PRIMITIVE_TYPES', 'SEPARATOR', 'split_type_name', 'msg_file', 'msg_dependencies',
           'schema_text', 'type_hash']

SEPARATOR = '=' * 80
"""The line between two definitions of a ``ros2msg`` schema."""

PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})
"""Built-in field types of the ``.msg`` language, which are never dependencies."""

_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
_FIELD_TYPE = re.compile(r'^([a-zA-Z0-9_/]+)(?:<=\d+)?(?:\[[^\]]*\])?$')


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``) into package, interface folder and type.

    Parameters
    ----------
    type_name : str
        A ROS 2 interface name such as ``nav_msgs/msg/Odometry`` or ``std_msgs/Header``.

    Returns
    -------
    tuple of str
        ``(package, folder, type)``, e.g. ``('nav_msgs', 'msg', 'Odometry')``.

    Raises
    ------
    MessageDefinitionError
        If the name is not of either form.
    """
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise MessageDefinitionError(f'{type_name!r} is not a ROS message type name of the form pkg/msg/Type')
    return match.group(1), match.group(2) or 'msg', match.group(3)


def _share_directory(package: str) -> Path:
    """The share directory of ``package`` through the ament index (AMENT_PREFIX_PATH)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # ament_index_python is pure Python, but the analysis tools must not need it
        for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
            marker = Path(prefix, 'share', 'ament_index', 'resource_index', 'packages', package)
            if marker.is_file():
                return Path(prefix, 'share', package)
        raise MessageDefinitionError(f'package {package!r} is not in the ament index (AMENT_PREFIX_PATH)') from None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError):
        raise MessageDefinitionError(f'package {package!r} is not in the ament index (AMENT_PREFIX_PATH); '
                                     'source scripts/env.sh or the ROS setup file') from None


def msg_file(type_name: str, suffix: str = '.msg') -> Path:
    """Path of the installed interface file of ``type_name``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.
    suffix : str
        ``'.msg'`` for the definition, ``'.json'`` for the type description with its hashes.

    Returns
    -------
    pathlib.Path
        ``<share>/<pkg>/msg/<Type><suffix>``, which exists.

    Raises
    ------
    MessageDefinitionError
        If the package or the file is not installed.
    """
    package, folder, name = split_type_name(type_name)
    path = _share_directory(package) / folder / f'{name}{suffix}'
    if not path.is_file():
        raise MessageDefinitionError(f'no {suffix} file for {type_name!r}: {str(path)!r} does not exist')
    return path


def msg_dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as rosbag2 names them, sorted.

    Comments (from ``#``) and constants (``uint8 FOO=1``) are handled: only the type token of each
    field line counts. Array and bound suffixes (``[36]``, ``[]``, ``[<=3]``, ``<=10``) are removed.
    A type without a package (``Vector3``) belongs to ``package``; a qualified type
    (``std_msgs/Header``) is kept as written.

    Parameters
    ----------
    text : str
        The content of a ``.msg`` file.
    package : str
        The package the file belongs to.

    Returns
    -------
    list of str
        Dependency names like ``geometry_msgs/Vector3``, each once, in sorted order (rosbag2 keeps
        them in a ``std::set``).
    """
    found = set()
    for line in text.splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2:
            continue
        match = _FIELD_TYPE.match(tokens[0])
        if not match or match.group(1) in PRIMITIVE_TYPES:
            continue
        base = match.group(1)
        found.add(base if '/' in base else f'{package}/{base}')
    return sorted(found)


@functools.cache
def _definition(type_name: str) -> tuple[str, tuple[str, ...]]:
    """The ``.msg`` text of ``type_name`` and its direct dependencies (cached)."""
    path = msg_file(type_name)
    text = path.read_text(encoding='utf-8')
    return text, tuple(msg_dependencies(text, split_type_name(type_name)[0]))


@functools.cache
def schema_text(type_name: str) -> str:
    """The ``ros2msg`` schema text rosbag2 stores for ``type_name``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``geometry_msgs/msg/AccelStamped``.

    Returns
    -------
    str
        The type's ``.msg`` text, then for each dependency (depth first, each once)
        a newline, a line of 80 ``=``, a line ``MSG: pkg/Type`` and the dependency's ``.msg`` text.

    Raises
    ------
    MessageDefinitionError
        If a definition is missing or the dependencies nest deeper than 50 levels.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f'reached the maximum recursion depth resolving {type_name!r}')
        text, deps = _definition(name)
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                text += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
        return text

    return append(type_name, 50)


@functools.cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of ``type_name``, read from its installed ``.json`` type description.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    str
        ``RIHS01_`` followed by 64 hex digits, as in the ``topic_type_hash`` channel metadata.

    Raises
    ------
    MessageDefinitionError
        If the ``.json`` file is missing, unreadable or lists no hash for the type itself.
    """
    package, folder, name = split_type_name(type_name)
    full_name = f'{package}/{folder}/{name}'
    path = msg_file(type_name, '.json')
    try:
        entries = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
        hashes = [e['hash_string'] for e in entries if e.get('type_name') == full_name]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise MessageDefinitionError(f'cannot read the type hashes of {full_name!r} from {str(path)!r}: {err}') from None
    if not hashes or not str(hashes[0]).startswith('RIHS01_'):
        raise MessageDefinitionError(f'{str(path)!r} lists no RIHS01 hash for {full_name!r}')
    return hashes[0]
