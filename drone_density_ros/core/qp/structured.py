"""A structure-exploiting solver for the convexified joint-MPC QP: :class:`StructuredQP`.

The same problem as :class:`.clarabel_reference.ClarabelQP`, solved to the same optimum (not
approximated): the cost of Section 3.2, the exact double integrator, ``||u_k(h)|| <= u_max``
and ``||v_k(h)|| <= v_max`` as exact 2-norm second-order cones, the airspace (box rows, or the
cone ``||p_k(h) - c|| <= R - r_k``), the linearised separation half-spaces
``n . (p_k(h) - p_l(h)) >= r_k + r_l + SEP_MARGIN_M`` (or a given ``need`` instead of
r_k + r_l), optionally the terminal rest ``v_k(H) = 0`` and frozen drones (inputs fixed to
0). The same ``solve`` signature and :class:`.solution.QPSolution`; in addition
``solve(obstacles=...)`` takes one-drone rows ``n . p_k(h) >= b(h)`` (a drone against a fixed
trajectory), which add to that drone's Newton block only.

How it is built (one job per module, combined here as mixins of one solver object)
------------------------------------------------------------------------------------
* :mod:`.assembly`: the condensed form (the inputs as the only variables, w (N, H', 3)
  [m/s^2]; the cost block-diagonal per drone) and its conic standard form ``G w + s = h``,
  ``s in K`` (nonnegative rows and 4-dimensional second-order cones);
* :mod:`.cones`: the cone algebra (storage, Nesterov-Todd scaling, step length);
* :mod:`.linalg`: the sparse products with G, the Newton matrix ``P + G' W^-2 G`` (dense,
  block-structured per drone and pair) and its Cholesky factor, single-threaded BLAS;
* :mod:`.interior_point`: the homogeneous self-dual interior point (Clarabel's formulation)
  with its ``Solved`` / ``AlmostSolved`` / verified ``PrimalInfeasible`` termination;
* :mod:`.active_set`: the warm active-set path.

Warm start (default)
--------------------
Consecutive problems of the controller differ little: the second convexification of a tick
has the same state and pairs, the next tick is the same problem one step later. The last
solution (plan and multipliers; the same for the same state, otherwise shifted one step
earlier with the last step repeated, separation rows matched by pair) is used twice:

1. *Active-set path* (when N 3 H' <= ``active_set_max_vars``, no frozen drone, no pair given
   twice; :mod:`.active_set`): a primal-dual active-set Newton method from the predicted
   active set, accepted only when it passes the interior point's ``Solved`` test on the
   whole problem. Typically 1-5 steps; otherwise the interior point runs.
2. *Interior point from the previous plan* (:mod:`.interior_point`): a point on the central
   path near it, about 30 % fewer iterations than the cold start, which is used when a warm
   solve does not end ``Solved``, ``Accepted`` or ``PrimalInfeasible``.
"""

from __future__ import annotations

import time

import numpy as np

from ..problem import MPCProblem
from .active_set import ActiveSetMixin
from .assembly import AssemblyMixin
from .cones import min_eig
from .interior_point import InteriorPointMixin
from .linalg import BlasThreads, NewtonMatrixMixin
from .solution import SEP_MARGIN_M, QPSolution

__all__ = ['StructuredQP']


class StructuredQP(AssemblyMixin, NewtonMatrixMixin, ActiveSetMixin, InteriorPointMixin):
    """The convexified joint MPC (same problem as :class:`.clarabel_reference.ClarabelQP`), structured interior point.

    Parameters
    ----------
    problem : MPCProblem
        Drones (radii [m]), airspace, horizon H [steps], dt [s], limits, weights and terminal
        rest (with v(H) = 0 the last input is eliminated: a function of the others).
    max_iter : int
        Interior-point iteration limit.
    tol_feas, tol_gap : float
        Relative primal/dual residual and (absolute or relative) duality-gap tolerances of ``Solved``.
    tol_feas_reduced, tol_gap_reduced : float
        The same for ``AlmostSolved``.
    warm_start : bool
        Start from the previous solution (see the module docstring); ``reset`` forgets it.
    warm_mu, warm_margin : float
        Central-path parameter mu0 and the interior margin of the warm start (scaled units).
    blas_threads : int or None
        OpenBLAS threads during a solve (restored afterwards; None leaves them alone).
    input_block : int
        Move blocking: this many consecutive steps share one input (1 = every step its own input;
        2 halves the variables, and the dense factorisation costs an eighth). The constraints
        stay on every step, so a solution is still feasible for the fine problem; only the
        optimum is over the coarser inputs.
    active_set_max_vars, active_set_iter : int
        The warm active-set path is tried when N 3 H' <= ``active_set_max_vars`` (0: never;
        the braking QP, whose active set changes much from tick to tick, runs it off). The default,
        no limit, covers every problem the package accepts (N <= 1000): measured at N = 25 it halves
        the nominal solve (median 46 -> 13 ms); with its Schur complement factored sparse for many
        active rows or variables (:func:`.linalg.sparse_schur_solve`) the whole tick's median at
        N = 100, H = 5 (first 30 ticks, both cores busy with other work) fell 1020-1121 -> 564-634 ms
        random and 513-624 -> 434-441 ms antipodal, and at N = 1000 random (4 ticks) 8.6 -> 1.4 s;
        before, the interior point alone ran above 800 variables,
        with at most ``active_set_iter`` Newton steps before the interior-point method takes over;
        when the sets cycle, up to ``active_set_single_iter`` more with one change per step.

    Notes
    -----
    ``solve`` returns a :class:`.solution.QPSolution` exactly like ``ClarabelQP.solve``;
    ``iterations`` counts interior-point iterations plus the Newton steps of the active-set
    path. ``r_input`` must be positive (as the scenario's config checks demand), which makes P
    positive definite. An instance keeps the last solution for its warm start (``reset``
    forgets it), so it is not meant to be shared between threads.
    """

    def __init__(self, problem: MPCProblem, *, max_iter: int = 80, tol_feas: float = 1e-8, tol_gap: float = 1e-8,
                 tol_feas_reduced: float = 1e-4, tol_gap_reduced: float = 5e-5, warm_start: bool = True,
                 warm_mu: float = 1e-2, warm_margin: float = 1e-3, blas_threads: int | None = 1,
                 active_set_max_vars: int = 10 ** 9, active_set_iter: int = 12, active_set_single_iter: int = 12,
                 input_block: int = 1):
        self.input_block = int(input_block)
        if self.input_block < 1:
            raise ValueError(f'input_block: must be >= 1, got {input_block}')
        self.problem = problem
        self.n, self.h = problem.n, problem.horizon
        self.max_iter = int(max_iter)
        self.tol_feas, self.tol_gap = float(tol_feas), float(tol_gap)
        self.tol_feas_red, self.tol_gap_red = float(tol_feas_reduced), float(tol_gap_reduced)
        self.warm_start = bool(warm_start)
        self.warm_mu, self.warm_margin = float(warm_mu), float(warm_margin)
        self.blas_threads = blas_threads
        self.active_set_max_vars, self.active_set_iter = int(active_set_max_vars), int(active_set_iter)
        self.active_set_single_iter = int(active_set_single_iter)
        self._last = None
        self._build_static()

    # -- solve -----------------------------------------------------------------------------------------------
    def solve(self, states: np.ndarray, goals: np.ndarray, pairs: np.ndarray, normals: np.ndarray,
              need: np.ndarray | None = None, frozen: np.ndarray | None = None, accept=None,
              obstacles=None, airspace_radii: np.ndarray | None = None,
              input_reference: np.ndarray | None = None) -> QPSolution:
        """Solve for states (N, 6), goals (N, 3), kept pairs (P, 2) with unit normals (P, H, 3).

        Parameters
        ----------
        states : array (N, 6)
            Current positions [m] and velocities [m/s].
        goals : array (N, 3)
            Goal positions [m].
        pairs : array (P, 2) of int
            Drone pairs (k, l) with a linearised separation row at every step.
        normals : array (P, H, 3)
            Unit normals n of ``n . (p_k(h+1) - p_l(h+1)) >= d_kl + SEP_MARGIN_M``, h = 0..H-1.
        need : array (P,), optional
            Required distances d_kl [m] replacing r_k + r_l (as in ``ClarabelQP.solve``).
        frozen : array (N,) of bool, optional
            Drones whose inputs are fixed to zero (``ClarabelQP`` sets their input bound to 0).
        accept : callable, optional
            ``accept(inputs (N, H, 3)) -> bool``, asked at every interior-point iterate (from
            the third on): when it returns True the solve stops there with status
            ``Accepted``. For feasibility problems such as the safety filter's braking
            problem, where any plan that passes the true constraints will do and optimality
            is not needed.
        obstacles : tuple (drones (Q,), normals (Q, H, 3), offsets (Q, H)), optional
            One-drone separation rows ``n . p_k(h+1) >= offset(h) + SEP_MARGIN_M`` [m]: drone k
            against a trajectory that is not a variable (with ``offset = d + n . p_fixed(h+1)``
            the linearised separation from a drone following p_fixed). They add to drone k's
            Newton block only, so a problem over a few drones among fixed others stays small.
        airspace_radii : array (N,), optional
            The radii [m] of the airspace rows (default the problem's planning radii): a drone
            already closer to the boundary than its planning radius keeps to where it is.

        input_reference : array (N, 3), optional
            The acceleration [m/s^2] the first step's input cost pulls toward, r_input ||u(0) - u_ref||^2
            (default 0).

        Returns
        -------
        QPSolution
            Optimal inputs (N, H, 3) [m/s^2] (None unless solved), status, iterations, time [s],
            active separation rows (slack < 1e-6 m) as (k, l, h).
        """
        t0 = time.perf_counter()
        x0 = np.asarray(states, float).reshape(self.n, 6)
        pairs_in = np.asarray(pairs, int).reshape(-1, 2)
        normals_in = np.asarray(normals, float).reshape(len(pairs_in), self.h, 3)
        if need is None:
            d_in = self.problem.pair_need(pairs_in) + SEP_MARGIN_M
        else:
            d_in = np.asarray(need, float).reshape(len(pairs_in)) + SEP_MARGIN_M
        fz = None if frozen is None or not np.any(frozen) else np.asarray(frozen, bool).reshape(self.n)
        if len(pairs_in) and np.any(pairs_in[:, 0] == pairs_in[:, 1]):      # 0 >= d + margin > 0: never feasible
            return QPSolution(None, 'PrimalInfeasible', 0, time.perf_counter() - t0, [])
        if fz is not None and self.problem.terminal_rest and np.any(x0[fz, 3:] != 0):  # u = 0 cannot reach v(H) = 0
            return QPSolution(None, 'PrimalInfeasible', 0, time.perf_counter() - t0, [])
        pr, nr = pairs_in, normals_in
        swap = pr[:, 0] > pr[:, 1]
        if swap.any():                                         # k < l, the same half-spaces
            pr = np.where(swap[:, None], pr[:, ::-1], pr)
            nr = np.where(swap[:, None, None], -nr, nr)
        obs = None
        if obstacles is not None and len(obstacles[0]):
            ok = np.asarray(obstacles[0], int).reshape(-1)
            obs = (ok, np.asarray(obstacles[1], float).reshape(len(ok), self.h, 3),
                   np.asarray(obstacles[2], float).reshape(len(ok), self.h) + SEP_MARGIN_M)
            if ok.min() < 0 or ok.max() >= self.n:
                raise ValueError(f'obstacles: drone indices must be in [0, {self.n}), got {ok.min()}..{ok.max()}')
        self._setup(x0, goals, pr, nr, d_in, fz, obs, airspace_radii, input_reference)
        self._duals = None
        self._accept = accept
        if self.hw == 0:
            w, status, iters = self._trivial()
        else:
            same = self._last is not None and np.array_equal(self._last[0], x0)
            guess = self._warm_guess(same, fz)
            w, status, iters = None, 'NotRun', 0
            with BlasThreads.limit(self.blas_threads):
                if guess is not None and fz is None and self.dup is None and self.nx <= self.active_set_max_vars:
                    lam, alpha = self._predicted_duals(same, pr)
                    w, status, iters = self._active_set(guess, lam, alpha)
                if w is None:
                    w, status, it2 = self._ipm(guess)
                    iters += it2
                    if guess is not None and status not in ('Solved', 'Accepted', 'PrimalInfeasible'):
                        w2, status2, it3 = self._ipm(None)     # the warm start did not work out: start cold
                        iters += it3
                        if w2 is not None or w is None:
                            w, status = w2, status2
        inputs, active = None, []
        if w is not None:
            w = w.reshape(self.n, self.hw, 3)
            inputs = self.T @ w + self.c
            if self.warm_start:
                keys = pr[:, 0] * self.n + pr[:, 1]
                self._last = (x0.copy(), inputs, self._duals, keys)
            if len(pairs_in):
                pos = self.pc + self.Tp @ w
                k, l = pairs_in[:, 0], pairs_in[:, 1]
                slack = np.sum(normals_in * (pos[k] - pos[l]), axis=-1) - d_in[:, None]
                active = [(int(pairs_in[p][0]), int(pairs_in[p][1]), int(h) + 1) for p, h in np.argwhere(slack < 1e-6)]
        return QPSolution(inputs, status, iters, time.perf_counter() - t0, active)

    def reset(self) -> None:
        """Forget the warm start."""
        self._last = None

    def _warm_guess(self, same, frozen):
        """Starting inputs w from the last solution: the same plan for the same state, else shifted by one step."""
        if not self.warm_start or self._last is None:
            return None
        u = self._last[1]
        if not same:
            u = np.concatenate([u[:, 1:], u[:, -1:]], axis=1)
        w = u[:, ::self.input_block][:, :self.hw].copy()      # one input per block
        if frozen is not None:
            w[frozen] = 0.0
        return w.ravel()

    def _trivial(self):
        """H' = 0 (H = 1 with terminal rest): the inputs are fixed, only feasibility is left to check."""
        ok = bool(np.all(min_eig(self.hvec, self.ml, self.nc) >= -1e-9))
        return (np.zeros(0), 'Solved', 0) if ok else (None, 'PrimalInfeasible', 0)
