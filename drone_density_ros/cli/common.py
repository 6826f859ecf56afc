"""Shared pieces of the command-line tools: error reporting and JSON output."""

from __future__ import annotations

import functools
import json
import math
import sys
from typing import Any

import numpy as np

from ..core.config_checks import ConfigError

__all__ = ['cli_main', 'to_jsonable', 'dump_json']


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
