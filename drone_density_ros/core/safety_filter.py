"""Safety filters: what decides, every tick, which plan the drones fly, so that no applied input is unsafe.

The controller (:class:`.mpc.JointMPC`) hands the filter each nominal candidate that passed
:func:`.safety.check_plan` on its exact roll-out; the filter either *certifies* it, returning
the *backup* (what every drone does from now on if no newer plan arrives: the plan's first
input, then a verified way to rest), or refuses it. When no candidate is certified, the
filter's *fallback* chain produces the plan:

1. the previous backup, shifted by one step and padded with braking, re-checked from the
   current state (``shifted_plan``);
2. the braking QP (:class:`.braking.BrakePlanner`), checked (``brake_plan``);
3. straight braking at full deceleration (``brake``), applied even when unverified, and
   reported so (status ``infeasible`` / ``solver_error``).

Filters (``mpc.safety_filter``, :data:`.registry.SAFETY_FILTERS`):

* ``none`` (:class:`SafetyFilter`): the paper's problem: a checked plan is its own backup.
  With a horizon shorter than the stopping time and no terminal condition this is not
  recursively feasible: the loop can reach states from which no safe input exists.
* ``braking`` (:class:`BrakingFilter`, the default): a plan is certified only when a
  verified stop exists from the state its first input leads to (straight braking; the
  plan's remainder then straight braking; the braking QP). Then every applied input keeps
  the loop in states from which a verified stop is known -- by induction, whatever the
  horizon: the backup of tick k, shifted, is a verified candidate at tick k + 1 (fallback 1),
  because the plant follows the plan exactly.

With ``terminal: rest`` every accepted plan ends at rest, so the plan is its own backup
under either filter (recursive feasibility by construction).

A new filter is a subclass (override :meth:`SafetyFilter.certify`, or the fallbacks) in a
module of its own, registered in :data:`.registry.SAFETY_FILTERS` or named in the scenario
as ``package.module:Class``; its factory is called ``(problem, settings, pairs)``.
"""

from __future__ import annotations

import numpy as np

from .braking import BrakePlanner
from .prediction import braking_plan, rollout, shift_plan

__all__ = ['SafetyFilter', 'BrakingFilter']


class SafetyFilter:
    """The ``none`` filter and the base of every filter: fallback chain, backup, the sequence to rest.

    Parameters
    ----------
    problem : MPCProblem
        The joint problem.
    settings : MPCSettings
        The MPC settings (unused here; for subclasses).
    pairs : PairGeometry
        All pairs.

    Attributes
    ----------
    backup : array (N, K, 3) or None
        The last certified backup (from the state of its tick), None before the first. Whatever sets it keeps it
        verified against that tick's constraints (:meth:`sequence_to_rest` relies on it).
    brake : BrakePlanner
        The braking problem (fallback 2, and certification in :class:`BrakingFilter`).
    """

    def __init__(self, problem, settings, pairs):
        self.problem, self.settings, self.pairs = problem, settings, pairs
        self.brake = BrakePlanner(problem, pairs)
        self.backup: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the backup and the braking QPs' warm starts."""
        self.backup = None
        self.brake.reset()

    def certify(self, inputs: np.ndarray, chk, tick) -> np.ndarray | None:
        """The backup (N, K, 3) from the current state that makes the checked plan ``inputs``
        acceptable, or None to refuse it. ``chk`` is its :class:`.safety.PlanCheck` (with the
        roll-out). Here: the plan is its own backup.
        """
        return inputs

    def accept(self, backup: np.ndarray) -> None:
        """A nominal plan was applied with this backup."""
        self.backup = backup

    def fallback(self, tick, raw_status: str):
        """The fallback chain (module docstring): ``((inputs, check, kind), status)``."""
        x, p = tick.states, self.problem
        failed = 'infeasible' if 'Infeasible' in raw_status else 'solver_error'
        if self.backup is not None and self.backup.shape[1] > 1:
            shifted = tick.freeze(shift_plan(x, self.backup, 1, self.backup.shape[1] - 1, p.u_max, p.dt))
            chk = tick.check(x, shifted)
            if chk.ok:
                self.backup = shifted
                return (shifted, chk, 'shifted_plan'), 'fallback'
        plan = self.brake.plan(x, tick, accept=lambda u: tick.check(x, tick.freeze(u)).ok)
        if plan is not None:
            plan = tick.freeze(plan)
            chk = tick.check(x, plan)
            if chk.ok:
                self.backup = plan
                return (plan, chk, 'brake_plan'), 'fallback'
        brake = braking_plan(x, self.brake.max_steps, p.u_max, p.dt)
        chk = tick.check(x, brake)
        self.backup = brake if chk.ok else None
        return (brake, chk, 'brake'), ('fallback' if chk.ok else failed)

    def sequence_to_rest(self, tick, applied: np.ndarray) -> np.ndarray:
        """What the drones should fly from now on without newer commands (``MPCResult.backup_inputs``):
        the backup, or the applied plan when there is none, extended with straight braking until every
        drone is exactly at rest when that extension passes the check (a plan certified to rest ends at
        rest only to its solver's tolerance, a few mm/s); else unextended (a copy).
        """
        x, p = tick.states, self.problem
        plan = self.backup if self.backup is not None else applied
        end = rollout(x, plan, p.dt)[:, -1]
        if float(np.abs(end[:, 3:]).max(initial=0.0)) == 0.0:
            return plan.copy()
        tail = tick.freeze(braking_plan(end, self.brake.max_steps, p.u_max, p.dt))
        moving = np.flatnonzero(np.abs(tail).max(axis=(0, 2)) > 0)
        tail = tail[:, :int(moving[-1]) + 1 if moving.size else 0]
        ext = np.concatenate([plan, tail], axis=1)
        # The check is a conjunction over steps, so a backup (verified from x, every step) extends safely iff its
        # tail passes from where the backup ends: only the tail is checked (a few steps at mm/s, not the plan).
        ok = tick.check(end, tail).ok if self.backup is not None else tick.check(x, ext).ok
        return ext if ok else plan.copy()


class BrakingFilter(SafetyFilter):
    """The ``braking`` filter: certify a plan only with a verified stop from its next state (module docstring)."""

    def certify(self, inputs: np.ndarray, chk, tick) -> np.ndarray | None:
        """The first input followed by a verified stop from the state it leads to, or None.

        Cheapest first: brake straight from x1; follow the rest of the plan, then brake
        straight; solve the braking QP (the only candidate that costs a solve: at most one per
        tick, and none past the tick's deadline -- counted as ``deadline`` /
        ``brake_qp_skipped`` -- the verified backup is there). With terminal rest the plan is
        its own backup.
        """
        if self.problem.terminal_rest:
            return inputs
        p = self.problem
        x1, xe = chk.trajectory[:, 1], chk.trajectory[:, -1]
        candidates = (lambda: braking_plan(x1, self.brake.max_steps, p.u_max, p.dt),
                      lambda: np.concatenate([inputs[:, 1:], braking_plan(xe, self.brake.max_steps, p.u_max, p.dt)],
                                             axis=1),
                      lambda: self.brake.plan(x1, tick, accept=lambda u: tick.check(x1, tick.freeze(u)).ok,
                                              optional=True))
        for kind, make in zip(('straight', 'plan_then_straight', 'brake_qp'), candidates):
            if kind == 'brake_qp':
                if tick.past_deadline():
                    tick.counters['deadline'] += 1
                    continue
                if tick.brake_qp_tried:                        # one braking QP per tick: the verified backup is
                    tick.counters['brake_qp_skipped'] += 1     # there, and a second solve rarely succeeds
                    continue
                tick.brake_qp_tried = True
            tail = make()
            tail = None if tail is None else tick.freeze(tail)
            if tail is not None and tick.check(x1, tail).ok:
                tick.counters['certified_' + kind] += 1
                return np.concatenate([inputs[:, :1], tail], axis=1)
        return None
