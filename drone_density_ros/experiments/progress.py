"""A small progress bar on stderr: runs done, cache hits, failures, ETA.

On a terminal the line is redrawn in place (at most ``1 / min_interval_s`` times a second);
otherwise (logs, CI, pipes) a full line is printed at most every ``log_interval_s`` seconds
and at the end, so logs stay short. The ETA divides the remaining runs by the throughput of
the runs actually computed in this session (cache hits are free).
"""

from __future__ import annotations

import sys
import time

__all__ = ['Progress', 'format_duration']


def format_duration(seconds: float | None) -> str:
    """``h:mm:ss`` (or ``m:ss``) text of a duration [s]; ``?`` when unknown."""
    if seconds is None or seconds != seconds or seconds == float('inf'):
        return '?'
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f'{h}:{m:02d}:{s:02d}' if h else f'{m}:{s:02d}'


class Progress:
    """Progress of one sweep.

    Parameters
    ----------
    label : str
        Shown at the start of the line.
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    width : int
        Bar width [characters].
    upper : int, optional
        Upper bound on the total when the total grows as the sweep runs (adaptive ladders).
    min_interval_s, log_interval_s : float
        Redraw intervals on a terminal / in a log [s].
    enabled : bool
        False draws nothing.
    """

    def __init__(self, label: str, stream=None, width: int = 24, upper: int | None = None,
                 min_interval_s: float = 0.1, log_interval_s: float = 30.0, enabled: bool = True):
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.upper = upper
        self.total = 0
        self.done = 0
        self.cached = 0
        self.new_done = 0
        self.counts = {'reached': 0, 'failed': 0, 'not_placeable': 0, 'error': 0}
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.min_interval_s = min_interval_s
        self.log_interval_s = log_interval_s
        self.t_start = time.monotonic()
        self._last_draw = -1e9
        self._last_line = ''

    def add(self, count: int = 1) -> None:
        """Announce ``count`` more runs."""
        self.total += count
        if self.tty:
            self._draw()

    def update(self, outcome: str, cached: bool) -> None:
        """Record one finished run with its ``outcome``; ``cached`` when it came from the cache."""
        self.done += 1
        if cached:
            self.cached += 1
        else:
            self.new_done += 1
        if outcome in ('reached', 'placeable'):
            self.counts['reached'] += 1
        elif outcome in ('not_placeable', 'error'):
            self.counts[outcome] += 1
        else:
            self.counts['failed'] += 1
        self._draw()

    @property
    def elapsed_s(self) -> float:
        """Seconds since the bar was created."""
        return time.monotonic() - self.t_start

    def eta_s(self) -> float | None:
        """Estimated seconds until the announced runs are done (None before the first computed run)."""
        remaining = self.total - self.done
        if remaining <= 0:
            return 0.0
        if self.new_done == 0:
            return None
        return remaining * self.elapsed_s / self.new_done

    def line(self) -> str:
        """The current progress line (no newline)."""
        frac = self.done / self.total if self.total else 0.0
        filled = int(round(frac * self.width))
        bar = '#' * filled + '-' * (self.width - filled)
        total = f'{self.total}' + (f' (<= {self.upper})' if self.upper and self.upper > self.total else '')
        c = self.counts
        return (f'{self.label} [{bar}] {self.done}/{total} runs, {self.cached} cached | reached {c["reached"]}, '
                f'failed {c["failed"]}, not placeable {c["not_placeable"]}, errors {c["error"]} | '
                f'{format_duration(self.elapsed_s)} elapsed, ETA {format_duration(self.eta_s())}')

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        interval = self.min_interval_s if self.tty else self.log_interval_s
        if not force and now - self._last_draw < interval:
            return
        line = self.line()
        if not self.tty and line == self._last_line:
            return
        self._last_draw = now
        self._last_line = line
        if self.tty:
            self.stream.write('\r\x1b[K' + line)
        else:
            self.stream.write(line + '\n')
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        if not self.enabled:
            return
        self._draw(force=True)
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()
