"""Assembly of the structured QP: the condensed problem, its conic standard form, the per-solve data.

The problem (Section 3.2, convexified) is that of :mod:`.clarabel_reference`: the cost, the
exact double integrator, ``||u_k(h)|| <= u_max``, ``||v_k(h)|| <= v_max``, the airspace, the
linearised separation half-spaces ``n . (p_k(h) - p_l(h)) >= d_kl`` (d_kl = r_k + r_l +
``SEP_MARGIN_M``, or a given ``need`` plus the margin), optionally ``v_k(H) = 0``, frozen drones
and one-drone (obstacle) rows ``n . p_k(h) >= b(h)``.

Condensed form
--------------
Per drone and axis, positions and velocities are affine in the inputs (Section 3.1,
:func:`..prediction.condensed_matrices`): ``p(1..H) = p_free + Sp u``, ``v(1..H) = v0 + Sv u``
[m, m/s; u in m/s^2], ``p_free(h) = p0 + h dt v0``. Move blocking (``input_block`` = b) lets b
consecutive steps share one input, ``u = M u_b``. With terminal rest the last block is
eliminated, ``sum_j len_j u_b(j) = -v0/dt``, so ``u = T w + c`` (b = 1: ``T = [I; -1']``,
H x (H-1), and ``u(H-1) = -v0/dt - sum_{j<H-1} u(j)``); without it ``T = M``, ``c = 0``. The
decision variable is ``w``, shape (N, H', 3) [m/s^2], H' = ceil(H/b) or one less. Every
constraint of drone k reads ``y = T_i w_k + y_c`` for a row ``T_i`` of ``Tu = T``,
``Tv = Sv T`` or ``Tp = Sp T`` (``Tall``, the *same* rows for every drone and axis; with
v(H) = 0 the last speed cone is void and dropped), and the cost is ``1/2 w'P w + q'w`` with

    Hs = Sp' Qp Sp + qv Sv'Sv + r I,      P = I_N (x) 2 T' Hs T (x) I_3,
    q_k = 2 T'[Hs c_k + Sp' Qp (p_free,k - g_k) + qv Sv' 1 v0_k - r e_0 u_ref,k]  (per axis, g_k the goal [m],
                                                        u_ref,k the input reference of the first step, default 0),

``Qp = diag(q_position, ..., q_position, q_position + q_terminal)``, qv = q_velocity,
r = r_input: P is block-diagonal, one identical 3H' x 3H' block per drone (r > 0 makes it
positive definite).

Conic standard form
-------------------
``G w + s = h``, ``s in K``, K the product of

* nonnegative rows [m]: the box ``p_a <= hi - r - DOMAIN_MARGIN_M``,
  ``-p_a <= -(lo + r + DOMAIN_MARGIN_M)``, then the separation rows
  ``-n . (p_k - p_l) <= -d_kl``, then the obstacle rows;
* 4-dimensional second-order cones, each scaled to a unit bound: ``(1, u/u_max)``,
  ``(1, v/v_max)`` and, for a sphere, ``(1, (p - c)/(R - r - DOMAIN_MARGIN_M))`` (a positive
  multiple of an exact cone constraint is the same constraint).

Rows of G are stored in the cone layout of :mod:`.cones`. G is CSR: its cone and box rows are
built once (:meth:`AssemblyMixin._static_rows`), the separation rows filled from a per-pair
template every solve (:meth:`AssemblyMixin._sep_template`, :meth:`AssemblyMixin._setup`). A
frozen drone keeps w = 0: its columns of G and entries of q are zero.
"""

from __future__ import annotations

import math

import numpy as np

from ..prediction import condensed_matrices
from .linalg import SparseOp
from .solution import DOMAIN_MARGIN_M

__all__ = ['AssemblyMixin']


class AssemblyMixin:
    """Builds the data of :class:`.structured.StructuredQP` (see the module docstring).

    Reads ``problem``, ``n``, ``h`` and ``input_block``. :meth:`_build_static` (once) sets the
    condensed rows (``T``, ``Tall``, ``Tp``, ``hw`` = H', ``nsoc``, ...), the cost (``Pm`` per drone
    and axis, ``Pblk_flat``, ``_Pinv``, ``Lc``/``Lp``/``Lv``), the bounds (``inv_t``, ``box_lo``/``box_hi``)
    and the static rows of G; :meth:`_setup` (every solve) sets ``q``, ``hvec`` (= h), ``G`` and
    the sizes ``ml`` (orthant rows), ``nc`` (cones), ``m`` (rows), with the separation data the
    Newton matrix needs.
    """

    # -- static data -------------------------------------------------------------------------------------
    def _build_static(self):
        """Everything that depends on the problem only: the condensed rows, the cost, the bounds, the static rows."""
        prob = self.problem
        self.sphere = prob.domain.kind == 'sphere'
        n, H, dt = self.n, self.h, prob.dt
        qp, qv, r, qt = prob.weights
        Sp, Sv = condensed_matrices(H, dt)
        self.Sp, self.Sv = Sp, Sv
        # Move blocking: input_block consecutive steps share one input (u = M u_b); every constraint stays on every
        # step. Terminal rest eliminates the last block: sum_b len_b u_b = -v0 / dt.
        nb = -(-H // self.input_block)
        M = np.zeros((H, nb))
        M[np.arange(H), np.arange(H) // self.input_block] = 1.0
        self.block_len = M.sum(axis=0)
        if prob.terminal_rest:
            if nb < 2:
                raise ValueError('input_block: terminal rest needs at least two input blocks in the horizon')
            T = M @ np.vstack([np.eye(nb - 1), -(self.block_len[:-1] / self.block_len[-1])[None, :]])
        else:
            T = M
        self.T = T
        self._c_rest = M[:, -1] / self.block_len[-1]              # u = T w + c: c = _c_rest (-v0 / dt) with rest
        hw = self.hw = T.shape[1]                              # H'
        hv = self.hv = H - 1 if prob.terminal_rest else H      # with v(H) = 0 the last speed cone is void
        self.Tall = np.vstack([T, (Sv @ T)[:hv], Sp @ T])      # rows: u(0..H-1), v(1..hv), p(1..H)
        self.nrow = self.Tall.shape[0]
        self.p0 = H + hv                                       # first position row
        self.Tp = self.Tall[self.p0:]
        self.nsoc = H + hv + (H if self.sphere else 0)         # the SOC rows are the first nsoc rows
        qpos = np.full(H, qp)
        qpos[-1] += qt
        Hs = Sp.T @ (qpos[:, None] * Sp) + qv * Sv.T @ Sv + r * np.eye(H)
        self.Pm = 2.0 * T.T @ Hs @ T                           # per drone and axis (H' x H')
        self.Pblk_flat = np.kron(self.Pm, np.eye(3)).ravel()
        self._Pinv = np.linalg.inv(np.kron(self.Pm, np.eye(3)))  # H^-1 of a drone without active cones
        # linear cost: q = 2 T'[Hs c + Sp' Qp (pf - g) + qv Sv' 1 v0]
        self.Lc = 2.0 * T.T @ Hs
        self.Lp = 2.0 * T.T @ Sp.T * qpos[None, :]
        self.Lv = 2.0 * qv * T.T @ Sv.T @ np.ones(H)
        self.Lu = -2.0 * r * T[0]                              # the first step's input reference (per unit of u_ref)
        # SOC bounds t (N, nsoc)
        t = np.empty((n, self.nsoc))
        t[:, :H] = prob.u_max
        t[:, H:H + hv] = prob.v_max
        self._t = t
        self.nx = n * hw * 3
        self.nq = n * self.nsoc
        self.nbox = 0 if self.sphere else n * H * 3
        self._airspace_radii = None
        self._set_airspace(prob.planning_radii, rows=False)
        self.x_bound = prob.u_max * math.sqrt(max(self.nx / 3, 1))   # ||w|| <= x_bound when feasible (certificate)
        self._hdt = (np.arange(1, H + 1) * dt)[None, :, None]
        self._newton_static()
        self._static_rows()
        self._sep_template()

    def _set_airspace(self, radii: np.ndarray, rows: bool = True) -> None:
        """The airspace rows for balls of these radii [m] (N,): box bounds, or the sphere cones' bounds
        t = R - r (their G rows are scaled by 1 / t, so those are rebuilt with ``rows``).
        """
        radii = np.asarray(radii, float).reshape(self.n)
        if self._airspace_radii is not None and np.array_equal(radii, self._airspace_radii):
            return
        self._airspace_radii = radii.copy()
        prob, H, hv = self.problem, self.h, self.hv
        if self.sphere:
            self._t[:, H + hv:] = (prob.domain.radius - radii - DOMAIN_MARGIN_M)[:, None]
        else:
            lo, hi = prob.domain.bounding_box
            rr = radii[:, None, None] + DOMAIN_MARGIN_M
            self.box_hi = np.asarray(hi, float) - rr           # (N, 1, 3)
            self.box_lo = np.asarray(lo, float) + rr
        self.inv_t = 1.0 / self._t
        self.inv_t2 = self.inv_t ** 2
        if rows and self.sphere:
            self._static_rows()

    def _col(self, k, j, a):
        """Column of G of input block j, axis a of drone k (w flattened (N, H', 3))."""
        return (np.asarray(k) * self.hw + np.asarray(j)) * 3 + np.asarray(a)

    def _static_rows(self):
        """CSR pieces (data, column indices, row counts) of the box rows and of the SOC rows.

        Row order of G (the cone layout): orthant rows [box upper; box lower; separation], then
        the first component of every SOC (empty rows: the bound is constant), then component 1
        of every SOC, component 2, component 3 ("structure of arrays").
        """
        n, H, hw, nsoc = self.n, self.h, self.hw, self.nsoc
        if not self.sphere:                                    # row (k, h, a): +-Tp[h] on axis a of drone k
            k, h, a, j = np.meshgrid(np.arange(n), np.arange(H), np.arange(3), np.arange(hw), indexing='ij')
            val = self.Tp[h, j]
            keep = val != 0
            cols = self._col(k, j, a)[keep]
            cnt = keep.reshape(n * H * 3, hw).sum(axis=1)
            self.box_csr = (np.concatenate([val[keep], -val[keep]]), np.concatenate([cols, cols]), np.concatenate([cnt, cnt]))
        # SOC (k, i), component a + 1: -Tall[i] / t[k, i] on axis a
        a, k, i, j = np.meshgrid(np.arange(3), np.arange(n), np.arange(nsoc), np.arange(hw), indexing='ij')
        val = -self.Tall[i, j] * self.inv_t[k, i]
        keep = val != 0
        cnt = np.concatenate([np.zeros(n * nsoc, np.int64), keep.reshape(3 * n * nsoc, hw).sum(axis=1)])
        self.soc_csr = (val[keep], self._col(k, j, a)[keep], cnt)

    def _sep_template(self):
        """Entries of one pair's H separation rows, in row order: (h, side, column offset, axis, Tp value)."""
        H, hw = self.h, self.hw
        h, side, j, a = np.meshgrid(np.arange(H), np.arange(2), np.arange(hw), np.arange(3), indexing='ij')
        val = self.Tp[h, j] * np.where(side == 0, -1.0, 1.0)
        keep = val != 0
        self.tpl = (h[keep], side[keep], (j * 3 + a)[keep], a[keep], val[keep])
        self.tpl_cnt = keep.reshape(H, -1).sum(axis=1)
        one = keep & (side == 0)                               # a one-drone (obstacle) row: the k side only
        self.tpl_obs = (h[one], (j * 3 + a)[one], a[one], val[one])
        self.tpl_cnt_obs = one.reshape(H, -1).sum(axis=1)

    # -- per-solve data ---------------------------------------------------------------------------------
    def _setup(self, states, goals, pairs, normals, dist, frozen, obstacles=None, airspace_radii=None,
               input_reference=None):
        """Linear cost q, right-hand side h, the CSR matrix G and the separation data of one solve.

        ``dist`` (P,) are the required distances plus margin [m]; a ``frozen`` drone keeps w = 0:
        its columns of G and entries of q are zero and its Newton block is just P (its constant
        constraint rows stay and are checked like any other). ``obstacles`` (drones (Q,), unit
        normals (Q, H, 3), bounds (Q, H) [m], margin included) are one-drone rows
        ``n . p_k(h) >= bound``, placed after the pair rows. ``airspace_radii`` (N,) [m] replaces the
        problem's planning radii in the airspace rows for this solve and the next ones.
        ``input_reference`` (N, 3) [m/s^2] shifts the first step's input cost to r_input ||u(0) - u_ref||^2: a
        linear term -2 r T' e_0 u_ref (the quadratic part is the same). The first step only: with terminal rest
        the inputs' sum is fixed, so a reference on every step would change nothing.
        """
        n, H, hw = self.n, self.h, self.hw
        if airspace_radii is not None:
            self._set_airspace(airspace_radii)
        x0 = np.asarray(states, float).reshape(n, 6)
        g = np.asarray(goals, float).reshape(n, 3)
        v0 = x0[:, None, 3:]
        c = np.zeros((n, H, 3))
        if self.problem.terminal_rest:
            c[...] = self._c_rest[None, :, None] * (-x0[:, None, 3:] / self.problem.dt)
        pf = x0[:, None, :3] + self._hdt * v0
        pc = pf + self.Sp @ c                                  # positions at w = 0 (N, H, 3)
        self.c, self.pc = c, pc
        q = self.Lc @ c + self.Lp @ (pf - g[:, None, :]) + self.Lv[None, :, None] * v0
        if input_reference is not None:
            q = q + self.Lu[None, :, None] * np.asarray(input_reference, float).reshape(n, 1, 3)
        if frozen is not None:
            q[frozen] = 0.0
        self.q = q.ravel()
        self.free = None if frozen is None else ~frozen
        npair = self.npair = len(pairs)
        nobs = self.nobs = 0 if obstacles is None else len(obstacles[0])
        self.dup, self.both_free = None, None
        ml = self.nbox * 2 + (npair + nobs) * H
        nq = self.nq
        self.ml, self.nc = ml, ml + nq
        m = self.m = ml + 4 * nq
        hv = np.empty(m)
        hl = hv[:ml]                                           # orthant rows
        nb = self.nbox
        if nb:
            hl[:nb] = (self.box_hi - pc).ravel()
            hl[nb:2 * nb] = (pc - self.box_lo).ravel()
        hv[ml:ml + nq] = 1.0                                   # SOC rows: (1, y_c / t)
        y = np.empty((n, self.nsoc, 3))
        y[:, :H] = c
        y[:, H:self.p0] = (v0 + self.Sv @ c)[:, :self.hv]
        if self.sphere:
            y[:, self.p0:] = pc - self.problem.domain.center
        y *= self.inv_t[..., None]
        hv[ml + nq:].reshape(3, nq)[...] = y.reshape(nq, 3).T
        data, ind, cnt = [], [], []
        if nb:
            data.append(self.box_csr[0])
            ind.append(self.box_csr[1])
            cnt.append(self.box_csr[2])
        if npair:
            k, l = pairs[:, 0], pairs[:, 1]
            hl[2 * nb:2 * nb + npair * H] = (np.sum(normals * (pc[k] - pc[l]), axis=-1) - dist[:, None]).ravel()
            Eabs = np.zeros((n, npair))                        # |incidence|, drones x pairs
            ar = np.arange(npair)
            Eabs[k, ar] = 1.0
            Eabs[l, ar] = 1.0
            if frozen is not None:
                Eabs[frozen] = 0.0
                self.both_free = (~frozen[k] & ~frozen[l]).astype(float)[:, None, None]
            self.Eabs = Eabs
            Gk = (self.Tp[None, :, :, None] * normals[:, :, None, :]).reshape(npair, H, 3 * hw)
            self.Gk, self.GkT = Gk, Gk.transpose(0, 2, 1).copy()
            self.pk, self.pl = k, l
            keys = k * n + l
            if npair > 1 and not np.all(keys[1:] > keys[:-1]):
                uniq, inv = np.unique(keys, return_inverse=True)
                if len(uniq) < npair:
                    self.dup = (uniq // n, uniq % n, inv)
            th, ts, toff, ta, tv = self.tpl
            base = pairs * (hw * 3)
            ind.append((base[:, ts] + toff).ravel())
            data.append((normals[:, th, ta] * tv).ravel())
            cnt.append(np.tile(self.tpl_cnt, npair))
        if nobs:
            ok, on, ob = obstacles
            hl[2 * nb + npair * H:] = (np.sum(on * pc[ok], axis=-1) - ob).ravel()
            Eobs = np.zeros((n, nobs))
            Eobs[ok, np.arange(nobs)] = 1.0
            if frozen is not None:
                Eobs[frozen] = 0.0
            self.Eobs = Eobs
            Go = (self.Tp[None, :, :, None] * on[:, :, None, :]).reshape(nobs, H, 3 * hw)
            self.Go, self.GoT = Go, Go.transpose(0, 2, 1).copy()
            th, toff, ta, tv = self.tpl_obs
            ind.append(((ok * (hw * 3))[:, None] + toff[None, :]).ravel())
            data.append((on[:, th, ta] * tv).ravel())
            cnt.append(np.tile(self.tpl_cnt_obs, nobs))
        data.append(self.soc_csr[0])
        ind.append(self.soc_csr[1])
        cnt.append(self.soc_csr[2])
        indptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(np.concatenate(cnt), out=indptr[1:])
        data, ind = np.concatenate(data), np.concatenate(ind)
        if frozen is not None:
            data[frozen[ind // (3 * hw)]] = 0.0
        self.G = SparseOp(data, ind, indptr, (m, self.nx))
        self.hvec = hv
