"""Writing a report folder: ``runs.csv``, markdown tables, outcome tallies, number formatting.

Everything here is a pure function of the run records, so a resumed sweep (all cache
hits) writes byte-identical files.
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from .cache import write_atomic
from .worker import OUTCOMES_ALL

__all__ = ['write_csv', 'read_csv', 'parse_cell', 'load_runs', 'md_table', 'outcome_counts', 'outcome_sentence', 'fmt',
           'pct', 'median', 'mean', 'write_text', 'OUTCOME_LABELS', 'TEXT_COLUMNS']

OUTCOME_LABELS = {'reached': 'reached', 'unreachable': 'unreachable', 'deadlock': 'deadlock', 'infeasible': 'infeasible',
                  'time_limit': 'time_limit',
                  'not_placeable': 'not placeable', 'error': 'error'}
"""How outcomes are named in the text."""


def _cell(value) -> str:
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ''
    return str(value)


def write_csv(path: str | Path, rows: Sequence[dict], columns: Sequence[str]) -> None:
    """Write ``rows`` (dicts) with the given ``columns``; None and non-finite floats as empty cells."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    write_atomic(path, buf.getvalue())


def read_csv(path: str | Path) -> list[dict]:
    """Read a CSV written by :func:`write_csv` (values as strings, empty cells as '')."""
    with open(path, newline='') as fp:
        return list(csv.DictReader(fp))


def parse_cell(text: str):
    """Inverse of the cell formatting: '' -> None, ints, floats (exact: written as repr), booleans, text."""
    if text == '':
        return None
    if text in ('true', 'false'):
        return text == 'true'
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


TEXT_COLUMNS = frozenset({'key', 'experiment', 'domain', 'domain_type', 'config', 'controller', 'rule', 'outcome', 'error',
                          'code_version', 'quantity', 'source', 'printed', 'computed_text', 'coordination_reason',
                          'unreachable_reason', 'uncertainty_drone_arrival_s', 'wave_hops', 'wave_onset_s',
                          'wave_delay_s', 'wave_unperturbed_outcome', 'noise', 'generator'})
"""Columns always read back as text (hex keys such as ``12e4...`` would otherwise parse as numbers)."""


def load_runs(path: str | Path, text_columns=TEXT_COLUMNS) -> list[dict]:
    """``runs.csv`` back as typed records (what summaries and findings are computed from)."""
    return [{k: (v if k in text_columns else parse_cell(v)) for k, v in row.items()} for row in read_csv(path)]


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically, ending with one newline."""
    write_atomic(path, text.rstrip('\n') + '\n')


def fmt(value, digits: int = 2) -> str:
    """Fixed-point text of a number, ``n/a`` for None or NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    if isinstance(value, int):
        return str(value)
    return f'{value:.{digits}f}'


def pct(num: int, den: int) -> str:
    """``num/den (xx%)``; ``0/0 (n/a)`` when den is 0."""
    return f'{num}/{den} ({100.0 * num / den:.0f}%)' if den else f'{num}/{den} (n/a)'


def _values(rows: Iterable[dict], key: str | Callable) -> list[float]:
    get = key if callable(key) else (lambda r: r.get(key))
    out = []
    for r in rows:
        v = get(r)
        if v is None or v == '':
            continue
        v = float(v)
        if math.isfinite(v):
            out.append(v)
    return out


def median(rows: Iterable[dict], key: str | Callable) -> float | None:
    """Median of a field over rows (missing values skipped; None when empty)."""
    v = _values(rows, key)
    return statistics.median(v) if v else None


def mean(rows: Iterable[dict], key: str | Callable) -> float | None:
    """Mean of a field over rows (missing values skipped; None when empty)."""
    v = _values(rows, key)
    return statistics.fmean(v) if v else None


def outcome_counts(rows: Iterable[dict]) -> dict[str, int]:
    """How many rows ended each way, every outcome of :data:`.worker.OUTCOMES_ALL` present."""
    counts = dict.fromkeys(OUTCOMES_ALL, 0)
    for r in rows:
        counts[r['outcome']] = counts.get(r['outcome'], 0) + 1
    return counts


def outcome_sentence(rows: Sequence[dict]) -> str:
    """``"12 runs: reached 9, deadlock 1, infeasible 0, time_limit 1, not placeable 1, error 0"``."""
    c = outcome_counts(rows)
    parts = ', '.join(f'{OUTCOME_LABELS.get(k, k)} {v}' for k, v in c.items())
    return f'{len(rows)} runs: {parts}'


def md_table(headers: Sequence[str], rows: Iterable[Sequence]) -> str:
    """A GitHub-flavoured markdown table."""
    lines = ['| ' + ' | '.join(str(h) for h in headers) + ' |', '|' + '|'.join('---' for _ in headers) + '|']
    for row in rows:
        lines.append('| ' + ' | '.join(str(c) for c in row) + ' |')
    return '\n'.join(lines)
