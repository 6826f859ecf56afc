"""The braking problem: a verified way for every drone to come to rest from given states.

The safety filter (:mod:`.safety_filter`) needs, from a state, a plan that stops every drone
safely: to certify a nominal plan (a stop from the state it leads to) and as a fallback.
Straight braking (each drone decelerates at u_max along its velocity,
:func:`.prediction.braking_plan`) is tried first; when it is unsafe, a convexified QP
(:class:`.qp.StructuredQP`) minimises the speed over a horizon long enough to stop, with
terminal rest and the separation linearised around straight braking:

    min sum_h ||v_k(h)||^2 + 0.01 ||u_k(h)||^2  s.t. the double integrator, v_k(hb) = 0,
    n . (p_k(h) - p_l(h)) >= d_kl (n: the normal of the straight-braking plan; d_kl the tick's
    planning distance, r_k + r_l plus the continuous-time margin), ||u|| <= u_max,
    ||v|| <= v_max, the airspace (with its margin).

Only the drones that straight braking leaves unsafe need to steer: the QP is solved over
them and their near neighbours (:meth:`BrakePlanner.with_neighbours`), every other drone
braking straight as a fixed obstacle (one-drone rows), which is a fraction of the joint
problem's size in a crowd, with inputs held for up to 3 steps; when that finds no plan the
caller accepts, over all drones with inputs held for up to 2 steps (finer: more room to
steer). Every iterate is checked with :func:`.safety.check_plan` on the pairs that can fail
(the same function on a subset of pairs).
"""

from __future__ import annotations

import math

import numpy as np

from .dynamics import clamp_norm
from .prediction import braking_plan, rollout
from .safety import SEPARATION_TOL_M, pair_margins_over_steps

__all__ = ['BrakePlanner', 'BRAKE_QP_CACHE', 'BRAKE_ROW_SLACK_M', 'BRAKE_INPUT_BLOCK', 'BRAKE_INPUT_BLOCK_FINE']

BRAKE_QP_CACHE = 12
"""Braking QPs kept built (by horizon and drone subset radii): all drones and the recent subset sizes."""

BRAKE_ROW_SLACK_M = 1.0
"""Pairs of the braking problem over a subset get QP rows when straight braking brings them within this
distance [m] of contact (all pairs are checked exactly; see :meth:`BrakePlanner._subset`)."""

BRAKE_INPUT_BLOCK = 3
"""Most steps per input of the first braking QP (move blocking, :class:`.qp.StructuredQP` ``input_block``): a
third of the variables, about 1/27 of each block's factorisation; its constraints, and the exact check of the
plan it returns, stay on every step. A horizon of hb steps gets min(3, hb // 2) (at least two inputs; 1 for
hb = 3). Measured (N = 100 random, 30 ticks, quiet machine, alternating): median per tick 339-340 ms with 2 steps
per input, 233-276 ms with 3, 283-287 ms with 4. Coarser inputs steer less: two drones head-on among hovering
ones that must make room (test_mpc) have a stop with 2 and none with 3, hence the second attempt's
:data:`BRAKE_INPUT_BLOCK_FINE`."""

BRAKE_INPUT_BLOCK_FINE = 2
"""Most steps per input of the second braking QP, over all drones, when the first found no stop."""


class BrakePlanner:
    """Plans to rest for the drones of ``problem`` (see the module docstring).

    Parameters
    ----------
    problem : MPCProblem
        The joint problem (radii, airspace, limits, dt; its horizon and weights are not used).
    pairs : PairGeometry
        All pairs (tie-break directions for coincident drones).

    Attributes
    ----------
    max_steps : int
        The longest braking horizon [steps]: max(H, ceil(v_max / (u_max dt)) + 2), the stop
        from v_max plus two steps of room to steer.
    """

    def __init__(self, problem, pairs):
        self.problem, self.pairs = problem, pairs
        self.max_steps = max(problem.horizon, int(math.ceil(problem.v_max / (problem.u_max * problem.dt))) + 2)
        self._qps: dict = {}      # braking QPs by (horizon [steps], radii), least recently used first

    def reset(self) -> None:
        """Forget the warm starts of the braking QPs."""
        for qp in self._qps.values():
            qp.reset()

    def steps(self, x: np.ndarray) -> int:
        """Horizon of the braking problem from states x [steps]: the straight stopping time of
        the fastest drone, ceil(max |v| / (u_max dt)), plus 2 steps of room to steer while
        stopping; at most :attr:`max_steps` (the stop from v_max), at least 3.

        The braking QP's cost grows with the square of its horizon, and in dense traffic
        drones are mostly slower than v_max, so sizing it by the current speeds is the
        largest saving of the safety filter.
        """
        p = self.problem
        speed = float(np.linalg.norm(x[:, 3:], axis=1).max()) if len(x) else 0.0
        return int(min(self.max_steps, max(3, math.ceil(speed / (p.u_max * p.dt) - 1e-9) + 2)))

    def straight(self, x: np.ndarray) -> np.ndarray:
        """Straight braking from x over :attr:`max_steps` (inputs (N, max_steps, 3) [m/s^2])."""
        return braking_plan(x, self.max_steps, self.problem.u_max, self.problem.dt)

    def plan(self, x, tick, accept=None, optional=False):
        """A plan (N, hb, 3) that brings every drone to rest from states x, or None.

        Straight braking when it is safe; else the braking QP (module docstring) over the drones
        straight braking leaves unsafe (:meth:`straight_unsafe`) and their near neighbours
        (:meth:`with_neighbours`), with inputs of :data:`BRAKE_INPUT_BLOCK` steps, then, when that
        finds no plan that ``accept`` (inputs -> bool, the true constraint check) takes, over all
        drones with inputs of :data:`BRAKE_INPUT_BLOCK_FINE` steps. ``accept`` also ends the
        interior point early at the first iterate that passes it: the filter needs a safe stop,
        not the slowest one. ``optional``
        (certifying a nominal plan): no second attempt past the tick's deadline. (A coarser
        time grid with inflated radii was tried: cheaper per solve, but it certifies too few
        plans and the 7-drone swap then deadlocks.)
        """
        p, allp = self.problem, self.pairs.index
        hb = self.steps(x)
        straight = braking_plan(x, hb, p.u_max, p.dt)
        traj = rollout(x, straight, p.dt)
        lin = traj[:, 1:, :3]
        pos = x[:, :3]
        dist = np.linalg.norm(pos[allp[:, 0]] - pos[allp[:, 1]], axis=1)
        pr = np.flatnonzero(dist <= tick.planning_need + 2 * hb * p.dt * p.v_max)
        dp = lin[allp[pr, 0]] - lin[allp[pr, 1]]
        nrm = np.linalg.norm(dp, axis=-1, keepdims=True)
        normals = np.where(nrm > 1e-9, dp / np.maximum(nrm, 1e-12), self.pairs.tilt_dirs[pr][:, None, :])
        # closest approach over the straight stop, in continuous time, less the required distance
        gap = pair_margins_over_steps(traj, straight, allp[pr, 0], allp[pr, 1], tick.required()[pr],
                                      p.dt).min(axis=1, initial=np.inf)
        clear = (p.domain.clearance_over_step(traj[:, :-1, :3], traj[:, :-1, 3:], straight, p.dt)
                 - p.radii[:, None]).min(axis=1, initial=np.inf)

        steer = self.straight_unsafe(pr, gap, clear)
        if not steer.any():
            return clamp_norm(straight, p.u_max)[0]          # exactly ||u|| <= u_max, as the plant enforces it
        steer = self.with_neighbours(steer, pr, gap)
        geom = (pr, normals, gap, lin, straight)
        coarse, fine = (max(1, min(b, hb // 2)) for b in (BRAKE_INPUT_BLOCK, BRAKE_INPUT_BLOCK_FINE))
        plan = self._subset(x, hb, steer, geom, tick, accept, coarse)
        if plan is None and not (steer.all() and coarse == fine) and not (optional and tick.past_deadline()):
            plan = self._subset(x, hb, np.ones(p.n, bool), geom, tick, accept, fine)
        elif plan is not None and not steer.all():
            tick.counters['brake_qp_subset'] += 1
        return plan

    def _qp_for(self, hb: int, radii: np.ndarray, block: int):
        """The braking QP over drones with these radii, horizon hb [steps] and ``block`` steps per input (cached, a
        few sizes kept).

        The one over all drones starts from its previous solution; one over a subset does not
        (the next subset of that size is other drones).
        """
        from .qp import StructuredQP

        key = (hb, block, radii.tobytes())
        warm = radii.size == self.problem.n
        qp = self._qps.pop(key, None)
        if qp is None:
            problem = self.problem.replace(radii=radii, horizon=hb, q_position=0.0, q_velocity=1.0, r_input=0.01,
                                           q_terminal=0.0, terminal_rest=True)
            qp = StructuredQP(problem, tol_gap=1e-3, max_iter=30, active_set_max_vars=0, input_block=block,
                              warm_start=warm)
        self._qps[key] = qp                                 # most recently used last
        while len(self._qps) > BRAKE_QP_CACHE:
            self._qps.pop(next(iter(self._qps)))
        return qp

    def straight_unsafe(self, pr: np.ndarray, gap: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """Drones (N,) bool that straight braking leaves unsafe: in a pair of ``pr`` (indices into all pairs)
        whose closest approach less its required distance, ``gap`` (len(pr),) [m], is negative, or whose
        ball's least clearance less r_k, ``clearance`` (N,) [m], is (both over the stop in continuous time).
        """
        i, j = self.pairs.index[pr, 0], self.pairs.index[pr, 1]
        close = gap < -SEPARATION_TOL_M
        bad = np.zeros(self.problem.n, bool)
        bad[i[close]] = True
        bad[j[close]] = True
        bad |= clearance < -SEPARATION_TOL_M
        return bad

    def with_neighbours(self, steer: np.ndarray, pr: np.ndarray, gap: np.ndarray) -> np.ndarray:
        """The drones ``steer`` (N,) bool and every drone that straight braking brings within
        :data:`BRAKE_ROW_SLACK_M` of contact with one of them (``gap`` (len(pr),) [m]: closest approach less the
        required distance of the pairs ``pr``, indices into all pairs): those the subset QP would otherwise hold
        as fixed obstacles beside a steering drone.

        Why: boxed in by neighbours that may not move, a steering drone often has no stop at all, and the subset
        QP then spends a whole interior point proving it infeasible before the problem over all drones is solved.
        Measured (N = 100 random at the density of N = 25 in [0,8]^3, 40 ticks; the [0,8]^3 N = 25 antipodal
        swap, whole run; README "Performance"): subset QPs found a stop in 23 of 37 and 85 of 102 calls with the
        unsafe drones alone, in 31 of 32 and 75 of 75 with their neighbours; braking-QP time 8.6 -> 3.5 s and
        1.9 -> 1.5 s (with the inputs of :data:`BRAKE_INPUT_BLOCK`).
        """
        i, j = self.pairs.index[pr, 0], self.pairs.index[pr, 1]
        near = gap < BRAKE_ROW_SLACK_M
        out = steer.copy()
        out[i[near & steer[j]]] = True
        out[j[near & steer[i]]] = True
        return out

    def _subset(self, x, hb, steer, geom, tick, accept, block):
        """The braking QP over the drones ``steer`` only, the others braking straight (their positions
        ``lin``): the full plan (N, hb, 3), or None when it finds none that ``accept`` takes.

        Every pair of ``pr`` with a steering drone is checked exactly on each iterate (the
        others brake straight, as :meth:`straight_unsafe` found safe), but only those that
        come within ``BRAKE_ROW_SLACK_M`` of contact on straight braking get QP rows; when the
        solution is unsafe for want of the others, the problem is solved again with all of them.
        """
        p = self.problem
        pr, normals, gap, lin, straight = geom
        sub = np.flatnonzero(steer)
        index = np.full(p.n, -1)
        index[sub] = np.arange(sub.size)
        i, j = self.pairs.index[pr, 0], self.pairs.index[pr, 1]
        need = tick.planning_need[pr]                       # what the QP's rows ask (the checks: tick.required())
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
        # What an iterate can break: the pairs with a steering drone, between the drones they involve.
        can_fail = pr[steer[i] | steer[j]]
        involved = np.union1d(sub, self.pairs.index[can_fail].ravel())
        x_inv, straight_inv, sub_inv = x[involved], straight[involved], np.searchsorted(involved, sub)
        xs = x[sub]
        qp = self._qp_for(hb, p.radii[sub], block)
        frozen = tick.frozen[sub] if tick.any_frozen else None

        def full(u, base=straight, rows=sub):
            out = base.copy()
            out[rows] = clamp_norm(u, p.u_max)[0]           # exactly ||u|| <= u_max, as the plant enforces it
            return out

        def safe(u):
            return tick.check(x_inv, full(u, straight_inv, sub_inv), pairs=can_fail, drones=involved).ok

        for rows_in, rows_obs in ((near[inner], obs_near), (slice(None), slice(None))):
            sol = qp.solve(xs, xs[:, :3], pin[rows_in], normals[inner][rows_in], need[inner][rows_in], frozen, accept=safe,
                           obstacles=(obs_k[rows_obs], obs_n[rows_obs], obs_b[rows_obs]),
                           airspace_radii=tick.planning_radii[sub])
            if sol.inputs is None:
                return None
            plan = full(sol.inputs)
            if accept is None or accept(plan):
                return plan
            if near[inner].all() and obs_near.all():
                return None
        return None
