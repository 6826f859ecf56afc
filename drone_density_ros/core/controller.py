"""The controller seam: what the engine, the coordinator and the experiments call, and what one call returns.

A *controller* is anything with the :class:`Controller` interface: ``solve(states, goals,
frozen, deadline_s) -> MPCResult`` once per control period, plus ``counters``,
``infeasible_streak`` and ``reset()``. The package's controller is
:class:`.mpc.JointMPC`: a named back-end (:mod:`.backends`, proposes nominal plans) wrapped
by a named safety filter (:mod:`.safety_filter`, decides what is applied), both from the
registries of :mod:`.registry`. :func:`make_controller` builds it for a scenario.

:class:`Tick` is the explicit per-tick context every part of one call shares (the state as
solved, frozen drones, relaxed pair distances, the deadline, the counters), instead of
state left on objects between calls.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from .pairs import PairGeometry
from .prediction import shift_plan
from .problem import MPCProblem
from .safety import PlanCheck, check_plan

if TYPE_CHECKING:
    from .safety_filter import SafetyFilter

__all__ = ['Controller', 'ControllerWrapper', 'MPCResult', 'Tick', 'STATUSES', 'FALLBACKS', 'make_controller']

STATUSES = ('solved', 'solved_inexact', 'fallback', 'infeasible', 'solver_error')
"""``solved``: the nominal problem was solved and its plan verified; ``solved_inexact``: the
solver stopped at reduced accuracy (or an earlier re-linearisation was used) but the plan
verified; ``fallback``: the nominal problem failed and a verified fallback plan is applied;
``infeasible``: the solver certified infeasibility (or failed phase one) and no fallback
verified; ``solver_error``: the solver failed otherwise and no fallback verified."""

FALLBACKS = ('shifted_plan', 'brake_plan', 'brake')
"""The safety filter's fallbacks, in the order they are tried (:meth:`.safety_filter.SafetyFilter.fallback`)."""


@dataclass
class MPCResult:
    """What one controller call decided (in the spirit of scipy's ``OptimizeResult``).

    Attributes
    ----------
    u0 : array (N, 3)
        Input to apply now [m/s^2; world frame].
    plan_inputs : array (N, H, 3)
        The accepted input plan.
    plan_states : array (N, H+1, 6)
        Its exact roll-out (positions [m], velocities [m/s]).
    status : str
        One of :data:`STATUSES`.
    fallback : str or None
        Which fallback produced ``u0`` (:data:`FALLBACKS`), None for a nominal solution.
    verified : bool
        The applied plan passed the true-constraint check.
    solver_status : str
        The back-end's own status text of the last nominal solve.
    solve_time_s : float
        Wall time of the whole controller call [s].
    propose_time_s : float
        The part of it the back-end took to propose its candidates (the nominal QP solves) [s]; the rest is the
        checks, the safety filter's certification and any fallback. NaN where a controller does not time it.
    iterations : int
        Solver iterations in this call (all re-linearisations).
    sqp_iterations : int
        Convexified solves (fast) or NLP solves (exact) in this call.
    min_predicted_separation_m, min_predicted_margin_m : float
        Smallest predicted pairwise distance, and distance minus r_k + r_l [m].
    active : dict
        ``separation``: list of (k, l, h) active pairs and steps; ``input_limit``,
        ``speed_limit``, ``airspace``: how many (drone, step) constraints were at the bound.
    pairs_kept, pairs_total : int
        Pairs given to the solver after pruning, and all pairs N(N-1)/2.
    message : str
        Human-readable summary.
    backup_inputs : array (N, K, 3)
        What every drone should do from now on if no newer command arrives: ``u0`` followed
        by the verified way to rest (the safety filter's certified stop, or the plan itself
        when it ends at rest) [m/s^2; world frame, one input per control period]. Its first
        input is ``u0``. Followed by all drones together, it is as safe as the plan.
    """

    u0: np.ndarray
    plan_inputs: np.ndarray
    plan_states: np.ndarray
    status: str
    fallback: str | None
    verified: bool
    solver_status: str
    solve_time_s: float
    iterations: int
    sqp_iterations: int
    min_predicted_separation_m: float
    min_predicted_margin_m: float
    active: dict = field(default_factory=dict)
    pairs_kept: int = 0
    pairs_total: int = 0
    message: str = ''
    backup_inputs: np.ndarray | None = None
    propose_time_s: float = float('nan')
    coordination: dict | None = None
    """What the coordination layer did this tick (:mod:`.coordination.layer`), None without a layer: ``mode``
    (``mpc``, ``executing`` a plan, ``released`` at its end), ``targets`` (N, 3) the goals handed to the MPC [m],
    ``plans`` made so far, ``reason`` the last planning failure, ``plan_s`` planning wall time this tick [s],
    ``step`` / ``steps`` the plan clock and the plan's length [steps], ``moves_completed`` the plan steps the
    clock has passed since the start (the progress the run's deadlock definition credits), ``stalls`` plans whose
    flight stalled and ``failed_plans`` stalls without a plan, so far."""

    @property
    def success(self) -> bool:
        """True when a verified plan (nominal or fallback) produced ``u0``."""
        return self.verified


@runtime_checkable
class Controller(Protocol):
    """What the engine, the coordinator and the experiments need of a controller."""

    counters: Counter
    """Events since the last :meth:`reset` (statuses, fallbacks, certification kinds, deadline skips)."""
    infeasible_streak: int
    """Consecutive calls without a nominal solution."""
    safety_filter: SafetyFilter
    """What certifies every applied input (:mod:`.safety_filter`; the coordinator configures a setpoint one)."""

    def solve(self, states: np.ndarray, goals: np.ndarray, frozen: np.ndarray | None = None,
              deadline_s: float | None = None) -> MPCResult:
        """One control tick from ``states`` (N, 6) [m, m/s] toward ``goals`` (N, 3) [m] (see :meth:`.mpc.JointMPC.solve`)."""

    def reset(self) -> None:
        """Forget the previous plan and the counters."""


class ControllerWrapper:
    """Base of a controller that wraps another (``inner``) and changes what it is asked or what is applied (the
    coordination layer: the goals; the robust controller: the states and the input): counters, infeasible streak,
    safety filter and problem are the inner controller's.
    """

    inner: Controller

    @property
    def counters(self) -> Counter:
        """The inner controller's counters (a wrapper adds its own events to them)."""
        return self.inner.counters

    @property
    def infeasible_streak(self) -> int:
        """The inner controller's streak of calls without a nominal solution."""
        return self.inner.infeasible_streak

    @property
    def problem(self):
        """The inner controller's problem."""
        return self.inner.problem

    @property
    def safety_filter(self) -> SafetyFilter:
        """The inner controller's safety filter (it certifies every input; the coordinator configures it)."""
        return self.inner.safety_filter

    @property
    def searching(self) -> bool:
        """Whether the controller is, right now, inside a call's budgeted search (the coordination layer's joint
        plan in lock-step; read from another thread by the coordinator's heartbeat); the inner one's, else False.
        """
        return bool(getattr(self.inner, 'searching', False))


@dataclass
class Tick:
    """What every part of one controller call shares (built by :meth:`.mpc.JointMPC.solve`, then discarded).

    Attributes
    ----------
    problem : MPCProblem
        The problem solved.
    pairs : PairGeometry
        All pairs, their required distances and tie-break directions.
    states : array (N, 6)
        The states solved from [m, m/s; world] (frozen drones at rest).
    goals : array (N, 3)
        Goals [m] (a frozen drone's goal is its position).
    frozen : array (N,) bool
        Drones held as static obstacles (inputs fixed to zero in every plan).
    relaxed_need : array (P,) or None
        Required distance of every pair this tick where some pairs may not be held to
        r_k + r_l (a frozen drone already closer: held to its current distance), else None.
        What the checks hold the plans to.
    planning_need : array (P,)
        The distance the solvers plan every pair at [m]: r_k + r_l plus the problem's
        separation margin, or less for a pair already closer (held to its current distance,
        never below the required one), so the problem stays feasible from where the drones are.
    planning_radii : array (N,)
        The radii the solvers keep the safety balls from the airspace boundary with [m]: r_k
        plus the problem's airspace margin, or less for a drone already closer (held to its
        current clearance, never below r_k).
    kept : array
        Indices into all pairs kept after pruning (:meth:`.pairs.PairGeometry.kept`).
    deadline_s : float or None
        ``time.perf_counter()`` instant after which optional work stops (real time only).
    counters : Counter
        The controller's counters (the parts add their events).
    brake_qp_tried : bool
        Whether the safety filter already ran a braking QP to certify a nominal plan this tick.
    input_reference : array (N, 3) or None
        The acceleration [m/s^2; world] the plans' input cost pulls toward at the first step, r_input
        ||u_k(0) - u_ref,k||^2 instead of r_input ||u_k(0)||^2 (None: toward 0, the paper's cost); the coordination layer
        sets it to the tracking law of the plan it flies (:mod:`.coordination.schedule`), so that a short
        horizon, whose cost otherwise barely moves the drones, flies the plan. Frozen drones: 0.
    last_backup : array (N, K, 3) or None
        The safety filter's last certified backup [m/s^2] (from the state of the tick that certified it: the first
        input then a verified stop), None before the first; :meth:`shifted_backup` is it from now.
    """

    problem: MPCProblem
    pairs: PairGeometry
    states: np.ndarray
    goals: np.ndarray
    frozen: np.ndarray
    relaxed_need: np.ndarray | None
    planning_need: np.ndarray
    planning_radii: np.ndarray
    kept: np.ndarray
    deadline_s: float | None
    counters: Counter
    brake_qp_tried: bool = False
    input_reference: np.ndarray | None = None
    last_backup: np.ndarray | None = None

    def shifted_backup(self) -> np.ndarray | None:
        """The last certified backup shifted by one step and padded with braking to the horizon (N, H, 3) [m/s^2]:
        the filter's first fallback (``shifted_plan``), from these states. Where the drones flew the last tick's
        command exactly, every step of it keeps every pair at r_k + r_l (it was verified so); None without a backup.
        """
        if self.last_backup is None:
            return None
        p = self.problem
        return shift_plan(self.states, self.last_backup, 1, p.horizon, p.u_max, p.dt)

    def past_deadline(self) -> bool:
        """Whether the deadline (if any) has passed."""
        return self.deadline_s is not None and time.perf_counter() > self.deadline_s

    @property
    def any_frozen(self) -> bool:
        """Whether any drone is frozen."""
        return bool(self.frozen.any())

    def freeze(self, inputs: np.ndarray) -> np.ndarray:
        """``inputs`` (N, K, 3) with the frozen drones' inputs zeroed (a copy when any is frozen)."""
        if not self.frozen.any():
            return inputs
        out = np.array(inputs, dtype=float, copy=True)
        out[self.frozen] = 0.0
        return out

    def required(self) -> np.ndarray:
        """Required distance of every pair this tick [m]: r_k + r_l, or less where a pair is relaxed."""
        return self.pairs.need if self.relaxed_need is None else self.relaxed_need

    def check(self, states: np.ndarray, inputs: np.ndarray, pairs: np.ndarray | None = None,
              drones: np.ndarray | None = None) -> PlanCheck:
        """:func:`.safety.check_plan` of ``inputs`` (N, K, 3) from ``states`` (N, 6) against this tick's constraints.

        The same check on a subset, for callers that know the rest cannot fail: ``pairs``
        (indices into all pairs) restricts the separation check to those pairs; ``drones``
        (indices, with ``pairs`` among them) means ``states`` and ``inputs`` hold only those
        drones, in that order.
        """
        p = self.problem
        if pairs is None:
            return check_plan(states, inputs, p.radii, p.domain, p.v_max, p.u_max, p.dt, need=self.relaxed_need)
        index, radii = self.pairs.index[pairs], p.radii
        if drones is not None:
            local = np.full(p.n, -1)
            local[drones] = np.arange(len(drones))
            index, radii = local[index], p.radii[drones]
        return check_plan(states, inputs, radii, p.domain, p.v_max, p.u_max, p.dt, pairs=index,
                          need=self.required()[pairs])


def make_controller(scenario, **mpc_changes) -> Controller:
    """The scenario's controller: :class:`.mpc.JointMPC` with its named back-end and safety filter
    (``mpc_changes`` override MPC settings, e.g. ``solver='exact'``), under the coordination layer
    (:class:`.coordination.layer.CoordinatedController`) when the scenario's ``coordination.method`` names one,
    and that under the robust controller (:class:`.uncertainty.robust.RobustController`, planning the nominal
    scenario) when its ``uncertainty:`` section declares bounds with ``robust: true``.
    """
    from .mpc import JointMPC

    if scenario.uncertainty.enabled and scenario.uncertainty.robust:
        from .uncertainty.robust import RobustController, nominal_scenario, tube_for

        tube = tube_for(scenario)
        return RobustController(make_controller(nominal_scenario(scenario, tube), **mpc_changes), tube, scenario.dt)
    mpc = JointMPC.from_scenario(scenario, **mpc_changes)
    if not scenario.coordination.enabled:
        return mpc
    from .coordination.layer import CoordinatedController

    return CoordinatedController(mpc, scenario.coordination, scenario.run, seed=mpc.settings.seed)
