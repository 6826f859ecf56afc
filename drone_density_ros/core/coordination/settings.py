"""The scenario's ``coordination:`` section (validated like every other field; default: no layer)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..config_checks import ConfigError, expect_bool, expect_choice, expect_int, expect_number, shown

__all__ = ['CoordinationSettings', 'COORDINATION_METHODS', 'ENGAGE_MODES', 'COORDINATION_CHECKS']

COORDINATION_METHODS = ('none', 'mapf')
ENGAGE_MODES = ('auto', 'stall', 'start')


@dataclass(frozen=True)
class CoordinationSettings:
    """The coordination layer above the MPC (:mod:`drone_density_ros.core.coordination`).

    Attributes
    ----------
    method : str
        ``'none'`` (default: the MPC alone, today's behaviour bit for bit) or ``'mapf'``: when the swarm
        stalls, a joint discrete plan on a lattice (:mod:`.lacam`) gives the MPC intermediate goals.
    engage : str
        When the first plan is made. ``'stall'``: when the swarm's progress over ``stall_window_s`` falls
        below ``stall_progress_m`` (the deadlock definition of :mod:`..metrics` on a shorter window), or is
        too slow to arrive within the run's time limit at that rate (``behind_factor``) (the default: a swap
        the MPC resolves alone without such a stall is flown exactly as without the layer);
        ``'start'``: at the first tick; ``'auto'``: at the first tick when Theorem 5's test says the
        horizon cannot resolve the conflicts (the conflict graph's largest degree at the start exceeds
        kappa(H), :func:`..bounds.horizon_infeasible`), else on a stall. (At the paper's limits kappa(H)
        = 0 for H <= 16, so ``auto`` plans at the start of every swap with a conflict: measured, that
        slows the swaps the MPC resolves alone by 1.5-2x.) After a plan, a stall always replans.
    stall_window_s : float
        The stall window [s] (shorter than ``run.deadlock_window_s``, so the layer acts before the
        run would be a deadlock); a plan whose execution completes no move for this long is replanned.
    stall_progress_m : float
        The swarm stalls when its progress toward the goals over the stall window (the deadlock
        definition's sum of best-approach gains) is below this [m]. 0.3 m rather than the run's 0.1 m:
        a jammed swarm creeps (the default swap under the setpoint contract jams at 12 s and crept
        until 26 s before 0.1 m said so; with 0.3 m the layer planned at 13 s and the swarm arrived at
        30.0 s instead of 45.4 s). Measured headless, seed 0: the [0,5]^3 N = 8 swap at H = 10 27.9 s
        instead of 28.8, N = 7 at H = 10 17.5 instead of 17.9; the default swap under the plan contract
        at symmetry_break 0.1 (the default) never stalls either way (the MPC alone's run), at 0 it
        planned and arrived at 29.9 s instead of the MPC's 26.9, at 0.3 at 27.9 instead of 30.6.
    behind_factor : float
        The swarm also stalls when, at its rate over the stall window, it would need more than this many times
        the time left of the run's limit to arrive (:meth:`..metrics.ProgressTracker.behind_time`); 0: never.
        Measured on the 25 horizon-sweep runs the layer failed before this test existed: with 1, 24 arrive; with
        2, of 20 of them re-run, 3 stayed deadlocked, 2 of them runs that 1 brings home (the plan asked for later,
        in a tighter jam, and the search out of budget: [0,5]^3 N = 8, V 2.5 U 5 H 2 and V 3 U 5 H 8, seed 0).
        The price of 1: the rate over 3 s is noisy, and a jam the MPC comes out of alone has slow phases; in 1433
        of the sweep's runs, 14 3.1 m sphere swaps of 7-8 drones that the MPC alone resolves in 15-30 s planned
        early and arrived 7-60 % later (none lost; README, "Coordination above the MPC").
    lattice_divisions : tuple of int
        Lattice spacings tried, coarse first: the smallest pair distance divided by each (a coarse
        lattice is a small search space, a fine one has room where the coarse one has none).
    max_successors : int
        Search budget per lattice and buffer: successor configurations generated (about 1 ms each for 8
        drones; a plan for the jammed [0,5]^3 N = 8 swap took 7.5 s).
    buffers_m : tuple of float
        Extra distance [m] the plan keeps between pairs beyond r_i + r_j + the MPC's separation margin, tried
        in order (for each, every lattice): room for drones that are not exactly on their vertices (the joint
        MPC moves waiting drones aside a little when others pass) and for the MPC's linearised separation; a
        tight airspace may only have plans with a small one. A pair whose goals are closer keeps only what
        its goals allow (:func:`.layer.buffered_need`).
    track_tolerance_m : float
        The plan clock stands still while a drone is farther than this from its path ahead [m]
        (:mod:`.schedule`). 0.8 m: the MPC steering to a point one plan step ahead lags the clock, and with
        0.4 m the clock stood still most of the time (headless, seed 0: the [0,5]^3 N = 8 swap at H = 10
        arrived at 31.6 s with 0.4, 28.8 s with 0.8, 28.3 s with 1.2; the default N = 6 swap under the setpoint
        contract (with the goal funnel of :data:`..mpc.FUNNEL_FRACTION`) 47.4 / 45.4 / 44.4 s; N = 7 at H = 10
        18.6 / 17.9 / 17.9 s).
    track_speed_fraction : float
        The plan's reference moves at most this fraction of v_max.
    shortcut : bool
        Shorten every plan found (:func:`.smoothing.smooth`: each drone's path straightened where the others'
        moves let it, and configurations dropped where the direct joint move obeys the same move rule), so drones
        fly straight and together instead of along the lattice one after another (the jammed [0,5]^3 N = 6 / 7 /
        8 plans with configurations dropped only: 34 / 61 / 48 steps -> 16 / 33 / 37; the N = 8 plan of the sweep
        case at H = 2: 90 moves, 64.7 s at 0.8 v_max -> dropped only 61, 45.4 s -> smoothed 48, 31.8 s).
    flight_time_fraction : float
        A plan found is flown only when its estimated flight time (:func:`.schedule.flight_time_s`: the drones on
        the tracking law alone, at u_max and v_max) is at most this fraction of the run's time left; otherwise the
        MPC goes on alone (counted ``coordination_plan_too_slow``, backed off like a failed plan), since a plan
        that cannot finish in time can only turn a late arrival of the MPC into a time limit. 0: every plan is
        flown. Measured in the capacity experiment ([0,9]^3, r = 1.5 m, U = 1 m/s^2, V = 2.5 m/s, before this
        test): the layer flew 55-81-step plans estimated at 115-156 s with 83-86 s left and ended at the time
        limit in 3 swaps (12 and 13 drones) where the MPC alone arrived in 58-85 s.
    """

    method: str = 'none'
    engage: str = 'stall'
    stall_window_s: float = 3.0
    stall_progress_m: float = 0.3
    behind_factor: float = 1.0
    lattice_divisions: tuple = (2, 3)
    max_successors: int = 20000
    buffers_m: tuple = (0.25, 0.0)
    track_tolerance_m: float = 0.8
    track_speed_fraction: float = 0.8
    shortcut: bool = True
    flight_time_fraction: float = 1.0

    @property
    def enabled(self) -> bool:
        """Whether a layer runs."""
        return self.method != 'none'


def _list_of(what: str, item):
    """A check of a list of 1 to 6 values, each checked by ``item(value, field)`` (a single value is a list of one)."""
    def check(value: Any, field: str) -> tuple:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)) or not value or len(value) > 6:
            raise ConfigError(field, f'must be a list of 1 to 6 {what}, got {shown(value)}')
        return tuple(item(v, f'{field}[{k}]') for k, v in enumerate(value))
    return check


COORDINATION_CHECKS = {
    'method': lambda v, f: expect_choice(v, f, COORDINATION_METHODS),
    'engage': lambda v, f: expect_choice(v, f, ENGAGE_MODES),
    'stall_window_s': lambda v, f: expect_number(v, f, positive=True, maximum=1000.0),
    'stall_progress_m': lambda v, f: expect_number(v, f, positive=True, maximum=1e6),
    'behind_factor': lambda v, f: expect_number(v, f, nonnegative=True, maximum=1000.0),
    'lattice_divisions': _list_of('integers from 1 to 8', lambda v, f: expect_int(v, f, minimum=1, maximum=8)),
    'max_successors': lambda v, f: expect_int(v, f, minimum=1, maximum=10_000_000),
    'buffers_m': _list_of('distances [m]', lambda v, f: expect_number(v, f, nonnegative=True, maximum=100.0)),
    'track_tolerance_m': lambda v, f: expect_number(v, f, positive=True, maximum=100.0),
    'track_speed_fraction': lambda v, f: expect_number(v, f, positive=True, maximum=1.0),
    'shortcut': expect_bool,
    'flight_time_fraction': lambda v, f: expect_number(v, f, nonnegative=True, maximum=1000.0),
}
"""Field checks of the ``coordination:`` section (one line naming the field on bad input)."""
