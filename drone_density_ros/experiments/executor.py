"""Where runs execute: a local process pool by default, an existing Dask cluster on request.

Both are ``concurrent.futures`` executors -- :class:`~concurrent.futures.ProcessPoolExecutor`
locally, ``dask.distributed.Client(address).get_executor()`` for a cluster -- so the sweeps
have one code path: :class:`Runner` submits :func:`.worker.execute` for every run that is
not in the cache, writes each result to the cache the moment it arrives (so an interrupted
sweep loses only the runs in flight), and hands results back as they complete.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from dataclasses import dataclass

from ..core.config_checks import ConfigError
from .cache import RunCache
from .progress import Progress
from .spec import RunSpec, code_version
from .worker import ERROR, execute, preload, worker_code_version

__all__ = ['ExecutorInfo', 'open_executor', 'Runner', 'WorkerPoolBroken']


class WorkerPoolBroken(RuntimeError):
    """A worker process died (the local pool cannot continue); finished runs are cached."""


@dataclass(frozen=True)
class ExecutorInfo:
    """What runs the sweep.

    Attributes
    ----------
    kind : str
        ``local`` or ``dask``.
    workers : int
        Worker processes (local) or Dask workers connected at start.
    address : str or None
        Scheduler address for Dask.
    """

    kind: str
    workers: int
    address: str | None = None

    def describe(self) -> str:
        """One-line description."""
        if self.kind == 'dask':
            return f'Dask cluster at {self.address} ({self.workers} workers)'
        return f'local process pool ({self.workers} workers)'


def _check_worker_versions(client) -> None:
    """Refuse a cluster whose workers run another core than the driver (their results would be cached wrongly)."""
    mine = code_version()
    theirs = client.run(worker_code_version)
    other = sorted({v for v in theirs.values() if v != mine})
    if other:
        raise ConfigError('--scheduler', f'the Dask workers run drone_density_ros code version {", ".join(other)}, this '
                          f'driver {mine}: start the workers from the same checkout')


def _worker_init() -> None:
    """Local workers leave interrupts to the driver (SIGINT ignored) and die on SIGTERM (default action)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def open_executor(workers: int | None = None, scheduler: str | None = None,
                  connect_timeout_s: float = 10.0) -> Iterator[tuple[Executor, ExecutorInfo]]:
    """Open the executor of a sweep and close it afterwards.

    Parameters
    ----------
    workers : int, optional
        Local worker processes (default: all cores, ``os.cpu_count()``).
    scheduler : str, optional
        Address of an existing Dask scheduler, e.g. ``tcp://10.0.0.5:8786``; when given the
        runs go to that cluster's workers (``client.get_executor()``).
    connect_timeout_s : float
        How long to try to reach the scheduler [s].

    Raises
    ------
    ConfigError
        When the scheduler cannot be reached (``--scheduler``) or ``workers < 1``.
    """
    if scheduler:
        try:
            from dask.distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a pinned dependency
            raise ConfigError('--scheduler', f'dask.distributed is not installed ({exc})') from None
        try:
            client = Client(scheduler, timeout=f'{connect_timeout_s}s', set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as exc:
            msg = ' '.join(str(exc).split()) or type(exc).__name__
            raise ConfigError('--scheduler', f'cannot connect to the Dask scheduler at {scheduler!r}: {msg}') from None
        try:
            n = len(client.scheduler_info().get('workers', {}))
            _check_worker_versions(client)
            yield client.get_executor(pure=False), ExecutorInfo('dask', n, scheduler)
        finally:
            client.close()
        return
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise ConfigError('--workers', f'must be >= 1, got {n}')
    preload()
    pool = ProcessPoolExecutor(max_workers=n, initializer=_worker_init)
    clean = False
    try:
        yield pool, ExecutorInfo('local', n)
        clean = True
    finally:
        if not clean:  # interrupted: drop the queue and stop the runs in flight (their results are lost anyway)
            for proc in list((getattr(pool, '_processes', None) or {}).values()):
                proc.terminate()
        pool.shutdown(wait=clean, cancel_futures=True)


class Runner:
    """Submit runs, reuse cached ones, collect results as they complete.

    Parameters
    ----------
    executor : concurrent.futures.Executor
        From :func:`open_executor`.
    cache : RunCache
        Finished runs; hits are returned without running, new results stored at once
        (``error`` results are not stored, so a rerun retries them).
    progress : Progress, optional
        Updated for every finished run.
    cached_only : bool
        Start no tracked run that is not in the cache (``--cached-only``: a report from what is finished); such a
        run is counted in ``skipped`` and never handed back. Untracked runs (placement probes, seconds) still run.

    Attributes
    ----------
    new_runs, cache_hits : int
        Tracked runs computed in this session / taken from the cache.
    compute_s : float
        Summed wall time of the tracked runs computed in this session [s].
    untracked : int
        Finished untracked runs (placement probes).
    skipped : int
        Tracked runs not started because they were not cached (``cached_only``).
    derived : int
        Tracked runs handed a result known without flying them (:meth:`complete`).
    """

    def __init__(self, executor: Executor, cache: RunCache, progress: Progress | None = None, cached_only: bool = False):
        self.executor = executor
        self.cache = cache
        self.progress = progress
        self.cached_only = bool(cached_only)
        self.skipped = 0
        self._futures: dict = {}
        self._ready: deque = deque()
        self.new_runs = 0
        self.cache_hits = 0
        self.compute_s = 0.0
        self.untracked = 0
        self.derived = 0

    @property
    def pending(self) -> int:
        """Runs started but not yet handed back."""
        return len(self._futures) + len(self._ready)

    def start(self, spec: RunSpec, track: bool = True) -> None:
        """Start one run (or queue its cached result); ``track=False`` keeps it off the progress bar."""
        if track and self.progress is not None:
            self.progress.add(1)
        hit = self.cache.get(spec)
        if hit is not None:
            self._ready.append((spec, hit, 'cache', track))
            return
        if track and self.cached_only:
            self.skipped += 1
            if self.progress is not None:
                self.progress.add(-1)
            return
        self._futures[self.executor.submit(execute, spec)] = (spec, track)

    def complete(self, spec: RunSpec, result: dict) -> None:
        """Hand back ``result`` as the run of ``spec`` without flying it (a result known to be that run's, e.g.
        :func:`.controllers.mpc_twin_result`); it is cached like a computed run and counted in :attr:`derived`.
        """
        if self.progress is not None:
            self.progress.add(1)
        self.cache.put(spec, result)
        self.derived += 1
        self._ready.append((spec, result, 'derived', True))

    def next_done(self) -> tuple[RunSpec, dict]:
        """Block until one started run is finished; return it and its result."""
        if self._ready:
            spec, result, source, track = self._ready.popleft()
        elif self._futures:
            done, _ = wait(list(self._futures), return_when=FIRST_COMPLETED)
            fut = min(done, key=lambda f: self._futures[f][0].key)
            spec, track = self._futures.pop(fut)
            result = self._result(fut)
            source = None                             # computed here
            if result.get('outcome') != ERROR:
                self.cache.put(spec, result)
        else:
            raise RuntimeError('no run is pending')
        if not track:
            self.untracked += 1
            return spec, result
        if source == 'cache':
            self.cache_hits += 1
        elif source is None:
            self.new_runs += 1
            self.compute_s += float(result.get('wall_time_s') or 0.0)
        if self.progress is not None:
            self.progress.update(result.get('outcome', ERROR), source is not None)
        return spec, result

    @staticmethod
    def _result(fut) -> dict:
        try:
            return fut.result()
        except Exception as exc:
            from concurrent.futures.process import BrokenProcessPool
            if isinstance(exc, BrokenProcessPool):
                raise WorkerPoolBroken(
                    'a worker process died (killed or crashed); the finished runs are cached, run the same command '
                    'again to resume') from None
            return {'outcome': ERROR, 'error': f'{type(exc).__name__}: {exc}'}

    def run_all(self, specs: Iterable[RunSpec], track: bool = True) -> list[dict | None]:
        """Run every spec (cache first) and return the results in the order of ``specs`` (None for a run skipped by
        ``cached_only``).
        """
        specs = list(specs)
        for spec in specs:
            self.start(spec, track)
        results: dict[str, dict] = {}
        while self.pending:
            spec, result = self.next_done()
            results[spec.key] = result
        return [results.get(s.key) for s in specs]
