"""The joint MPC of Section 3.2: one optimisation over all drones per tick, never an unsafe input.

:class:`JointMPC` is built once per (drones, horizon, domain, limits, weights) and called
every control period with the current states and goals; it returns an :class:`MPCResult`
(in the spirit of scipy's ``OptimizeResult``) with the first input per drone, the whole
predicted plan, status, timing, iterations, the minimum predicted separation and which
constraints were active.

Problem (paper, Section 3.2): minimise sum_k sum_h ||p_k(h) - goal_k||^2_Qp + ||v_k(h)||^2_Qv
+ ||u_k(h)||^2_R subject to the double integrator, ||p_k(h) - p_l(h)|| >= r_k + r_l,
||u|| <= u_max, ||v|| <= v_max (2-norms) and B_{r_k}(p_k(h)) inside the airspace.

Back-ends (``MPCSettings.solver``): ``fast`` (the problem convexified around the shifted
previous plan, one to a few re-linearisations per tick; formulated in :mod:`.mpc_fast`, whose
Clarabel solver is the reference, and solved by the structure-exploiting interior point of
:mod:`.qp_structured`) and ``exact`` (:mod:`.mpc_exact`, the nonconvex problem with CasADi +
IPOPT).

Safety, which the paper's controller lacks:

1. a solution is accepted only after :func:`.safety.check_plan` passes on its exact
   roll-out with the *true* nonconvex constraints, for every pair (pruned ones included);
2. otherwise the previous accepted plan, shifted by one step and padded with braking, is
   re-checked from the current state and used (``fallback = 'shifted_plan'``);
3. otherwise a braking plan (horizon long enough to stop, terminal rest, convexified
   separation) is solved and checked (``'brake_plan'``);
4. otherwise every drone brakes at full deceleration (``'brake'``), reported unverified.

The safety filter (``MPCSettings.safety_filter``, on by default) closes the gap a short
horizon leaves: a nominal plan is accepted only when a verified stop exists from the
state it leads to, and that stop is the backup of step 2. Every applied input then keeps
the loop in states from which a safe stop is known, whatever the horizon.

With ``terminal = 'rest'`` every accepted plan ends at rest, so the shifted plan stays
feasible forever: the receding-horizon problem is recursively feasible.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .domain import Domain
from .dynamics import clamp_norm
from .prediction import braking_inputs, braking_plan, rollout, shift_plan
from .safety import SEPARATION_TOL_M, check_plan, pairwise_distances
from .scenario import MPCSettings, Scenario

__all__ = ['JointMPC', 'MPCResult', 'STATUSES', 'FALLBACKS']

STATUSES = ('solved', 'solved_inexact', 'fallback', 'infeasible', 'solver_error')
"""``solved``: the nominal problem was solved and its plan verified; ``solved_inexact``: the
solver stopped at reduced accuracy (or an earlier re-linearisation was used) but the plan
verified; ``fallback``: the nominal problem failed and a verified fallback plan is applied;
``infeasible``: the solver certified infeasibility (or failed phase one) and no fallback
verified; ``solver_error``: the solver failed otherwise and no fallback verified."""

FALLBACKS = ('shifted_plan', 'brake_plan', 'brake')

BRAKE_QP_CACHE = 12
"""Braking QPs kept built (by horizon and drone subset radii): all drones and the recent subset sizes."""

BRAKE_ROW_SLACK_M = 1.0
"""Pairs of the braking problem over a subset get QP rows when straight braking brings them within this
distance [m] of contact (all pairs are checked exactly; see :meth:`JointMPC._brake_subset`)."""

BRAKE_INPUT_BLOCK = 2
"""Steps per input of the braking QP (move blocking, :class:`.qp_structured.StructuredQP`
``input_block``): half the variables, an eighth of the factorisation; its constraints, and the
exact check of the plan it returns, stay on every step."""


@dataclass
class MPCResult:
    """What one call of :meth:`JointMPC.solve` decided.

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

    @property
    def success(self) -> bool:
        """True when a verified plan (nominal or fallback) produced ``u0``."""
        return self.verified


class JointMPC:
    """Centralised joint MPC for N drones (Section 3.2), built once, solved every tick.

    Parameters
    ----------
    radii : array (N,)
        Safety radii r_k [m].
    domain : Domain
        Airspace.
    v_max, u_max : float
        Speed [m/s] and acceleration [m/s^2] limits (2-norms).
    dt : float
        Control period [s].
    settings : MPCSettings
        Horizon, weights, terminal condition, back-end, symmetry break.
    """

    def __init__(self, radii, domain: Domain, v_max: float, u_max: float, dt: float, settings: MPCSettings):
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        if self.radii.size == 0:
            raise ValueError('drones: the MPC needs at least one drone (N = 0)')
        if not np.all(np.isfinite(self.radii)) or np.any(self.radii <= 0):
            raise ValueError('radii: every safety radius must be a positive finite number')
        if settings.horizon < 1:
            raise ValueError(f'mpc.horizon: must be >= 1, got {settings.horizon}')
        for name, value in (('v_max', v_max), ('u_max', u_max), ('dt', dt)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name}: must be a positive finite number, got {value}')
        self.n = self.radii.size
        # separation_margin_m: every pair plans (and is checked) at r_k + r_l + margin, every ball at r + margin / 2
        # from the boundary; the results' margins are measured against these planning radii.
        margin = float(settings.separation_margin_m)
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f'mpc.separation_margin_m: must be a non-negative number, got {margin}')
        self.radii = self.radii + 0.5 * margin
        self.domain = domain
        self.v_max, self.u_max, self.dt = float(v_max), float(u_max), float(dt)
        self.settings = settings
        self.horizon = int(settings.horizon)
        self.brake_horizon = max(self.horizon, int(math.ceil(self.v_max / (self.u_max * self.dt))) + 2)
        i, j = np.triu_indices(self.n, 1)
        self._pairs_all = np.stack([i, j], axis=1)
        self._need = self.radii[i] + self.radii[j]
        rng = np.random.default_rng(settings.seed)
        w = rng.normal(size=(len(i), 3))
        self._tilt_dirs = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-12)
        self.backend = self._make_backend(settings.solver)
        self._brake_qp: dict = {}      # braking QPs by (horizon [steps], radii), least recently used first
        self.prev_plan: np.ndarray | None = None
        self.counters: Counter = Counter()
        self.infeasible_streak = 0
        self.ticks = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, **changes) -> JointMPC:
        """Controller for a :class:`~.scenario.Scenario` (``changes`` override MPC settings)."""
        settings = scenario.mpc if not changes else scenario.replace(mpc=changes).mpc
        return cls(scenario.radii, scenario.domain, scenario.v_max, scenario.u_max, scenario.dt, settings)

    def _make_backend(self, name: str):
        s = self.settings
        if name == 'fast':
            from .qp_structured import StructuredQP
            return StructuredQP(self.radii, self.domain, self.horizon, self.dt, self.v_max, self.u_max, s.q_position,
                                s.q_velocity, s.r_input, s.q_terminal, terminal_rest=s.terminal == 'rest')
        if name == 'exact':
            from .mpc_exact import ExactNLP
            # The exact back-end breaks symmetry in its cost (a seeded per-pair tie-break near contact), scaled so that
            # symmetry_break = 0 turns it off for both back-ends.
            return ExactNLP(self.radii, self.domain, self.horizon, self.dt, self.v_max, self.u_max, s.q_position,
                            s.q_velocity, s.r_input, s.q_terminal, terminal_rest=s.terminal == 'rest',
                            symmetry_bias=5.0 * s.symmetry_break, seed=s.seed)
        raise ValueError(f"mpc.solver: must be 'fast' or 'exact', got {name!r}")

    def reset(self) -> None:
        """Forget the previous plan (warm start) and the counters."""
        self.prev_plan = None
        self.backup = None
        for qp in (self.backend, *self._brake_qp.values()):
            if qp is not None and hasattr(qp, 'reset'):
                qp.reset()
        self.counters.clear()
        self.infeasible_streak = 0
        self.ticks = 0

    # -- helpers ----------------------------------------------------------------------------------
    def _check_inputs(self, states, goals):
        x = np.asarray(states, dtype=float)
        g = np.asarray(goals, dtype=float)
        if x.shape != (self.n, 6):
            raise ValueError(f'states: expected shape ({self.n}, 6), got {x.shape}')
        if g.shape != (self.n, 3):
            raise ValueError(f'goals: expected shape ({self.n}, 3), got {g.shape}')
        if not np.all(np.isfinite(x)):
            bad = sorted({int(k) for k in np.argwhere(~np.isfinite(x))[:, 0]})
            raise ValueError(f'states: non-finite values for drones {bad}')
        if not np.all(np.isfinite(g)):
            bad = sorted({int(k) for k in np.argwhere(~np.isfinite(g))[:, 0]})
            raise ValueError(f'goals: non-finite values for drones {bad}')
        return x, g

    def kept_pairs(self, states: np.ndarray) -> np.ndarray:
        """Indices into all pairs that can come within r_k + r_l during the horizon.

        Under ||u|| <= u_max a drone stays within u_max (h dt)^2 / 2 of its free flight
        p + h dt v at step h (Section 3.1: p(h) - p_free(h) = dt^2 sum_j (h - j - 1/2) u_j), so
        a pair whose free-flight distance exceeds r_k + r_l + u_max (h dt)^2 at every step
        h = 1..H cannot touch within the horizon and is left out: the QP's solution cannot
        violate its true constraint. This contains the coarser speed rule (distance >
        r_k + r_l + 2 H dt v_max); for the paper's numbers (H = 5) it keeps pairs within
        2.75 m instead of 4.5 m of each other.
        """
        x = np.asarray(states, float)
        i, j = self._pairs_all[:, 0], self._pairs_all[:, 1]
        hdt = self.dt * np.arange(1, self.horizon + 1)
        rel = x[i, None, :3] - x[j, None, :3] + hdt[None, :, None] * (x[i, None, 3:] - x[j, None, 3:])
        gap = np.linalg.norm(rel, axis=-1) - self.u_max * hdt[None, :] ** 2 - self._need[:, None]
        return np.flatnonzero(gap.min(axis=1, initial=np.inf) <= 1e-9)

    def normals(self, plan_positions: np.ndarray, pair_idx: np.ndarray) -> np.ndarray:
        """Unit separation normals (P, H, 3) around a plan, tilted for the symmetry break.

        n = (p_hat_k - p_hat_l) / ||.||, rotated toward the pair's fixed seeded direction
        e (made perpendicular to n) by alpha = min(symmetry_break, acos(d / ||dp_hat||)),
        so the linearisation point stays feasible. Any unit normal keeps the half-space
        inside the true separation constraint.
        """
        pr = self._pairs_all[pair_idx]
        dp = plan_positions[pr[:, 0]] - plan_positions[pr[:, 1]]            # (P, H, 3)
        dist = np.linalg.norm(dp, axis=-1, keepdims=True)
        w = np.broadcast_to(self._tilt_dirs[pair_idx][:, None, :], dp.shape)
        n = np.where(dist > 1e-9, dp / np.maximum(dist, 1e-12), w)
        alpha_max = self.settings.symmetry_break
        if alpha_max > 0:
            e = w - np.sum(w * n, axis=-1, keepdims=True) * n
            e_norm = np.linalg.norm(e, axis=-1, keepdims=True)
            e = np.where(e_norm > 1e-9, e / np.maximum(e_norm, 1e-12), 0.0)
            need = self._need[pair_idx][:, None, None]
            alpha = np.minimum(alpha_max, np.arccos(np.clip(need / np.maximum(dist, 1e-12), 0.0, 1.0)))
            n = np.cos(alpha) * n + np.sin(alpha) * e
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
        return n

    _frozen: np.ndarray | None = None

    def _freeze(self, inputs: np.ndarray) -> np.ndarray:
        """Zero the inputs of frozen drones (a copy when any is frozen)."""
        if self._frozen is None or not self._frozen.any():
            return inputs
        out = np.array(inputs, dtype=float, copy=True)
        out[self._frozen] = 0.0
        return out

    _need_now: np.ndarray | None = None

    def _check(self, states, inputs):
        return check_plan(states, inputs, self.radii, self.domain, self.v_max, self.u_max, self.dt, need=self._need_now)

    def _required(self) -> np.ndarray:
        """Required distance of every pair this tick [m]: r_k + r_l, or less where a pair is relaxed."""
        return self._need if self._need_now is None else self._need_now

    def _pair_need(self, pair_idx: np.ndarray) -> np.ndarray | None:
        """Required distances of the kept pairs when some are relaxed this tick, else None."""
        return None if self._need_now is None else self._need_now[pair_idx]

    def _guess(self, x: np.ndarray) -> np.ndarray:
        """Warm start: the previous plan shifted by one step (padded with braking), else a braking step."""
        if self.prev_plan is not None:
            return shift_plan(x, self.prev_plan, 1, self.horizon, self.u_max, self.dt)
        u = np.zeros((self.n, self.horizon, 3))
        u[:, 0] = braking_inputs(x[:, 3:], self.u_max, self.dt)
        return u

    # -- the tick ------------------------------------------------------------------------------------
    def solve(self, states: np.ndarray, goals: np.ndarray, frozen: np.ndarray | None = None,
              deadline_s: float | None = None) -> MPCResult:
        """One control tick: plan from ``states`` (N, 6) toward ``goals`` (N, 3).

        ``frozen`` (N,) marks drones to treat as static obstacles (e.g. whose odometry went
        stale): held at their last position at rest, their inputs fixed to zero in every
        checked plan, so the others plan around them. ``deadline_s`` (a ``time.perf_counter()``
        instant; real time only, None = none, as in every deterministic run) is when the
        optional work stops: after it no further re-linearisation, and no braking QP to
        certify the nominal plan (only the cheap stops are tried; otherwise the verified
        backup is used, counted as ``deadline`` in :attr:`counters`). Never the fallback's own
        braking QP: safety does not wait for time. Raises ``ValueError`` for wrongly shaped or
        non-finite input (before any solver runs).
        """
        t0 = time.perf_counter()
        self._deadline = deadline_s
        x, g = self._check_inputs(states, goals)
        self._frozen = np.zeros(self.n, bool) if frozen is None else np.asarray(frozen, bool).reshape(self.n)
        self._need_now = None
        if self._frozen.any():
            x = x.copy()
            g = g.copy()
            x[self._frozen, 3:] = 0.0
            g[self._frozen] = x[self._frozen, :3]
            # A drone frozen where it was last seen may already be closer to a moving one than r_k + r_l (the
            # others planned with it moving on): hold such pairs to their current distance, never closer.
            i, j = self._pairs_all[:, 0], self._pairs_all[:, 1]
            dist = np.linalg.norm(x[i, :3] - x[j, :3], axis=1)
            touch = (self._frozen[i] | self._frozen[j]) & (dist < self._need)
            if touch.any():
                self._need_now = np.where(touch, np.maximum(dist - 2 * SEPARATION_TOL_M, 0.0), self._need)
        self.ticks += 1
        self._brake_qp_tried = False
        pair_idx = self.kept_pairs(x)
        candidates, raw_status, iters, sqp = self._nominal(x, g, self._guess(x), pair_idx)
        accepted, status = None, 'solver_error'
        for inputs, exact_ok in candidates:
            # solvers meet ||u|| <= u_max to their tolerance (~1e-7 relative): command exactly within it
            inputs = self._freeze(clamp_norm(inputs, self.u_max)[0])
            chk = self._check(x, inputs)
            if not chk.ok:
                continue
            backup = self._certify(inputs, chk)
            if backup is None:
                raw_status += ', safety filter: no verified stop from the next state'
                continue
            accepted, status, self.backup = (inputs, chk, None), ('solved' if exact_ok else 'solved_inexact'), backup
            break
        if accepted is None:
            accepted, status = self._fallback(x, raw_status)
        inputs, chk, fallback = accepted
        if fallback is not None:
            self.counters[fallback] += 1
        self.counters[status] += 1
        self.infeasible_streak = 0 if status in ('solved', 'solved_inexact') else self.infeasible_streak + 1
        self.prev_plan = inputs
        traj = chk.trajectory
        active = self._active_counts(traj, inputs)
        active['separation'] = self._active_pairs(traj)
        if self.n > 1:
            iu = np.triu_indices(self.n, 1)
            min_dist = float(pairwise_distances(np.swapaxes(traj[:, 1:, :3], 0, 1))[:, iu[0], iu[1]].min())
        else:
            min_dist = float('inf')
        msg = f'{status}' + (f' via {fallback}' if fallback else '') + f' ({raw_status})'
        return MPCResult(u0=inputs[:, 0].copy(), plan_inputs=inputs, plan_states=traj, status=status, fallback=fallback,
                         verified=chk.ok, solver_status=raw_status, solve_time_s=time.perf_counter() - t0,
                         iterations=iters, sqp_iterations=sqp, min_predicted_separation_m=min_dist,
                         min_predicted_margin_m=chk.min_separation_margin_m, active=active,
                         pairs_kept=int(len(pair_idx)), pairs_total=int(len(self._pairs_all)), message=msg,
                         backup_inputs=self._to_rest(x, self.backup if self.backup is not None else inputs))

    backup: np.ndarray | None = None
    _brake_qp_tried = False
    _deadline: float | None = None

    def _past_deadline(self) -> bool:
        return self._deadline is not None and time.perf_counter() > self._deadline

    def _certify(self, inputs: np.ndarray, chk) -> np.ndarray | None:
        """The backup plan (from the current state) that makes a nominal plan acceptable, or None.

        Without the safety filter, or with terminal rest (the plan ends at rest), the plan
        is its own backup. Otherwise a verified way to rest from the state after the first
        input: straight braking, else the braking QP; the backup is that first input
        followed by the stop.
        """
        if not self.settings.safety_filter or self.settings.terminal == 'rest':
            return inputs
        x1 = chk.trajectory[:, 1]
        # Cheapest first: brake straight from x1; follow the rest of the plan, then brake straight; solve the
        # braking QP (the only candidate that costs a solve).
        xe = chk.trajectory[:, -1]
        candidates = (lambda: braking_plan(x1, self.brake_horizon, self.u_max, self.dt),
                      lambda: np.concatenate([inputs[:, 1:], braking_plan(xe, self.brake_horizon, self.u_max, self.dt)], axis=1),
                      lambda: self._brake_plan(x1, accept=lambda u: self._check(x1, self._freeze(u)).ok, optional=True))
        for kind, make in zip(('straight', 'plan_then_straight', 'brake_qp'), candidates):
            if kind == 'brake_qp':
                if self._past_deadline():
                    self.counters['deadline'] += 1
                    continue
                if self._brake_qp_tried:                        # one braking QP per tick: the verified backup is
                    self.counters['brake_qp_skipped'] += 1      # there, and a second solve rarely succeeds
                    continue
                self._brake_qp_tried = True
            tail = make()
            tail = None if tail is None else self._freeze(tail)
            if tail is not None and self._check(x1, tail).ok:
                self.counters['certified_' + kind] += 1
                return np.concatenate([inputs[:, :1], tail], axis=1)
        return None

    def _to_rest(self, x: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """``plan`` extended with straight braking until every drone is exactly at rest, when that extension
        passes the true-constraint check (a plan certified to rest ends at rest only to its solver's tolerance,
        a few mm/s); else ``plan`` itself (a copy).
        """
        end = rollout(x, plan, self.dt)[:, -1]
        if float(np.abs(end[:, 3:]).max(initial=0.0)) == 0.0:
            return plan.copy()
        tail = self._freeze(braking_plan(end, self.brake_horizon, self.u_max, self.dt))
        moving = np.flatnonzero(np.abs(tail).max(axis=(0, 2)) > 0)
        ext = np.concatenate([plan, tail[:, :int(moving[-1]) + 1 if moving.size else 0]], axis=1)
        return ext if self._check(x, ext).ok else plan.copy()

    def _nominal(self, x, g, guess, pair_idx):
        """Candidate plans from the back-end, newest first: [(inputs, solved_exactly)], status, iterations."""
        s = self.settings
        if s.solver == 'exact':
            sol = self.backend.solve(x, g, guess, self._pairs_all, pair_idx)
            cands = [(sol.inputs, sol.status == 'Solve_Succeeded')] if sol.inputs is not None else []
            return cands, sol.status, sol.iterations, 1
        lin = rollout(x, guess, self.dt)[:, 1:, :3]
        cands, status, iters, sqp = [], 'not_run', 0, 0
        for k in range(s.max_sqp_iterations):
            if k and self._past_deadline():
                break
            sol = self.backend.solve(x, g, self._pairs_all[pair_idx], self.normals(lin, pair_idx), self._pair_need(pair_idx),
                                     self._frozen if self._frozen.any() else None)
            sqp += 1
            iters += sol.iterations
            status = sol.status
            if sol.inputs is None:
                break
            cands.insert(0, (sol.inputs, sol.status == 'Solved'))
            new_lin = rollout(x, sol.inputs, self.dt)[:, 1:, :3]
            moved = float(np.abs(new_lin - lin).max()) if new_lin.size else 0.0
            lin = new_lin
            if moved <= s.sqp_tolerance_m:      # converged: linearising again would change the plan by O(moved^2)
                break
        # Only the newest solution counts as exact; older ones are inexact fall-backs of the SQP.
        cands = [(u, ok and i == 0) for i, (u, ok) in enumerate(cands)]
        return cands, status, iters, sqp

    def _fallback(self, x, raw_status):
        """The chain backup -> brake plan -> brake; returns ((inputs, check, kind), status).

        The backup is the previous tick's certified plan (its stop, when the safety filter
        is on), shifted by one step and re-checked from the current state.
        """
        failed = 'infeasible' if 'Infeasible' in raw_status else 'solver_error'
        if self.backup is not None and self.backup.shape[1] > 1:
            shifted = self._freeze(shift_plan(x, self.backup, 1, self.backup.shape[1] - 1, self.u_max, self.dt))
            chk = self._check(x, shifted)
            if chk.ok:
                self.backup = shifted
                return (shifted, chk, 'shifted_plan'), 'fallback'
        plan = self._brake_plan(x, accept=lambda u: self._check(x, self._freeze(u)).ok)
        if plan is not None:
            plan = self._freeze(plan)
            chk = self._check(x, plan)
            if chk.ok:
                self.backup = plan
                return (plan, chk, 'brake_plan'), 'fallback'
        brake = braking_plan(x, self.brake_horizon, self.u_max, self.dt)
        chk = self._check(x, brake)
        self.backup = brake if chk.ok else None
        return (brake, chk, 'brake'), ('fallback' if chk.ok else failed)

    def brake_steps(self, x: np.ndarray) -> int:
        """Horizon of the braking problem from states x [steps]: the straight stopping time of
        the fastest drone, ceil(max |v| / (u_max dt)), plus 2 steps of room to steer while
        stopping; at most :attr:`brake_horizon` (the stop from v_max), at least 3.

        The braking QP's cost grows with the square of its horizon, and in dense traffic
        drones are mostly slower than v_max, so sizing it by the current speeds is the
        largest saving of the safety filter.
        """
        speed = float(np.linalg.norm(x[:, 3:], axis=1).max()) if len(x) else 0.0
        return int(min(self.brake_horizon, max(3, math.ceil(speed / (self.u_max * self.dt) - 1e-9) + 2)))

    def _brake_plan(self, x, accept=None, optional=False):
        """Solve the braking problem from states x: minimum speed, rest at the brake horizon, safe.

        The convexified QP (:mod:`.qp_structured`) with zero position weight, velocity weight
        1, terminal rest, linearised around straight braking; None when it has no solution.
        ``accept`` (inputs -> bool, the true constraint check) ends the interior point early at
        the first iterate that passes it: the filter needs a safe stop, not the slowest one.

        Only the drones that straight braking does not keep safe (:meth:`_straight_unsafe`)
        need to steer: the problem is first solved over them alone, every other drone braking
        straight as a fixed obstacle (one-drone rows, ``StructuredQP(obstacles=...)``), which is
        a fraction of the joint problem's size in a crowd; when that finds no plan that
        ``accept`` takes, over all drones (:meth:`_brake_subset` either way). Straight braking
        itself when it is safe. ``optional`` (certifying a nominal plan): no second attempt past
        the deadline of :meth:`solve`. (A coarser time grid with inflated radii was tried: cheaper per
        solve, but it certifies too few plans and the 7-drone swap then deadlocks.)
        """
        hb = self.brake_steps(x)
        straight = braking_plan(x, hb, self.u_max, self.dt)
        lin = rollout(x, straight, self.dt)[:, 1:, :3]
        p = x[:, :3]
        dist = np.linalg.norm(p[self._pairs_all[:, 0]] - p[self._pairs_all[:, 1]], axis=1)
        pr = np.flatnonzero(dist <= self._need + 2 * hb * self.dt * self.v_max)
        dp = lin[self._pairs_all[pr, 0]] - lin[self._pairs_all[pr, 1]]
        nrm = np.linalg.norm(dp, axis=-1, keepdims=True)
        normals = np.where(nrm > 1e-9, dp / np.maximum(nrm, 1e-12), self._tilt_dirs[pr][:, None, :])
        gap = (nrm[..., 0] - self._required()[pr][:, None]).min(axis=1, initial=np.inf)   # closest approach less required
        frozen = self._frozen if self._frozen is not None and self._frozen.any() else None

        def within(u):                                          # exactly ||u|| <= u_max, as the plant enforces it
            return clamp_norm(u, self.u_max)[0]

        steer = self._straight_unsafe(lin, pr, gap)
        if not steer.any():
            return within(straight)
        plan = self._brake_subset(x, hb, steer, pr, normals, gap, lin, straight, frozen, accept, within)
        if plan is None and not steer.all() and not (optional and self._past_deadline()):
            plan = self._brake_subset(x, hb, np.ones(self.n, bool), pr, normals, gap, lin, straight, frozen, accept, within)
        elif plan is not None and not steer.all():
            self.counters['brake_qp_subset'] += 1
        return plan

    def _brake_qp_for(self, hb: int, radii: np.ndarray):
        """The braking QP over drones with these radii and horizon hb [steps] (cached, a few sizes kept).

        The one over all drones starts from its previous solution; one over a subset does not
        (the next subset of that size is other drones).
        """
        from .qp_structured import StructuredQP

        key = (hb, radii.tobytes())
        warm = radii.size == self.n
        qp = self._brake_qp.pop(key, None)
        if qp is None:
            block = BRAKE_INPUT_BLOCK if hb >= 2 * BRAKE_INPUT_BLOCK else 1
            qp = StructuredQP(radii, self.domain, hb, self.dt, self.v_max, self.u_max, 0.0, 1.0, 0.01,
                              terminal_rest=True, tol_gap=1e-3, max_iter=30, active_set_max_vars=0, input_block=block,
                              warm_start=warm)
        self._brake_qp[key] = qp                                # most recently used last
        while len(self._brake_qp) > BRAKE_QP_CACHE:
            self._brake_qp.pop(next(iter(self._brake_qp)))
        return qp

    def _straight_unsafe(self, lin: np.ndarray, pr: np.ndarray, gap: np.ndarray | None = None) -> np.ndarray:
        """Drones (N,) bool that straight braking, positions ``lin`` (N, hb, 3), leaves unsafe: in a pair
        of ``pr`` (indices into all pairs) that comes closer than required, or outside the airspace.
        ``gap`` (len(pr),): each pair's closest approach on ``lin`` less its required distance [m], if known.
        """
        i, j = self._pairs_all[pr, 0], self._pairs_all[pr, 1]
        if gap is None:
            gap = (np.linalg.norm(lin[i] - lin[j], axis=-1) - self._required()[pr][:, None]).min(axis=1, initial=np.inf)
        close = gap < -SEPARATION_TOL_M
        bad = np.zeros(self.n, bool)
        bad[i[close]] = True
        bad[j[close]] = True
        bad |= (self.domain.clearance(lin) - self.radii[:, None]).min(axis=1) < -SEPARATION_TOL_M
        return bad

    def _brake_subset(self, x, hb, steer, pr, normals, gap, lin, straight, frozen, accept, within):
        """The braking QP over the drones ``steer`` only, the others braking straight (their positions ``lin``):
        the full plan (N, hb, 3), or None when it finds none that ``accept`` takes.

        Every pair of ``pr`` with a steering drone is checked exactly on each iterate (the
        others brake straight, as :meth:`_straight_unsafe` found safe), but only those that
        come within ``BRAKE_ROW_SLACK_M`` of contact on straight braking get QP rows; when the
        solution is unsafe for want of the others, the problem is solved again with all of them.
        """
        sub = np.flatnonzero(steer)
        index = np.full(self.n, -1)
        index[sub] = np.arange(sub.size)
        i, j = self._pairs_all[pr, 0], self._pairs_all[pr, 1]
        need = self._required()[pr]
        near = gap < BRAKE_ROW_SLACK_M
        inner = steer[i] & steer[j]
        # k steering, l fixed: n . p_k >= need + n . p_l (n oriented from l to k)
        ki, kj = steer[i] & ~steer[j], ~steer[i] & steer[j]
        obs_k = np.concatenate([index[i[ki]], index[j[kj]]])
        obs_n = np.concatenate([normals[ki], -normals[kj]])
        p_fixed = np.concatenate([lin[j[ki]], lin[i[kj]]])
        obs_need = np.concatenate([need[ki], need[kj]])
        obs_b = obs_need[:, None] + np.sum(obs_n * p_fixed, axis=-1)
        obs_near = np.concatenate([near[ki], near[kj]])
        pin = np.stack([index[i[inner]], index[j[inner]]], axis=1)
        xs, r_sub = x[sub], self.radii[sub]
        qp = self._brake_qp_for(hb, r_sub)

        def safe(u):                                            # check_plan restricted to the pairs that can fail
            traj = rollout(xs, u, self.dt)
            pos = traj[:, 1:, :3]
            return bool(np.linalg.norm(traj[:, 1:, 3:], axis=-1).max() <= self.v_max * (1 + 1e-6)
                        and (self.domain.clearance(pos) - r_sub[:, None]).min() >= -SEPARATION_TOL_M
                        and (np.linalg.norm(pos[pin[:, 0]] - pos[pin[:, 1]], axis=-1)
                             - need[inner][:, None]).min(initial=np.inf) >= -SEPARATION_TOL_M
                        and (np.linalg.norm(pos[obs_k] - p_fixed, axis=-1)
                             - obs_need[:, None]).min(initial=np.inf) >= -SEPARATION_TOL_M
                        and np.all(np.isfinite(traj)))

        def full(u):
            out = straight.copy()
            out[sub] = u
            return out

        for rows_in, rows_obs in ((near[inner], obs_near), (slice(None), slice(None))):
            sol = qp.solve(xs, xs[:, :3], pin[rows_in], normals[inner][rows_in],
                           None if self._need_now is None else need[inner][rows_in],
                           None if frozen is None else frozen[sub], accept=lambda u: safe(within(u)),
                           obstacles=(obs_k[rows_obs], obs_n[rows_obs], obs_b[rows_obs]))
            if sol.inputs is None:
                return None
            plan = full(within(sol.inputs))
            if accept is None or accept(plan):
                return plan
            if near[inner].all() and obs_near.all():
                return None
        return None

    def _active_counts(self, traj, inputs):
        tol = 1e-4
        speed = np.linalg.norm(traj[:, 1:, 3:], axis=-1)
        acc = np.linalg.norm(inputs, axis=-1)
        clear = self.domain.clearance(traj[:, 1:, :3]) - self.radii[:, None]
        return {'input_limit': int((acc >= self.u_max * (1 - tol)).sum()),
                'speed_limit': int((speed >= self.v_max * (1 - tol)).sum()),
                'airspace': int((clear <= tol).sum())}

    def _active_pairs(self, traj):
        if self.n < 2:
            return []
        pos = traj[:, 1:, :3]
        i, j = self._pairs_all[:, 0], self._pairs_all[:, 1]
        margin = np.linalg.norm(pos[i] - pos[j], axis=-1) - self._need[:, None]
        hit = np.argwhere(margin <= 1e-4 + SEPARATION_TOL_M)
        return [(int(i[p]), int(j[p]), int(h) + 1) for p, h in hit]
