"""Shared pieces of the command-line tools: error reporting, JSON output, scenario overrides, output files.

Exit statuses of every tool: 0 done, 1 the run failed (e.g. separation violations, a node died),
2 bad input (one line on stderr, nothing run), :data:`OUTPUT_FAULT` = 3 the run finished and its
summary is on stdout, but some of its output files could not be written (a full disk, a read-only
or vanished folder; one line on stderr says which and why; nothing half-written is left).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.config_checks import ConfigError, clip
from ..core.limits import check_run_size

__all__ = ['cli_main', 'to_jsonable', 'dump_json', 'override_scenario', 'write_outputs', 'OUTPUT_FAULT',
           'EXIT_STATUS_HELP', 'OneLineParser']

OUTPUT_FAULT = 3
"""Exit status: the run finished (its summary is on stdout) but some of its output files could not be written."""

EXIT_STATUS_HELP = ('exit status: 0 done, 1 the run failed, 2 bad input (one line on stderr), 3 the run finished '
                    'and its summary is on stdout but output files could not be written (full disk, read-only or '
                    'vanished folder; nothing half-written is left)')
"""The ``--help`` epilog line on exit statuses."""


class OneLineParser(argparse.ArgumentParser):
    """Argument errors become one-line :class:`ConfigError` messages (exit 2), not argparse's usage and error lines."""

    def error(self, message):
        """Raise the argument error as a :class:`ConfigError` (field ``arguments``)."""
        raise ConfigError('arguments', clip(message, 200))


def to_jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and non-finite floats into JSON-safe values."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def dump_json(value: Any, fp=None, indent: int = 2) -> str:
    """JSON text of ``value`` (numpy-aware); also written to ``fp`` when given."""
    text = json.dumps(to_jsonable(value), indent=indent)
    if fp is not None:
        fp.write(text + '\n')
    return text


def cli_main(func):
    """Decorate a ``main(argv) -> int`` so bad input exits 2 with one clear line, no traceback."""

    @functools.wraps(func)
    def wrapper(argv=None):
        try:
            code = func(sys.argv[1:] if argv is None else argv)
        except ConfigError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        except (FileNotFoundError, PermissionError, IsADirectoryError) as exc:
            print(f'error: {exc.filename}: {exc.strerror}', file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            return 130
        return 0 if code is None else int(code)

    def entry():
        sys.exit(wrapper())

    wrapper.entry = entry
    return wrapper


def override_scenario(scenario, overrides: dict[str, tuple[str, Any]]):
    """``scenario`` with command-line overrides, validated like the file (and against the run size limits).

    Parameters
    ----------
    scenario : drone_density_ros.core.scenario.Scenario
        The scenario read from its file.
    overrides : dict
        ``{flag: (field, value)}``, ``field`` one of ``mpc.<key>`` / ``run.<key>``; None values are not
        overrides.

    Raises
    ------
    ConfigError
        Naming the flag and the field: ``--horizon (mpc.horizon): must be <= 12, got 100000 (...)``.
    """
    changes: dict[str, dict] = {}
    flag_of = {}
    for flag, (name, value) in overrides.items():
        if value is not None:
            section, _, key = name.partition('.')
            changes.setdefault(section, {})[key] = value
            flag_of[name] = flag
    if not changes:
        return scenario
    try:
        sc = scenario.replace(**changes)
        check_run_size(sc.n, sc.dt, sc.run.time_limit_s)
    except ConfigError as exc:
        flag = flag_of.get(exc.field)
        raise ConfigError(f'{flag} ({exc.field})' if flag else exc.field, exc.problem) from None
    return sc


def write_outputs(folder: str | Path, files: dict[str, str | Callable[[Path], Any]]) -> str | None:
    """Write a run's output files into ``folder`` (created), each atomically; what could not be written is reported.

    Parameters
    ----------
    folder : str or Path
        The output folder.
    files : dict
        ``{name: text}`` or ``{name: write(path)}``, written in this order (put the small, important ones
        first: when the disk fills up, they may still fit). Each goes to a temporary file beside its final
        name and is renamed into place, or removed when writing fails (:mod:`..io.atomic`).

    Returns
    -------
    str or None
        None when everything was written, else one line: which files are missing, where and why.
    """
    from ..io.atomic import atomic_path, describe_write_error

    folder = Path(folder)
    lost, first = [], None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        lost, first = list(files), exc
    for name, content in files.items() if first is None else ():
        try:
            with atomic_path(folder / name) as tmp:
                if callable(content):
                    content(tmp)
                else:
                    tmp.write_text(content, encoding='utf-8')
        except OSError as exc:
            lost.append(name)
            first = first or exc
    if not lost:
        return None
    return (f'the run finished but {", ".join(lost)} could not be written to {folder}: {describe_write_error(first)} '
            '(the summary is on stdout)')
