"""Options of an experiment invocation and the session that runs it (cache + executor + progress).

A session opens the run cache of the report folder (``<out>/cache``), the executor
(:func:`.executor.open_executor`) and a progress bar, hands a :class:`.executor.Runner` to
the experiment, and afterwards writes ``session.json`` with what this invocation did
(new runs, cache hits, elapsed wall time, summed run wall time). ``session.json`` is the
only file of the folder that differs between a first run and a resumed one: the report
itself (``runs.csv``, ``summary.md``, ``findings.md``, figures) depends on the runs only.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .cache import RunCache, write_atomic
from .executor import ExecutorInfo, Runner, open_executor
from .progress import Progress, format_duration
from .spec import code_version

__all__ = ['ExperimentOptions', 'Session', 'open_session', 'run_fixed_plan']


@dataclass
class ExperimentOptions:
    """One invocation of ``experiment NAME``.

    Attributes
    ----------
    name : str
        Experiment name (``tables``, ``horizon-sweep``, ``validation``).
    out : Path
        Report folder (runs are cached in ``out/cache``).
    quick : bool
        The small CI-sized variant.
    workers : int or None
        Local worker processes (None: all cores).
    scheduler : str or None
        Dask scheduler address; runs go to that cluster.
    seeds : int or None
        Seeds per configuration (None: the experiment's default for the mode).
    limit : int or None
        Run only this many runs of the plan, evenly spread over it (timing a subset).
    connect_timeout_s : float
        How long to try to reach the Dask scheduler [s].
    progress : bool
        Draw the progress bar on stderr.
    cached_only : bool
        Start no new run: the report from the runs already cached (``--cached-only``).
    extra : dict
        Experiment-specific settings (e.g. ``n_max`` of the validation ladder).
    """

    name: str
    out: Path
    quick: bool = False
    workers: int | None = None
    scheduler: str | None = None
    seeds: int | None = None
    limit: int | None = None
    connect_timeout_s: float = 10.0
    progress: bool = True
    cached_only: bool = False
    extra: dict = field(default_factory=dict)


class Session:
    """The running invocation: runner, executor description and timing."""

    def __init__(self, options: ExperimentOptions, runner: Runner, info: ExecutorInfo, progress: Progress):
        self.options = options
        self.runner = runner
        self.info = info
        self.progress = progress
        self.t_start = time.monotonic()
        self.notes: dict = {}

    def stats(self) -> dict:
        """What this invocation did (the content of ``session.json``)."""
        r = self.runner
        elapsed = time.monotonic() - self.t_start
        mean = r.compute_s / r.new_runs if r.new_runs else None
        return {
            'experiment': self.options.name, 'quick': self.options.quick, 'executor': self.info.describe(),
            'workers': self.info.workers, 'code_version': code_version(), 'host': platform.node(),
            'runs_finished': r.new_runs + r.cache_hits + r.derived, 'new_runs': r.new_runs, 'cache_hits': r.cache_hits,
            'runs_not_flown_twin': r.derived,
            'elapsed_s': elapsed, 'summed_run_wall_s': r.compute_s, 'mean_new_run_wall_s': mean,
            'limit': self.options.limit, 'cached_only': self.options.cached_only,
            'skipped_uncached': r.skipped, **self.notes,
        }


@contextlib.contextmanager
def open_session(options: ExperimentOptions, upper: int | None = None) -> Iterator[Session]:
    """Open cache, executor and progress bar for ``options``; write ``session.json`` at the end.

    Parameters
    ----------
    options : ExperimentOptions
        The invocation.
    upper : int, optional
        Upper bound on the number of runs (for adaptive sweeps), shown by the progress bar.
    """
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = RunCache(out / 'cache')
    progress = Progress(options.name, upper=upper, enabled=options.progress)
    with open_executor(options.workers, options.scheduler, options.connect_timeout_s) as (executor, info):
        session = Session(options, Runner(executor, cache, progress, cached_only=options.cached_only), info, progress)
        try:
            yield session
        finally:
            progress.close()
    stats = session.stats()
    write_atomic(out / 'session.json', json.dumps(stats, indent=2, default=str) + '\n')
    twins = f', {stats["runs_not_flown_twin"]} the same as their layer twin' if stats['runs_not_flown_twin'] else ''
    print(f'{options.name}: {stats["runs_finished"]} runs ({stats["new_runs"]} new, {stats["cache_hits"]} cached{twins}) on '
          f'{info.describe()} in {format_duration(stats["elapsed_s"])} (summed run wall time '
          f'{format_duration(stats["summed_run_wall_s"])})'
          + (f'; --cached-only: {stats["skipped_uncached"]} runs not cached were left out' if options.cached_only else ''),
          file=progress.stream)



def run_fixed_plan(options: ExperimentOptions, specs: list, todo: list, columns) -> Path:
    """Run (or take from the cache) ``todo``, a subset of the plan ``specs`` (:class:`.spec.RunSpec` with their
    ``params``), and write ``runs.csv`` with ``columns``, one row per finished run in plan order; returns the folder.
    The experiments whose plan is a fixed list (``disturbance``, ``robustness``) are this plus their report.
    """
    from .report import write_csv

    out = Path(options.out)
    with open_session(options) as session:
        results = {s.key: r for s, r in zip(todo, session.runner.run_all(todo)) if r is not None}
        session.notes.update(planned_runs=len(specs))
    write_csv(out / 'runs.csv', [{'key': s.key, **s.params, **results[s.key]} for s in specs if s.key in results], columns)
    return out
