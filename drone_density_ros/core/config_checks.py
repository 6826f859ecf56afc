"""Typed field checks for configuration input: every error names the field and the problem.

Used by the scenario loader, the domain parser and the nodes' parameter validation, so a
bad value gets the same message wherever it comes from.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    'ConfigError', 'expect_mapping', 'expect_number', 'expect_int', 'expect_bool', 'expect_choice',
    'expect_vector', 'expect_str', 'reject_unknown',
]


class ConfigError(ValueError):
    """Invalid configuration; ``field`` is the dotted path of the offending value."""

    def __init__(self, field: str, problem: str):
        super().__init__(f'{field}: {problem}')
        self.field = field
        self.problem = problem


def expect_mapping(value: Any, field: str) -> Mapping:
    """``value`` must be a mapping (YAML dictionary)."""
    if not isinstance(value, Mapping):
        raise ConfigError(field, f'must be a mapping, got {type(value).__name__}')
    return value


def reject_unknown(spec: Mapping, allowed: Iterable[str], field: str) -> None:
    """Refuse keys outside ``allowed``, suggesting the closest known key."""
    allowed = set(allowed)
    for key in spec:
        if key not in allowed:
            hint = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            more = f" (did you mean '{hint[0]}'?)" if hint else f" (known keys: {', '.join(sorted(allowed))})"
            path = f'{field}.{key}' if field else str(key)
            raise ConfigError(path, f'unknown key{more}')


def expect_number(value: Any, field: str, *, positive: bool = False, nonnegative: bool = False,
                  minimum: float | None = None, maximum: float | None = None) -> float:
    """A finite real number (bools refused), optionally > 0, >= 0 or within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(field, f'must be a number, got {type(value).__name__} {value!r}')
    x = float(value)
    if not math.isfinite(x):
        raise ConfigError(field, f'must be finite, got {x}')
    if positive and x <= 0:
        raise ConfigError(field, f'must be positive, got {x:g}')
    if nonnegative and x < 0:
        raise ConfigError(field, f'must be non-negative, got {x:g}')
    if minimum is not None and x < minimum:
        raise ConfigError(field, f'must be >= {minimum:g}, got {x:g}')
    if maximum is not None and x > maximum:
        raise ConfigError(field, f'must be <= {maximum:g}, got {x:g}')
    return x


def expect_int(value: Any, field: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (bools and floats refused) within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(field, f'must be an integer, got {type(value).__name__} {value!r}')
    n = int(value)
    if minimum is not None and n < minimum:
        raise ConfigError(field, f'must be >= {minimum}, got {n}')
    if maximum is not None and n > maximum:
        raise ConfigError(field, f'must be <= {maximum}, got {n}')
    return n


def expect_bool(value: Any, field: str) -> bool:
    """A boolean."""
    if not isinstance(value, bool):
        raise ConfigError(field, f'must be true or false, got {type(value).__name__} {value!r}')
    return value


def expect_str(value: Any, field: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ConfigError(field, f'must be a string, got {type(value).__name__} {value!r}')
    return value


def expect_choice(value: Any, field: str, choices: Iterable[str]) -> str:
    """One of ``choices``."""
    choices = list(choices)
    if value not in choices:
        raise ConfigError(field, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def expect_vector(value: Any, field: str, length: int = 3) -> np.ndarray:
    """A list of ``length`` finite numbers, returned as a float array."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
        raise ConfigError(field, f'must be a list of {length} numbers, got {type(value).__name__} {value!r}')
    if len(value) != length:
        raise ConfigError(field, f'must have {length} components, got {len(value)}')
    return np.array([expect_number(v, f'{field}[{i}]') for i, v in enumerate(value)], dtype=float)
