"""The reference solver of the convexified joint MPC: the sparse conic QP solved by Clarabel.

Not the controller's solver (that is :class:`.structured.StructuredQP`, which solves the same
problem to the same optimum, much faster): the tests and ``scripts/bench_qp.py`` check the
structured solver against this one.

Sparse (multiple-shooting) form: per drone k and step h = 0..H-1 the variables are
u_k(h), p_k(h+1), v_k(h+1) [m/s^2, m, m/s], tied by the exact double-integrator rows
(Section 3.1). The cost of Section 3.2 is then diagonal. Constraints, in the conic form
A z + s = b, s in K:

* dynamics and (optionally) terminal rest v_k(H) = 0: zero cone;
* separation linearised around a plan ``p_hat``: with a unit normal n per pair and step,
  ``n . (p_k(h) - p_l(h)) >= r_k + r_l + SEP_MARGIN_M``. For *any* unit n this half-space lies
  inside ``||p_k - p_l|| >= r_k + r_l`` (Cauchy-Schwarz), so a feasible QP solution is
  collision-free on the model: an inner approximation, never an outer one;
* the airspace: box rows (cube) or a cone ``||p - c|| <= R - r - DOMAIN_MARGIN_M`` (sphere);
* ``||u_k(h)|| <= u_max`` and ``||v_k(h+1)|| <= v_max``: second-order cones, exact 2-norms.

Clarabel (interior point, sparse LDL) solves it. The assembly is vectorised; only the
separation rows, the right-hand side and the linear cost change from tick to tick.
"""

from __future__ import annotations

import time

import clarabel
import numpy as np
import scipy.sparse as sp

from ..problem import MPCProblem
from .solution import DOMAIN_MARGIN_M, SEP_MARGIN_M, QPSolution

__all__ = ['ClarabelQP']


class ClarabelQP:
    """The convexified joint MPC of one :class:`~..problem.MPCProblem`, solved by Clarabel.

    Parameters
    ----------
    problem : MPCProblem
        Drones (radii [m]), airspace, horizon H [steps], dt [s], limits, weights and terminal rest.

    Attributes
    ----------
    settings : clarabel.DefaultSettings
        Clarabel's settings (tolerances, ``max_iter`` 80), which a caller may tighten.
    """

    def __init__(self, problem: MPCProblem):
        self.problem = problem
        self.n, self.h = problem.n, problem.horizon
        self.nz = self.n * self.h * 9
        self._build_static()
        self.settings = clarabel.DefaultSettings()
        self.settings.verbose = False
        self.settings.max_iter = 80
        self.settings.presolve_enable = False

    # -- layout -----------------------------------------------------------------------------------
    def col(self, k, h, c):
        """Column of component c (0-2 u(h), 3-5 p(h+1), 6-8 v(h+1)) of drone k at step h."""
        return (np.asarray(k) * self.h + np.asarray(h)) * 9 + np.asarray(c)

    def _grid(self):
        """Drone, step and axis indices (N, H, 3) of every input component."""
        return np.meshgrid(np.arange(self.n), np.arange(self.h), np.arange(3), indexing='ij')

    # -- static part: cost, dynamics, airspace, norm cones ---------------------------------------
    def _build_static(self):
        """Cost, dynamics (zero cone), airspace rows and norm cones: everything but the separation rows."""
        prob = self.problem
        n, H, dt = self.n, self.h, prob.dt
        qp, qv, r, qt = prob.weights
        k, h, a = (x.ravel() for x in self._grid())
        diag = np.zeros(self.nz)
        diag[self.col(k, h, a)] = 2 * r
        diag[self.col(k, h, 3 + a)] = 2 * qp + 2 * qt * (h == H - 1)
        diag[self.col(k, h, 6 + a)] = 2 * qv
        self.P = sp.diags(diag, format='csc')
        # Dynamics (zero cone), rows 2 per (k, h, a):
        #   p(h+1) - p(h) - dt v(h) - dt^2/2 u(h) = [h == 0] (p0 + dt v0)
        #   v(h+1) - v(h) - dt u(h)               = [h == 0] v0
        rp = 2 * ((k * H + h) * 3 + a)
        rv = rp + 1
        later = h > 0
        rows = [rp, rp, rv, rv, rp[later], rp[later], rv[later]]
        cols = [self.col(k, h, 3 + a), self.col(k, h, a), self.col(k, h, 6 + a), self.col(k, h, a),
                self.col(k[later], h[later] - 1, 3 + a[later]), self.col(k[later], h[later] - 1, 6 + a[later]),
                self.col(k[later], h[later] - 1, 6 + a[later])]
        vals = [np.ones(k.size), np.full(k.size, -0.5 * dt * dt), np.ones(k.size), np.full(k.size, -dt),
                -np.ones(later.sum()), np.full(later.sum(), -dt), -np.ones(later.sum())]
        self.m_dyn = 2 * n * H * 3
        if prob.terminal_rest:
            kk, aa = np.meshgrid(np.arange(n), np.arange(3), indexing='ij')
            rows.append(self.m_dyn + (kk * 3 + aa).ravel())
            cols.append(self.col(kk, H - 1, 6 + aa).ravel())
            vals.append(np.ones(kk.size))
            self.m_zero = self.m_dyn + 3 * n
        else:
            self.m_zero = self.m_dyn
        self.A_zero = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                    shape=(self.m_zero, self.nz))
        self._dyn_rows0 = (rp[h == 0], rv[h == 0], k[h == 0], a[h == 0])
        # Airspace box rows (nonnegative): p <= hi - r ; -p <= -(lo + r).
        self.m_box = 0
        soc_rows, soc_cols, soc_vals = [], [], []
        sphere = prob.domain.kind == 'sphere'
        if not sphere:
            rb = (k * H + h) * 3 + a
            mb = n * H * 3
            self.A_box = sp.csc_matrix((np.concatenate([np.ones(k.size), -np.ones(k.size)]),
                                        (np.concatenate([rb, mb + rb]),
                                         np.concatenate([self.col(k, h, 3 + a)] * 2))), shape=(2 * mb, self.nz))
            self.m_box = 2 * mb
        # Norm cones, 4 rows each: [bound; -x].
        blk = (k * H + h)
        off = 0
        for comp in (0, 6):                                   # u(h) cones, then v(h+1) cones
            soc_rows.append(off + 4 * blk + 1 + a)
            soc_cols.append(self.col(k, h, comp + a))
            soc_vals.append(-np.ones(k.size))
            off += 4 * n * H
        if sphere:                                             # ||p(h+1) - c|| <= R - r
            soc_rows.append(off + 4 * blk + 1 + a)
            soc_cols.append(self.col(k, h, 3 + a))
            soc_vals.append(-np.ones(k.size))
            off += 4 * n * H
        self.m_soc = off
        self.A_soc = sp.csc_matrix((np.concatenate(soc_vals), (np.concatenate(soc_rows), np.concatenate(soc_cols))),
                                   shape=(self.m_soc, self.nz))
        self.b_soc = np.zeros(self.m_soc)
        self.b_soc[0:4 * n * H:4] = prob.u_max
        self.b_soc[4 * n * H:8 * n * H:4] = prob.v_max
        if sphere:
            b_s = np.zeros((n, H, 4))
            b_s[:, :, 0] = (prob.domain.radius - prob.planning_radii - DOMAIN_MARGIN_M)[:, None]
            b_s[:, :, 1:] = -prob.domain.center
            self.b_soc[8 * n * H:] = b_s.ravel()
        else:
            lo, hi = prob.domain.bounding_box
            r_ = prob.planning_radii[:, None, None] + DOMAIN_MARGIN_M
            self.b_box = np.concatenate([np.broadcast_to(hi - r_, (n, H, 3)).ravel(),
                                         np.broadcast_to(-(lo + r_), (n, H, 3)).ravel()])
        self.soc_cones = [clarabel.SecondOrderConeT(4)] * (self.m_soc // 4)
        self._diag = diag

    # -- per-tick parts ------------------------------------------------------------------------------
    def linear_cost(self, goals: np.ndarray, input_reference: np.ndarray | None = None) -> np.ndarray:
        """Q of the QP for goals (N, 3) [m]: -2 (qp + qt [h = H-1]) goal on the positions, and -2 r u_ref on the
        first step's inputs for an input reference (N, 3) [m/s^2].
        """
        k, h, a = (x.ravel() for x in self._grid())
        q = np.zeros(self.nz)
        q[self.col(k, h, 3 + a)] = -self._diag[self.col(k, h, 3 + a)] * np.asarray(goals, float)[k, a]
        if input_reference is not None:
            first = h == 0
            k0, a0 = k[first], a[first]
            q[self.col(k0, 0, a0)] = -self._diag[self.col(k0, 0, a0)] * np.asarray(input_reference, float)[k0, a0]
        return q

    def separation_rows(self, pairs: np.ndarray, normals: np.ndarray, need: np.ndarray | None = None):
        """A and b of the linearised separation rows for ``pairs`` (P, 2) and unit normals (P, H, 3).

        ``need`` (P,) replaces r_k + r_l as the required distance of each pair when given.
        """
        npair = len(pairs)
        if npair == 0:
            return sp.csc_matrix((0, self.nz)), np.zeros(0)
        pi, hh, aa = np.meshgrid(np.arange(npair), np.arange(self.h), np.arange(3), indexing='ij')
        row = (pi * self.h + hh).ravel()
        nval = normals[pi, hh, aa].ravel()
        k, l = pairs[pi, 0].ravel(), pairs[pi, 1].ravel()
        A = sp.csc_matrix((np.concatenate([-nval, nval]),
                           (np.concatenate([row, row]),
                            np.concatenate([self.col(k, hh.ravel(), 3 + aa.ravel()), self.col(l, hh.ravel(), 3 + aa.ravel())]))),
                          shape=(npair * self.h, self.nz))
        d = (self.problem.pair_need(pairs) if need is None else np.asarray(need, float)) + SEP_MARGIN_M
        b = -np.repeat(d, self.h)
        return A, b

    def solve(self, states: np.ndarray, goals: np.ndarray, pairs: np.ndarray, normals: np.ndarray,
              need: np.ndarray | None = None, frozen: np.ndarray | None = None,
              input_reference: np.ndarray | None = None) -> QPSolution:
        """Solve for states (N, 6), goals (N, 3), kept pairs (P, 2) with unit normals (P, H, 3).

        ``need`` (P,) optionally replaces r_k + r_l per pair (never larger); ``frozen`` (N,)
        marks drones whose inputs are fixed to zero (their cone bound becomes 0); ``input_reference``
        (N, 3) [m/s^2] what the first step's input cost pulls toward (default 0).
        """
        t0 = time.perf_counter()
        x0 = np.asarray(states, float)
        b_zero = np.zeros(self.m_zero)
        rp, rv, k, a = self._dyn_rows0
        b_zero[rp] = x0[k, a] + self.problem.dt * x0[k, 3 + a]
        b_zero[rv] = x0[k, 3 + a]
        A_sep, b_sep = self.separation_rows(np.asarray(pairs, int).reshape(-1, 2), np.asarray(normals, float), need)
        blocks, rhs = [self.A_zero, A_sep], [b_zero, b_sep]
        m_nonneg = A_sep.shape[0] + self.m_box
        if self.m_box:
            blocks.append(self.A_box)
            rhs.append(self.b_box)
        blocks.append(self.A_soc)
        b_soc = self.b_soc
        if frozen is not None and np.any(frozen):
            b_soc = b_soc.copy()
            rows = 4 * (np.flatnonzero(frozen)[:, None] * self.h + np.arange(self.h)[None, :]).ravel()
            b_soc[rows] = 0.0
        rhs.append(b_soc)
        cones = [clarabel.ZeroConeT(self.m_zero)]
        if m_nonneg:
            cones.append(clarabel.NonnegativeConeT(m_nonneg))
        cones += self.soc_cones
        solver = clarabel.DefaultSolver(self.P, self.linear_cost(goals, input_reference),
                                        sp.vstack(blocks, format='csc'),
                                        np.concatenate(rhs), cones, self.settings)
        sol = solver.solve()
        status = str(sol.status)
        z = np.asarray(sol.x, float)
        ok = status in ('Solved', 'AlmostSolved') and z.size == self.nz and bool(np.all(np.isfinite(z)))
        active = []
        inputs = None
        if ok:
            kk, hh, aa = self._grid()
            inputs = z[self.col(kk, hh, aa)]
            if len(pairs):
                slack = (b_sep - A_sep @ z).reshape(len(pairs), self.h)
                active = [(int(pairs[p][0]), int(pairs[p][1]), int(h) + 1) for p, h in np.argwhere(slack < 1e-6)]
        return QPSolution(inputs, status, int(sol.iterations), time.perf_counter() - t0, active)
