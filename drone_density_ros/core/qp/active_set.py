"""The warm active-set path of the structured QP: a primal-dual active-set Newton method.

Consecutive problems of the controller differ little (the second convexification of a tick
has the same state and pairs; the next tick is the same problem one step later), so the last
solution predicts the active constraints. Its multipliers are mapped onto the new rows
(:meth:`ActiveSetMixin._predicted_duals`: the same for the same state, else shifted one step
earlier with the last step repeated, separation rows matched by pair; unknown rows 0).

With the predicted active rows held as equalities -- orthant rows with ``lam > s``, cones with
``alpha + (|y|^2 - 1)/2 > 0``, held as ``|y|^2 = 1`` -- the KKT conditions are the smooth system

    P w + q + sum lam_i g_i + sum alpha_c a_c(w) = 0,   g_i'w = h_i,   (|y_c(w)|^2 - 1)/2 = 0,

(``g_i`` an orthant row of G, ``y_c = h1_c - G1_c w`` the vector part of cone c in its scaled
units, ``a_c = -G1_c' y_c`` the gradient of (|y_c|^2 - 1)/2), solved by Newton steps:
``H = P + sum alpha_c G1_c'G1_c`` is block-diagonal per drone, so a step is

    S mu = A H^-1 r + F,   S = A H^-1 A',   w+ = w + H^-1 (r - A' mu),   r = -(P w + q),

with A the active gradients, F their residuals (``-s`` of the rows, ``(|y|^2 - 1)/2`` of the
cones) and a Cholesky factor of S (dense, :func:`.linalg.dense_schur_solve`; sparse above
``SPARSE_SCHUR_MIN_ROWS`` active rows or ``SPARSE_SCHUR_MIN_VARS`` variables, :func:`.linalg.sparse_schur_solve`).
The active set is
updated after each step; when the sets cycle (a degenerate optimum: separation rows of one
pair at neighbouring steps) it changes one row or cone at a time (:func:`_one_change`).
Once it settles, the point must pass the interior point's own ``Solved`` test on the *whole*
problem -- primal feasibility of every row and cone, ``lam, alpha >= 0`` (so z = (lam; alpha;
-alpha y) is in K*), stationarity and gap, relative ``tol_feas`` / ``tol_gap`` -- and then it
is the optimum (the problem is convex, strongly so). Typically 1-5 steps; otherwise (no
settling within ``active_set_iter`` steps, dependent active gradients) the interior point of
:mod:`.interior_point` runs.
"""

from __future__ import annotations

import numpy as np

from .linalg import (DIAG6, SPARSE_SCHUR_MIN_ROWS, SPARSE_SCHUR_MIN_VARS, dense_schur_solve, inf_norm,
                     sparse_schur_solve)

__all__ = ['ActiveSetMixin']


def _one_change(active, lam, alpha, s, rho2):
    """The active sets (orthant rows, cones) after one change: drop the row or cone with the most negative
    multiplier, or else add the most violated one (``s < 0``, ``|y| > 1``); unchanged when neither exists.

    The primal-dual update (every change at once) can cycle between a few sets near a degenerate
    optimum (separation rows of one pair at neighbouring steps); one change at a time moves on.
    """
    iL, iQ = active
    lmin, amin = lam[iL].min(initial=0.0), alpha[iQ].min(initial=0.0)
    if min(lmin, amin) < 0.0:
        if lmin <= amin:
            return np.delete(iL, np.argmin(lam[iL])), iQ
        return iL, np.delete(iQ, np.argmin(alpha[iQ]))
    vL = -s
    vL[iL] = 0.0
    vQ = rho2 - 1.0
    vQ[iQ] = 0.0
    kL, kQ = int(np.argmax(vL)) if vL.size else -1, int(np.argmax(vQ)) if vQ.size else -1
    worst_L, worst_Q = (vL[kL] if kL >= 0 else 0.0), (vQ[kQ] if kQ >= 0 else 0.0)
    if max(worst_L, worst_Q) <= 1e-9:
        return iL, iQ
    if worst_L >= worst_Q:
        return np.union1d(iL, [kL]), iQ
    return iL, np.union1d(iQ, [kQ])


class ActiveSetMixin:
    """The warm active-set path of :class:`.structured.StructuredQP` (see the module docstring).

    Reads the data of :class:`.assembly.AssemblyMixin` (``G``, ``hvec``, ``q``, ``Pm``, ``_Pinv``,
    ``Qd``, ``Pblk_flat``, ``inv_t2``, sizes), the last solution ``_last`` and the options
    ``active_set_iter``, ``active_set_single_iter``, ``tol_feas``, ``tol_gap``; on success sets
    ``_duals`` (the multipliers, for the next warm start).
    """

    def _predicted_duals(self, same, pairs):
        """Multipliers of the last solution mapped onto this problem's rows (orthant lam (ml,), SOC alpha (nq,)).

        Same state: taken as they are (same rows); otherwise shifted one step earlier in the
        horizon (the last step repeated), separation rows matched by pair. Unknown rows get 0.
        """
        if self._last[2] is None:
            return np.zeros(self.ml), np.zeros(self.nq)
        lam_old, alpha_old = self._last[2]
        keys_old = self._last[3]
        n, H, nb = self.n, self.h, self.nbox
        keys = pairs[:, 0] * n + pairs[:, 1]
        if same and np.array_equal(keys, keys_old) and lam_old.size == self.ml:
            return lam_old, alpha_old
        lam = np.zeros(self.ml)
        box_old = lam_old[:2 * nb].reshape(2, n, H if nb else 0, 3)
        sep_old = lam_old[2 * nb:2 * nb + len(keys_old) * H].reshape(-1, H)
        if not same:
            box_old = np.concatenate([box_old[:, :, 1:], box_old[:, :, -1:]], axis=2)
            sep_old = np.concatenate([sep_old[:, 1:], sep_old[:, -1:]], axis=1)
            a = alpha_old.reshape(n, self.nsoc)
            cuts = [0, H, self.p0] + ([self.nsoc] if self.sphere else [])
            alpha_old = np.concatenate([np.concatenate([a[:, i:j][:, 1:], a[:, j - 1:j]], axis=1)
                                        for i, j in zip(cuts[:-1], cuts[1:])], axis=1).ravel()
        lam[:2 * nb] = box_old.ravel()
        if len(keys) and len(keys_old):
            order = np.argsort(keys_old)
            pos = np.clip(np.searchsorted(keys_old[order], keys), 0, len(keys_old) - 1)
            hit = keys_old[order][pos] == keys
            sep = np.zeros((len(keys), H))
            sep[hit] = sep_old[order[pos[hit]]]
            lam[2 * nb:2 * nb + len(keys) * H] = sep.ravel()
        return lam, alpha_old

    def _active_set(self, w, lam, alpha):
        """Primal-dual active-set Newton method from a predicted solution; (w, 'Solved', iterations) or (None, ...).

        With the active rows A (orthant rows with ``lam - s > 0``, SOCs with
        ``alpha + (|y|^2 - 1)/2 > 0``) fixed, the KKT conditions are the smooth system

            P w + q + sum lam_i g_i + sum alpha_c a_c(w) = 0,   g_i'w = h_i,   (|y_c(w)|^2 - 1)/2 = 0,

        (``a_c = -G1_c' y_c`` the gradient of (|y_c|^2 - 1)/2), solved by Newton steps:
        ``H = P + sum alpha_c G1_c'G1_c`` is block-diagonal per drone, so the step is
        ``S mu = A H^-1 r + F`` with ``S = A H^-1 A'`` (dense Cholesky, A the active gradients).
        The active set is updated after each step. The result is accepted only when it passes
        the IPM's own ``Solved`` test on the full problem -- primal feasibility of every row and
        cone, dual feasibility (lam, alpha >= 0, z = (alpha, -alpha y) in K*), stationarity and
        gap -- so it is the optimum; otherwise the interior-point method runs.
        """
        n, hw, ml, nq, nc = self.n, self.hw, self.ml, self.nq, self.nc
        m3 = 3 * hw
        G = self.G
        hl, h1 = self.hvec[:ml], self.hvec[nc:].reshape(3, nq)
        Pm, q, shp = self.Pm, self.q, (n, hw, 3)
        lam, alpha = np.maximum(lam, 0.0), np.maximum(alpha, 0.0)
        prev, seen, last, single = None, set(), None, False
        for it in range(1, self.active_set_iter + self.active_set_single_iter + 1):
            Gw = G.mv(w)
            s = hl - Gw[:ml]
            y = h1 - Gw[nc:].reshape(3, nq)
            rho2 = np.add.reduce(y * y, axis=0)
            if single:
                iL, iQ = _one_change(last, lam, alpha, s, rho2)
            else:
                iL = np.flatnonzero(lam > s)
                iQ = np.flatnonzero(alpha + 0.5 * (rho2 - 1.0) > 0.0)
            key = (iL.tobytes(), iQ.tobytes())
            if key == prev:                                    # active set settled: check the KKT conditions
                if self._kkt_verified(w, s, y, rho2, lam, alpha):
                    self._duals = (lam, alpha)
                    return w, 'Solved', it - 1
            elif key in seen and not single:                   # the sets cycle: from here one change at a time
                single = True
                iL, iQ = _one_change(last, lam, alpha, s, rho2)
                key = (iL.tobytes(), iQ.tobytes())
            elif key in seen or (it > self.active_set_iter and not single):
                return None, 'ActiveSetFailed', it             # leave it to the IPM
            seen.add(key)
            prev, last = key, (iL, iQ)
            # Newton step for this active set. H^-1 per drone: P^-1 unless one of its cones is active.
            Hinv = np.empty((n, m3, m3))
            Hinv[...] = self._Pinv
            alpha_d = np.maximum(alpha, 0.0).reshape(n, self.nsoc)
            hot = np.flatnonzero(alpha_d.max(axis=1) > 0.0)
            if hot.size:
                Bw = np.zeros((hot.size, 6, self.nrow))
                Bw[:, DIAG6, :self.nsoc] = (alpha_d[hot] * self.inv_t2[hot])[:, None, :]
                try:
                    Hinv[hot] = np.linalg.inv((Bw.reshape(hot.size, -1) @ self.Qd + self.Pblk_flat).reshape(-1, m3, m3))
                except np.linalg.LinAlgError:
                    break
            # active gradients A: orthant rows of G, and -sum_a y_a G1_a for the active cones
            na = iL.size + iQ.size
            r = -((Pm @ w.reshape(shp)).ravel() + q)
            if na:
                residual = np.concatenate([-s[iL], 0.5 * (rho2[iQ] - 1.0)])
                Hr = np.matmul(Hinv, r.reshape(n, m3, 1)).ravel()
                if na > SPARSE_SCHUR_MIN_ROWS or self.nx > SPARSE_SCHUR_MIN_VARS:   # large: A and S sparse (CHOLMOD)
                    A = G.sparse_rows(np.concatenate([iL, nc + iQ, nc + nq + iQ, nc + 2 * nq + iQ]),
                                      np.concatenate([np.ones(iL.size), -y[0, iQ], -y[1, iQ], -y[2, iQ]]),
                                      np.concatenate([np.arange(iL.size)] + [iL.size + np.arange(iQ.size)] * 3), na)
                    mu = sparse_schur_solve(A, Hinv, A @ Hr + residual)
                else:
                    A = np.zeros((na, self.nx))
                    touch = np.zeros((na, n), bool)
                    G.dense_rows(iL, A[:iL.size], touch=touch[:iL.size], block=m3)
                    for a in range(3):
                        G.dense_rows(nc + a * nq + iQ, A[iL.size:], -y[a, iQ], touch[iL.size:], m3)
                    mu = dense_schur_solve(A, Hinv, touch, A @ Hr + residual)
                if mu is None:                                 # dependent active gradients, even regularised
                    return None, 'ActiveSetFailed', it
                r -= A.T @ mu
            else:
                mu = np.zeros(0)
            w = w + np.matmul(Hinv, r.reshape(n, m3, 1)).ravel()
            lam = np.zeros(ml)
            lam[iL] = mu[:len(iL)]
            alpha = np.zeros(nq)
            alpha[iQ] = mu[len(iL):]
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(mu))):
                break
        return None, 'ActiveSetFailed', self.active_set_iter + self.active_set_single_iter

    def _kkt_verified(self, w, s, y, rho2, lam, alpha) -> bool:
        """The IPM's ``Solved`` test on (w, z) with z = (lam; alpha; -alpha y): feasibility, stationarity, gap."""
        if lam.min(initial=0.0) < -1e-9 * (1.0 + np.abs(lam).max(initial=0.0)) or alpha.min(initial=0.0) < -1e-9 * (
                1.0 + alpha.max(initial=0.0)):
            return False
        lam, alpha = np.maximum(lam, 0.0), np.maximum(alpha, 0.0)
        ml, nc, q, hv = self.ml, self.nc, self.q, self.hvec
        z = np.empty(self.m)
        z[:ml], z[ml:nc], z[nc:] = lam, alpha, (-alpha * y).ravel()
        Px = (self.Pm @ w.reshape(self.n, self.hw, 3)).ravel()
        Gtz = self.G.rmv(z)
        viol = max(-float(s.min(initial=0.0)), float(np.sqrt(rho2.max(initial=0.0))) - 1.0, 0.0)
        pr_rel = viol / (1.0 + inf_norm(hv))
        du_rel = inf_norm(Px + Gtz + q) / (1.0 + max(inf_norm(q), inf_norm(Px), inf_norm(Gtz)))
        xPx, qx, hz = float(w @ Px), float(q @ w), float(hv @ z)
        pobj, dobj = 0.5 * xPx + qx, -0.5 * xPx - hz
        gap = abs(pobj - dobj)
        gap = min(gap, gap / max(1.0, min(abs(pobj), abs(dobj))))
        return pr_rel <= self.tol_feas and du_rel <= self.tol_feas and gap <= self.tol_gap
