"""Named, pluggable parts of the controller: MPC back-ends and safety filters.

A scenario names its back-end (``mpc.solver``) and its safety filter (``mpc.safety_filter``);
the controller (:mod:`.mpc`) builds them through the registries below, so adding one never
touches the engine, the nodes or the command-line tools. A name is resolved, in order:

1. a name registered in this process (:meth:`Registry.register`; e.g. from a test module);
2. a built-in name (``fast``, ``exact``; ``braking``, ``none``);
3. a name published by an installed distribution under the entry-point group
   ``drone_density_ros.backends`` / ``drone_density_ros.safety_filters`` (``pip install`` a
   package whose metadata declares ``my_backend = my_pkg.planner:MyBackend``);
4. a direct reference ``package.module:attribute`` importable on ``sys.path`` (works in every
   process of the graph: ``solver: my_planners.straight:StraightLine``).

What a factory is called with, and must return, is the contract of each part:
:class:`~.backends.Backend` for back-ends, :class:`~.safety_filter.SafetyFilter` for filters.
Built-ins are strings, imported on first use, so loading a scenario imports no solver.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from .config_checks import ConfigError, clip, shown

__all__ = ['Registry', 'BACKENDS', 'SAFETY_FILTERS']


class Registry:
    """Names -> factories of one kind of part (see the module docstring).

    Parameters
    ----------
    kind : str
        What the parts are, for messages (``'back-end'``).
    builtins : dict
        Built-in names -> ``'module:attribute'`` references.
    entry_point_group : str
        The entry-point group installed distributions may publish names under.
    """

    def __init__(self, kind: str, builtins: dict[str, str], entry_point_group: str):
        self.kind = kind
        self._builtins = dict(builtins)
        self._registered: dict[str, Callable] = {}
        self.entry_point_group = entry_point_group

    def register(self, name: str, factory: Callable, *, replace: bool = False) -> Callable:
        """Register ``factory`` under ``name`` in this process (returns it, so it can decorate a class)."""
        if not isinstance(name, str) or not name or ':' in name:
            raise ValueError(f'{self.kind} name: must be a non-empty string without ":", got {name!r}')
        if not replace and (name in self._registered or name in self._builtins):
            raise ValueError(f'{self.kind} {name!r} is already registered')
        if not callable(factory):
            raise TypeError(f'{self.kind} {name!r}: the factory must be callable')
        self._registered[name] = factory
        return factory

    def unregister(self, name: str) -> None:
        """Forget a name registered with :meth:`register` (built-ins stay)."""
        self._registered.pop(name, None)

    def _entry_points(self) -> dict:
        from importlib.metadata import entry_points

        return {ep.name: ep for ep in entry_points(group=self.entry_point_group)}

    def names(self) -> tuple[str, ...]:
        """Every name known now: built-in, registered, and published by installed distributions."""
        names = list(self._builtins) + [n for n in self._registered if n not in self._builtins]
        names += sorted(n for n in self._entry_points() if n not in names)
        return tuple(names)

    def resolve(self, name: str) -> Callable:
        """The factory of ``name`` (see the module docstring); raises ``ConfigError`` (field ``name``) naming
        what is wrong: an unknown name (with the known ones), or a reference that does not import.
        """
        if not isinstance(name, str) or not name:
            raise ConfigError(self.kind, f'must be a non-empty string, got {shown(name)}')
        if name in self._registered:
            return self._registered[name]
        if name in self._builtins:
            return _import_reference(self._builtins[name], self.kind)
        eps = self._entry_points()
        if name in eps:
            try:
                return eps[name].load()
            except Exception as exc:          # noqa: BLE001 - any import failure of a plug-in is its own problem
                raise ConfigError(self.kind, f'{shown(name)} (entry point {clip(eps[name].value)}) does not load: '
                                  f'{type(exc).__name__}: {clip(exc)}') from None
        if ':' in name:
            return _import_reference(name, self.kind)
        raise ConfigError(self.kind, f"unknown {self.kind} {shown(name)}: one of {', '.join(map(repr, self.names()))}, "
                          "or a reference 'package.module:attribute'")

    def check(self, value, field: str) -> str:
        """Scenario validation: ``value`` names a part that resolves; else ``ConfigError`` on ``field``."""
        try:
            self.resolve(value)
        except ConfigError as exc:
            raise ConfigError(field, exc.problem) from None
        return value


def _import_reference(ref: str, kind: str) -> Callable:
    module, _, attr = ref.partition(':')
    try:
        obj = importlib.import_module(module)
        for part in attr.split('.'):
            obj = getattr(obj, part)
    except Exception as exc:                  # noqa: BLE001 - report any failure to import a named part
        raise ConfigError(kind, f'{shown(ref)} does not import: {type(exc).__name__}: {clip(exc)}') from None
    if not callable(obj):
        raise ConfigError(kind, f'{shown(ref)} is not callable')
    return obj


BACKENDS = Registry('back-end', {
    'fast': 'drone_density_ros.core.backends.sqp:SQPBackend',
    'exact': 'drone_density_ros.core.backends.exact:ExactBackend',
    'distributed': 'drone_density_ros.core.backends.distributed:DistributedBackend',
}, 'drone_density_ros.backends')
"""MPC back-ends (``mpc.solver``): ``factory(problem, settings, pairs) -> Backend`` (:mod:`.backends`)."""

SAFETY_FILTERS = Registry('safety filter', {
    'braking': 'drone_density_ros.core.safety_filter:BrakingFilter',
    'none': 'drone_density_ros.core.safety_filter:SafetyFilter',
    'setpoint': 'drone_density_ros.core.setpoint:SetpointFilter',
}, 'drone_density_ros.safety_filters')
"""Safety filters (``mpc.safety_filter``): ``factory(problem, settings, pairs) -> SafetyFilter`` (:mod:`.safety_filter`)."""
