"""Typed field checks for configuration input: every error names the field and the problem.

Used by the scenario loader, the domain parser and the nodes' parameter validation, so a
bad value gets the same message wherever it comes from.
"""

from __future__ import annotations

import difflib
import math
import reprlib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

__all__ = [
    'ConfigError', 'expect_mapping', 'expect_number', 'expect_int', 'expect_bool', 'expect_choice',
    'expect_vector', 'expect_str', 'reject_unknown', 'shown', 'clip', 'SHOWN_CHARS',
]

SHOWN_CHARS = 80
"""The most characters of a value a message shows (``...`` beyond)."""


class _PlainRepr(reprlib.Repr):
    """``repr`` with bounded work and output, numpy values as the Python values they hold."""

    def __init__(self):
        super().__init__()
        self.maxlevel, self.maxlist, self.maxtuple, self.maxdict, self.maxset = 3, 6, 6, 4, 6
        self.maxstring = self.maxother = SHOWN_CHARS

    def repr1(self, x, level):
        if isinstance(x, np.ndarray):
            x = x.item() if x.ndim == 0 else list(x[:self.maxlist + 1])
        elif isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, int) and not isinstance(x, bool) and x.bit_length() > 50:     # beyond 10^15
            # (and never str() of a huge one: that takes quadratic time, past 4300 digits it raises)
            return f'{float(x):.6g}' if x.bit_length() <= 1000 else \
                f"{'a negative' if x < 0 else 'an'} integer of about {int(x.bit_length() * 0.30103) + 1} digits"
        return super().repr1(x, level)


_REPR = _PlainRepr()


def clip(text: str, limit: int = SHOWN_CHARS) -> str:
    """``text`` cut to at most ``limit`` characters, ending in ``...`` when cut."""
    text = str(text)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def shown(value: Any, limit: int = SHOWN_CHARS) -> str:
    """``value`` as a message shows it: plainly (``7.0``, never ``np.float64(7.0)``; strings quoted) and bounded
    (at most ``limit`` characters, ``...`` beyond), in bounded time whatever its size or nesting.
    """
    return clip(_REPR.repr(value), limit)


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
            name = clip(key if isinstance(key, str) else shown(key), 40)
            hint = difflib.get_close_matches(name, sorted(allowed), n=1)
            more = f" (did you mean '{hint[0]}'?)" if hint else f" (known keys: {', '.join(sorted(allowed))})"
            path = f'{field}.{name}' if field else name
            raise ConfigError(path, f'unknown key{more}')


def expect_number(value: Any, field: str, *, positive: bool = False, nonnegative: bool = False,
                  minimum: float | None = None, maximum: float | None = None) -> float:
    """A finite real number (bools refused), optionally > 0, >= 0 or within [minimum, maximum]."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(field, f'must be a number, got {type(value).__name__} {shown(value)}')
    try:
        x = float(value)
    except OverflowError:
        raise ConfigError(field, f'must be finite, got {shown(value)}') from None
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
        raise ConfigError(field, f'must be an integer, got {type(value).__name__} {shown(value)}')
    n = int(value)
    if minimum is not None and n < minimum:
        raise ConfigError(field, f'must be >= {minimum}, got {shown(n)}')
    if maximum is not None and n > maximum:
        raise ConfigError(field, f'must be <= {maximum}, got {shown(n)}')
    return n


def expect_bool(value: Any, field: str) -> bool:
    """A boolean."""
    if not isinstance(value, bool):
        raise ConfigError(field, f'must be true or false, got {type(value).__name__} {shown(value)}')
    return value


def expect_str(value: Any, field: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ConfigError(field, f'must be a string, got {type(value).__name__} {shown(value)}')
    return value


def expect_choice(value: Any, field: str, choices: Iterable[str]) -> str:
    """One of ``choices``."""
    choices = list(choices)
    if isinstance(value, (list, dict)) or value not in choices:
        raise ConfigError(field, f"must be one of {', '.join(map(repr, choices))}, got {shown(value)}")
    return value


def expect_vector(value: Any, field: str, length: int = 3) -> np.ndarray:
    """A list of ``length`` finite numbers, returned as a float array."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)):
        raise ConfigError(field, f'must be a list of {length} numbers, got {type(value).__name__} {shown(value)}')
    if len(value) != length:
        raise ConfigError(field, f'must have {length} components, got {len(value)}')
    return np.array([expect_number(v, f'{field}[{i}]') for i, v in enumerate(value)], dtype=float)
