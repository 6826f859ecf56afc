"""The joint MPC of Section 3.2: one optimisation over all drones per tick, never an unsafe input.

:class:`JointMPC` is the package's :class:`~.controller.Controller`: built once per problem
(:class:`~.problem.MPCProblem`: drones, horizon, airspace, limits, weights) and called every
control period with the current states and goals; it returns an
:class:`~.controller.MPCResult` with the first input per drone, the whole predicted plan, the
certified sequence to rest, statuses, timing, iterations, the minimum predicted separation
and which constraints were active.

Problem (paper, Section 3.2): minimise sum_k sum_h ||p_k(h) - goal_k||^2_Qp + ||v_k(h)||^2_Qv
+ ||u_k(h)||^2_R subject to the double integrator, ||p_k(h) - p_l(h)|| >= r_k + r_l,
||u|| <= u_max, ||v|| <= v_max (2-norms) and B_{r_k}(p_k(h)) inside the airspace.

One tick, and who does what:

1. pairs that cannot meet within the horizon are pruned (:meth:`.pairs.PairGeometry.kept`);
2. the *back-end* (``mpc.solver``, :mod:`.backends`: ``fast`` convexified SQP over the
   structured QP, ``exact`` CasADi + IPOPT) proposes candidate plans from the warm start
   (the previous plan shifted by one step);
3. a candidate is accepted only after :func:`.safety.check_plan` passes on its exact
   roll-out with the *true* nonconvex constraints, for every pair (pruned ones included),
   and the *safety filter* (``mpc.safety_filter``, :mod:`.safety_filter`) certifies it;
4. otherwise the filter's fallback chain (shifted backup, braking QP, straight braking)
   produces the plan, reported as a fallback.

Back-end and filter are looked up by name in :mod:`.registry`; per-tick state travels in an
explicit :class:`~.controller.Tick`, so neither keeps anything between calls but its warm
start and the filter's backup.
"""

from __future__ import annotations

import time
from collections import Counter

import numpy as np

from .controller import FALLBACKS, STATUSES, MPCResult, Tick
from .dynamics import clamp_norm
from .pairs import CANDIDATE_MIN_DRONES, PairGeometry, candidate_pairs, pair_positions
from .prediction import braking_inputs, shift_plan
from .problem import MPCProblem
from .registry import BACKENDS, SAFETY_FILTERS
from .safety import SEPARATION_TOL_M, min_separation, pairwise_distances
from .scenario import MPCSettings, Scenario
from .speed_margin import speed_terms_m, stopping_distances_m

__all__ = ['JointMPC', 'MPCResult', 'STATUSES', 'FALLBACKS', 'FUNNEL_FRACTION']

FUNNEL_FRACTION = 0.5
"""The goal funnel of :meth:`JointMPC.tick_for`: a pair is planned no farther apart than its goal distance plus this
fraction of its drones' distances to their goals, a ball no farther from the boundary than its goal's clearance plus
this fraction of its distance to the goal. A controller may plan with more margin than the goals were validated
with (the setpoint contract's room for its certificates: the default scenario's closest goals are 2.206 m apart
against 2.217 m planned, one goal is 3.75 mm from a wall against 0.1 m); the margins, and the ratchet that holds a
pair already closer at its present distance, would then keep the drones off such goals. With the fraction 1 the
bounds are the triangle inequality's, never below the present distance, so they would never act; below 1 they pull
the drones in (the default swap under the setpoint contract: its final approach 3.3 s shorter). Where goals leave
the margins, as under the scenario's own, the funnel never acts (the stored runs are unchanged)."""


class JointMPC:
    """Centralised joint MPC for N drones (Section 3.2), built once, solved every tick.

    Parameters
    ----------
    problem : MPCProblem
        The joint problem (planning radii, airspace, horizon, dt, limits, weights, terminal).
    settings : MPCSettings
        The back-end and filter names and their settings (SQP iterations, symmetry break, seed).
    backend, safety_filter : optional
        Instances to use instead of the ones ``settings`` names (e.g. a back-end under test).

    Attributes
    ----------
    backend : Backend
        Proposes the nominal plans (:mod:`.backends`).
    safety_filter : SafetyFilter
        Certifies them and falls back (:mod:`.safety_filter`).
    pairs : PairGeometry
        All pairs.
    counters : Counter
        Events since :meth:`reset`: statuses, fallbacks, ``certified_<kind>``, ``deadline``, ...
    """

    def __init__(self, problem: MPCProblem, settings: MPCSettings, backend=None, safety_filter=None):
        self.problem = problem
        self.settings = settings
        self.n = problem.n
        self.pairs = PairGeometry(problem.radii, settings.seed)
        self.backend = backend if backend is not None else BACKENDS.resolve(settings.solver)(problem, settings, self.pairs)
        self.safety_filter = (safety_filter if safety_filter is not None
                              else SAFETY_FILTERS.resolve(settings.safety_filter)(problem, settings, self.pairs))
        self.prev_plan: np.ndarray | None = None
        self.counters: Counter = Counter()
        self.infeasible_streak = 0
        self.ticks = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, **changes) -> JointMPC:
        """Controller for a :class:`~.scenario.Scenario` (``changes`` override MPC settings)."""
        settings = scenario.mpc if not changes else scenario.replace(mpc=changes).mpc
        return cls(MPCProblem.from_settings(scenario.radii, scenario.domain, scenario.v_max, scenario.u_max,
                                            scenario.dt, settings), settings)

    def reset(self) -> None:
        """Forget the previous plan (warm start), the filter's backup and the counters."""
        self.prev_plan = None
        self.backend.reset()
        self.safety_filter.reset()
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
        """Indices into all pairs that can come within their planning distance (r_k + r_l + the separation margin)
        during the horizon (:meth:`.pairs.PairGeometry.kept`).
        """
        p = self.problem
        extra = stopping_distances_m(states, p.u_max) if p.speed_margin == 'braking' else None
        return self.pairs.kept(states, p.horizon, p.dt, p.u_max, p.separation_margin_m, extra)

    def _guess(self, x: np.ndarray) -> np.ndarray:
        """Warm start: the previous plan shifted by one step (padded with braking), else a braking step."""
        p = self.problem
        if self.prev_plan is not None:
            return shift_plan(x, self.prev_plan, 1, p.horizon, p.u_max, p.dt)
        u = np.zeros((self.n, p.horizon, 3))
        u[:, 0] = braking_inputs(x[:, 3:], p.u_max, p.dt)
        return u

    def tick_for(self, states: np.ndarray, goals: np.ndarray, frozen: np.ndarray | None = None,
                 deadline_s: float | None = None, input_reference: np.ndarray | None = None) -> Tick:
        """The :class:`~.controller.Tick` of a call (validated states, goals and input reference, frozen drones at
        rest).
        """
        x, g = self._check_inputs(states, goals)
        uref = None
        if input_reference is not None:
            uref = np.array(input_reference, dtype=float).reshape(-1)
            if uref.size != 3 * self.n or not np.all(np.isfinite(uref)):
                raise ValueError(f'input_reference: expected {self.n} finite 3-vectors [m/s^2]')
            uref = uref.reshape(self.n, 3)
        frz = np.zeros(self.n, bool) if frozen is None else np.asarray(frozen, bool).reshape(self.n)
        if frz.any():
            x = x.copy()
            g = g.copy()
            x[frz, 3:] = 0.0
            g[frz] = x[frz, :3]
            if uref is not None:
                uref[frz] = 0.0
        i, j = self.pairs.index[:, 0], self.pairs.index[:, 1]
        dist = np.linalg.norm(x[i, :3] - x[j, :3], axis=1)
        relaxed = None
        # A drone frozen where it was last seen may already be closer to a moving one than r_k + r_l (the
        # others planned with it moving on): hold such pairs to their current distance, never closer.
        touch = (frz[i] | frz[j]) & (dist < self.pairs.need)
        if touch.any():
            relaxed = np.where(touch, np.maximum(dist - 2 * SEPARATION_TOL_M, 0.0), self.pairs.need)
        required = self.pairs.need if relaxed is None else relaxed
        # Plan every pair at r_k + r_l + margin, or at its current distance when it is already closer (a fallback
        # may leave it there): the problem then stays feasible from here; the checks hold it to ``required``.
        # With ``speed_margin: braking`` a closing pair is planned its braking distance c^2 / (4 U) farther
        # (:mod:`.speed_margin`), and one already inside its planning distance at the distance it reaches when both
        # brake now (dist - b), not closer: the problem keeps the solution that brakes. Without it b = 0 (as before).
        brake_m = speed_terms_m(x, i, j, self.problem.u_max) if self.problem.speed_margin == 'braking' else 0.0
        planning = self.pairs.need + self.problem.separation_margin_m + brake_m
        # The goal funnel (FUNNEL_FRACTION): near goals that leave less than the planning margins, the pair is planned
        # no farther apart than its goal distance plus half its drones' distances to their goals (never below
        # r_k + r_l); where goals leave the margins, as under the scenario's own, it never acts. The funnel is at least
        # the goal distance, so it can act only on the pairs whose goals are within r_k + r_l + margin: found with a
        # KD-tree (candidate_pairs), not over all N (N - 1) / 2 pairs (0.05 s per tick at N = 1000).
        to_goal = np.linalg.norm(x[:, :3] - g, axis=1)
        near = candidate_pairs(g, self.pairs.radii, np.zeros(self.n), self.problem.separation_margin_m)
        if len(near):
            k, m = near[:, 0], near[:, 1]
            pos = pair_positions(k, m, self.n)
            funnel = np.linalg.norm(g[k] - g[m], axis=1) + FUNNEL_FRACTION * (to_goal[k] + to_goal[m])
            planning[pos] = np.minimum(planning[pos], np.maximum(self.pairs.need[pos], funnel))
        reach = dist - brake_m
        planning = np.where(reach < planning, np.maximum(required, reach - 2 * SEPARATION_TOL_M), planning)
        # The same for the airspace (the funnel onto a goal near the boundary; a ball already inside the margin band
        # keeps the clearance it has).
        p = self.problem
        clear = p.domain.clearance(x[:, :3]) - 2 * SEPARATION_TOL_M
        radii = np.minimum(p.planning_radii, np.maximum(p.radii, p.domain.clearance(g) + FUNNEL_FRACTION * to_goal))
        radii = np.where(clear < radii, np.maximum(p.radii, clear), radii)
        return Tick(p, self.pairs, x, g, frz, relaxed, planning, radii, self.kept_pairs(x), deadline_s, self.counters,
                    input_reference=uref, last_backup=self.safety_filter.backup)

    # -- the tick ------------------------------------------------------------------------------------
    def solve(self, states: np.ndarray, goals: np.ndarray, frozen: np.ndarray | None = None,
              deadline_s: float | None = None, input_reference: np.ndarray | None = None) -> MPCResult:
        """One control tick: plan from ``states`` (N, 6) [m, m/s] toward ``goals`` (N, 3) [m].

        ``input_reference`` (N, 3) [m/s^2], optional: what the first step's input cost pulls toward
        (:attr:`.controller.Tick.input_reference`; None: 0, the paper's cost).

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
        tick = self.tick_for(states, goals, frozen, deadline_s, input_reference)
        x, u_max = tick.states, self.problem.u_max
        self.ticks += 1
        t_propose = time.perf_counter()
        proposal = self.backend.propose(tick, self._guess(x))
        propose_s = time.perf_counter() - t_propose
        raw_status = proposal.status
        accepted, status = None, 'solver_error'
        for inputs, exact_ok in proposal.candidates:
            # solvers meet ||u|| <= u_max to their tolerance (~1e-7 relative): command exactly within it
            inputs = tick.freeze(clamp_norm(inputs, u_max)[0])
            chk = tick.check(x, inputs)
            if not chk.ok:
                continue
            backup = self.safety_filter.certify(inputs, chk, tick)
            if backup is None:
                raw_status += ', safety filter: no verified stop from the next state'
                continue
            if not np.array_equal(backup[:, 0], inputs[:, 0]):
                # the filter certified another first input (the setpoint filter's smaller variants): what is applied
                # is what was certified, so the certificate is the plan
                inputs = backup
                chk = tick.check(x, inputs)
            self.safety_filter.accept(backup)
            accepted, status = (inputs, chk, None), ('solved' if exact_ok else 'solved_inexact')
            break
        if accepted is None:
            accepted, status = self.safety_filter.fallback(tick, raw_status)
        inputs, chk, fallback = accepted
        if fallback is not None:
            self.counters[fallback] += 1
        self.counters[status] += 1
        self.infeasible_streak = 0 if status in ('solved', 'solved_inexact') else self.infeasible_streak + 1
        self.prev_plan = inputs
        traj = chk.trajectory
        active = self._active_counts(traj, inputs)
        active['separation'] = self._active_pairs(traj)
        if self.n > CANDIDATE_MIN_DRONES:                # per step from a KD-tree: the same minimum
            min_dist = min(min_separation(traj[:, h, :3], self.pairs.radii)[0] for h in range(1, traj.shape[1]))
        elif self.n > 1:
            iu = np.triu_indices(self.n, 1)
            min_dist = float(pairwise_distances(np.swapaxes(traj[:, 1:, :3], 0, 1))[:, iu[0], iu[1]].min())
        else:
            min_dist = float('inf')
        msg = f'{status}' + (f' via {fallback}' if fallback else '') + f' ({raw_status})'
        return MPCResult(u0=inputs[:, 0].copy(), plan_inputs=inputs, plan_states=traj, status=status, fallback=fallback,
                         verified=chk.ok, solver_status=raw_status, solve_time_s=time.perf_counter() - t0,
                         iterations=proposal.iterations, sqp_iterations=proposal.solves,
                         min_predicted_separation_m=min_dist, min_predicted_margin_m=chk.min_separation_margin_m,
                         active=active, pairs_kept=int(len(tick.kept)), pairs_total=int(len(self.pairs)), message=msg,
                         backup_inputs=self.safety_filter.sequence_to_rest(tick, inputs), propose_time_s=propose_s)

    def _active_counts(self, traj, inputs):
        p, tol = self.problem, 1e-4
        speed = np.linalg.norm(traj[:, 1:, 3:], axis=-1)
        acc = np.linalg.norm(inputs, axis=-1)
        clear = p.domain.clearance(traj[:, 1:, :3]) - p.radii[:, None]
        return {'input_limit': int((acc >= p.u_max * (1 - tol)).sum()),
                'speed_limit': int((speed >= p.v_max * (1 - tol)).sum()),
                'airspace': int((clear <= tol).sum())}

    def _active_pairs(self, traj):
        """(k, l, h) of every pair within 1e-4 m of r_k + r_l at a step h = 1..H of the roll-out ``traj``; with many
        drones over the candidates whose samples can come that close (:func:`.pairs.candidate_pairs`, each drone's
        reach its farthest sample from the start): the same list, in the same order.
        """
        if self.n < 2:
            return []
        pos = traj[:, 1:, :3]
        slack = 1e-4 + SEPARATION_TOL_M
        if self.n > CANDIDATE_MIN_DRONES:
            reach = np.linalg.norm(traj[:, :, :3] - traj[:, :1, :3], axis=-1).max(axis=1)
            cand = candidate_pairs(traj[:, 0, :3], self.pairs.radii, reach, slack)
            i, j = cand[:, 0], cand[:, 1]
            need = self.pairs.need[pair_positions(i, j, self.n)]
        else:
            i, j, need = self.pairs.index[:, 0], self.pairs.index[:, 1], self.pairs.need
        margin = np.linalg.norm(pos[i] - pos[j], axis=-1) - need[:, None]
        hit = np.argwhere(margin <= slack)
        return [(int(i[p]), int(j[p]), int(h) + 1) for p, h in hit]
