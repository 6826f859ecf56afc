"""Ladders of the MPC alone beside ladders with the layer: an MPC run whose layer twin took no plan is not flown again.

A run of the ``coordinated`` controller that takes no plan is the MPC alone's run, state for state
(:func:`.controllers.mpc_twin_result` says why). Where both controllers climb a ladder of the same configuration
(``experiment capacity``), the MPC's run of (configuration, N, seed) waits for its twin's; when the twin took no plan
the MPC's result is the twin's (without the layer's account and timings, ``same_run_as`` naming the twin), else the
MPC's run is flown. A run already cached, or one whose twin will not run (its ladder stopped below that N), is
started at once, and so is every run under ``--cached-only`` (a report of what is finished derives nothing). In
the capacity experiment's ladders most runs never jam, so most MPC runs are not flown twice (in the first 472
pairs of cached runs, 370).
"""

from __future__ import annotations

from .controllers import mpc_twin_result

__all__ = ['LayerTwins', 'ALONE', 'LAYER']

ALONE = 'mpc'
"""The controller whose runs may be taken from a twin."""

LAYER = 'coordinated'
"""The controller whose runs are the twins."""


class LayerTwins:
    """Starts the runs of ladders (:func:`.validation.run_ladders`) on ``runner``, an MPC run after its layer twin.

    Parameters
    ----------
    ladders : list of Ladder
        Every ladder of the plan.
    runner : Runner
        Where runs are started (:meth:`.executor.Runner.start`) or handed back without flying
        (:meth:`.executor.Runner.complete`).
    """

    def __init__(self, ladders, runner):
        self.runner = runner
        self.layer_ladder = {lad.config.label: lad for lad in ladders if lad.controller == LAYER}
        self.layer_results: dict = {}        # (config, N, seed) -> (the twin's key, its result)
        self.layer_levels: set = set()       # (config, N) the layer's ladder started
        self.waiting: dict = {}              # (config, N, seed) -> MPC specs waiting for their twin

    def start(self, lad, n: int, seed: int, spec) -> None:
        """Start ``spec``, ladder ``lad``'s run of N = ``n`` and ``seed``, or let it wait for its twin."""
        label = lad.config.label
        twin = self.layer_ladder.get(label)
        if lad.controller == LAYER:
            self.layer_levels.add((label, n))
        if (lad.controller != ALONE or twin is None or self.runner.cached_only
                or self.runner.cache.get(spec) is not None):
            self.runner.start(spec)
            return
        key = (label, n, seed)
        if key in self.layer_results:
            self._resolve(spec, *self.layer_results[key])
        elif (label, n) in self.layer_levels or twin.stop_reason is None:
            self.waiting.setdefault(key, []).append(spec)
        else:
            self.runner.start(spec)

    def finished(self, spec, result: dict) -> None:
        """A run is back: a layer run resolves the MPC runs waiting for it."""
        p = spec.params
        if p.get('controller') != LAYER:
            return
        key = (p['config'], p['n_drones'], p['seed'])
        self.layer_results[key] = (spec.key, result)
        for waiting in self.waiting.pop(key, []):
            self._resolve(waiting, spec.key, result)

    def release(self, everything: bool = False) -> bool:
        """Start the waiting runs whose twin will not run (its ladder stopped below their N; ``everything``: all of
        them); returns whether any was started.
        """
        started = False
        for key in list(self.waiting):
            label, n, _ = key
            if everything or (self.layer_ladder[label].stop_reason is not None and (label, n) not in self.layer_levels):
                for spec in self.waiting.pop(key):
                    self.runner.start(spec)
                    started = True
        return started

    def _resolve(self, spec, layer_key: str, layer_result: dict) -> None:
        result = mpc_twin_result(layer_result, layer_key)
        if result is None:
            self.runner.start(spec)
        else:
            self.runner.complete(spec, result)
