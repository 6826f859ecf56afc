"""Reading YAML someone hands us (scenario files, the scenario and metadata stored in a bag): safe and bounded.

:class:`BoundedLoader` is a :class:`yaml.SafeLoader` (plain data only, never arbitrary
objects) that also refuses what would make a small file cost unbounded time or memory, and
a duplicated key, which YAML would otherwise resolve silently to the last value:

* a file larger than :attr:`YAMLLimits.max_bytes` (refused before reading more of it);
* bytes that are not UTF-8 (the message names the byte offset);
* nesting deeper than :attr:`YAMLLimits.max_depth`, more than :attr:`YAMLLimits.max_nodes`
  nodes (scalars, lists, mappings), more than :attr:`YAMLLimits.max_aliases` aliases
  (``*name``), or a document whose size after alias expansion -- an alias counts as the size
  of what it refers to, so the "billion laughs" of nested aliases is caught while it is
  being read -- exceeds :attr:`YAMLLimits.max_expanded_nodes`; a recursive alias;
* a key given twice in one mapping (the message names the key and both lines).

The limits are sized from this package's pure-Python YAML parser, which reads about 20,000
nodes or 1 MiB of text per second on the 2-core reference machine: the largest shipped
scenario has about 60 nodes and a listed scenario of 1000 drones about 13,000, so every
legitimate file is far inside them and the worst refused one costs about a second. Every
refusal is a :class:`~.config_checks.ConfigError` whose ``field`` is the source (a file
name) and whose message is one line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import yaml
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from .config_checks import ConfigError, clip, shown

__all__ = ['YAMLLimits', 'SCENARIO_LIMITS', 'BAG_METADATA_LIMITS', 'BoundedLoader', 'parse_yaml', 'read_yaml_file']


@dataclass(frozen=True)
class YAMLLimits:
    """What :class:`BoundedLoader` accepts at most."""

    max_bytes: int = 1 << 20
    """File size [bytes] (1 MiB: about a second of parsing; a listed scenario of 1000 drones is 70 KiB)."""
    max_depth: int = 32
    """Nesting of lists and mappings (the scenario format needs 5)."""
    max_nodes: int = 20_000
    """Scalars, lists and mappings as written (about a second of parsing)."""
    max_aliases: int = 1_000
    """Aliases (``*name``)."""
    max_expanded_nodes: int = 100_000
    """Nodes after alias expansion: an alias counts as the size of the node it refers to."""


SCENARIO_LIMITS = YAMLLimits()
"""Scenario files and the scenario text stored in a bag."""

BAG_METADATA_LIMITS = YAMLLimits(max_bytes=16 << 20, max_nodes=400_000, max_expanded_nodes=400_000)
"""A bag's ``metadata.yaml`` and the QoS profiles in its channels: one entry per topic and file, so larger
(rosbag2 writes about 30 nodes per topic; 400,000 nodes take about 20 s to parse)."""

_MERGE_TAG = 'tag:yaml.org,2002:merge'


class _Refused(yaml.MarkedYAMLError):
    """A limit or a duplicate key, at ``problem_mark``."""


class BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the limits of :class:`YAMLLimits` and no duplicate keys (see the module docstring)."""

    def __init__(self, stream, limits: YAMLLimits = SCENARIO_LIMITS):
        super().__init__(stream)
        self.limits = limits
        self._depth = 0
        self._nodes = 0
        self._aliases = 0
        self._sizes: dict[int, int] = {}      # id(node) -> its size after alias expansion, once composed

    def _refuse(self, problem: str, mark) -> None:
        raise _Refused(problem=problem, problem_mark=mark)

    def compose_node(self, parent, index):
        """Count, bound and size every node as it is composed (before anything is built from it)."""
        event = self.peek_event()
        lim = self.limits
        if isinstance(event, yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > lim.max_aliases:
                self._refuse(f'more than {lim.max_aliases} aliases (the limit)', event.start_mark)
            node = super().compose_node(parent, index)
            if id(node) not in self._sizes:
                self._refuse(f'the alias *{clip(event.anchor, 40)} refers to a node that contains it '
                             '(recursive aliases are refused)', event.start_mark)
            return node
        self._nodes += 1
        if self._nodes > lim.max_nodes:
            self._refuse(f'more than {lim.max_nodes} nodes (the limit)', event.start_mark)
        nested = isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent))
        self._depth += nested
        if self._depth > lim.max_depth:
            self._refuse(f'nested deeper than {lim.max_depth} levels (the limit)', event.start_mark)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= nested
        self._sizes[id(node)] = size = 1 + self._children_size(node)
        if size > lim.max_expanded_nodes:
            self._refuse(f'more than {lim.max_expanded_nodes} nodes with the aliases expanded (the limit; an alias '
                         'counts as the size of what it refers to)', event.start_mark)
        return node

    def _children_size(self, node) -> int:
        if isinstance(node, SequenceNode):
            return sum(self._sizes[id(child)] for child in node.value)
        if isinstance(node, MappingNode):
            return sum(self._sizes[id(k)] + self._sizes[id(v)] for k, v in node.value)
        return 0

    def compose_mapping_node(self, anchor):
        """A mapping, refused when one key is given twice (merge keys ``<<`` aside)."""
        node = super().compose_mapping_node(anchor)
        seen: dict[Any, ScalarNode] = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, ScalarNode) or key_node.tag == _MERGE_TAG:
                continue
            key = self.construct_object(key_node)
            try:
                first = seen.setdefault(key, key_node)
            except TypeError:                 # an unhashable key: SafeLoader's own error follows
                continue
            if first is not key_node:
                self._refuse(f'duplicate key {shown(key)} (first on line {first.start_mark.line + 1}; '
                             'YAML would silently keep the last value)', key_node.start_mark)
        return node


def _one_line(exc: yaml.YAMLError) -> str:
    """A PyYAML error as one line: what, and where (line and column, 1-based)."""
    if isinstance(exc, yaml.reader.ReaderError):
        return (f'unacceptable character #x{exc.character:04x} at character offset {exc.position} '
                '(control characters are not allowed in YAML)')
    if isinstance(exc, yaml.MarkedYAMLError):
        what = '; '.join(p for p in (exc.context, exc.problem) if p) or 'invalid YAML'
        mark = exc.problem_mark or exc.context_mark
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark is not None else ''
        return ' '.join(f'{what}{where}'.split())
    return ' '.join(str(exc).split())


def parse_yaml(data: bytes | str, source: str, limits: YAMLLimits = SCENARIO_LIMITS) -> Any:
    """The one YAML document of ``data`` as plain Python data, within ``limits``.

    Parameters
    ----------
    data : bytes or str
        The document (bytes must be UTF-8).
    source : str
        What it is, for the messages (a file name): the ``field`` of the :class:`ConfigError`.
    limits : YAMLLimits
        What is accepted at most.

    Raises
    ------
    ConfigError
        One line: too large, not UTF-8, not valid YAML, a limit, a duplicate key.
    """
    if len(data) > limits.max_bytes:
        raise ConfigError(source, f'larger than {limits.max_bytes} bytes (the limit)')
    if isinstance(data, bytes):
        try:
            data = data.decode('utf-8')
        except UnicodeDecodeError as exc:
            raise ConfigError(source, f'not UTF-8 text: byte 0x{data[exc.start]:02x} at byte offset {exc.start} '
                                      f'({exc.reason})') from None
    loader = None
    try:
        loader = BoundedLoader(data, limits)
        return loader.get_single_data()
    except _Refused as exc:
        raise ConfigError(source, _one_line(exc)) from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, f'not valid YAML: {_one_line(exc)}') from None
    except ValueError as exc:                 # Python refuses to convert an integer of more than 4300 digits
        what = 'an integer of more than 4300 digits' if 'integer string conversion' in str(exc) else clip(str(exc))
        raise ConfigError(source, f'not valid YAML: {what}') from None
    finally:
        if loader is not None:
            loader.dispose()


def read_yaml_file(path: str | os.PathLike, limits: YAMLLimits = SCENARIO_LIMITS, source: str | None = None) -> Any:
    """:func:`parse_yaml` of a file, reading no more than ``limits.max_bytes + 1`` bytes of it.

    Raises ``OSError`` when the file cannot be read (the caller says what it was for) and
    :class:`ConfigError` (field ``source``, default the path) for what :func:`parse_yaml` refuses.
    """
    with open(path, 'rb') as fp:
        data = fp.read(limits.max_bytes + 1)
    return parse_yaml(data, str(path) if source is None else source, limits)

