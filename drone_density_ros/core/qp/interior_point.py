"""The interior point of the structured QP: homogeneous self-dual embedding, NT scaling, Mehrotra steps.

Primal-dual interior point on the homogeneous self-dual embedding of the conic QP
``min 1/2 w'P w + q'w  s.t.  G w + s = h, s in K`` (:mod:`.assembly`; the formulation of
Clarabel, Goulart & Chen 2024): variables (w, s, z, tau, kappa), residuals

    r_x = P w + G'z + q tau,   r_z = G w + s - h tau,   r_tau = q'w + h'z + w'P w / tau + kappa,

Nesterov-Todd scaling W per cone (:class:`.cones.NTScaling`, ``W z = W^-1 s = lambda``),
Mehrotra predictor-corrector with ``sigma = (1 - alpha_aff)^3`` and step fraction 0.99 of the
largest step that stays in the cones (:func:`.cones.max_step`). Each Newton step solves the
augmented system ``[P G'; G -W^2] [dw; dz] = [r1; r2]`` through the reduced positive-definite
system

    (P + G' W^-2 G) dw = r1 + G' W^-2 r2,      dz = W^-2 (G dw - r2),

whose Cholesky factor (:class:`.linalg.NewtonMatrixMixin`) serves the three right-hand sides of
an iteration (tau direction ``[-q; h]``, predictor, corrector). Late in the solve W^-2 spans ~15
orders of magnitude and the reduced solution alone loses the dual residual, so once
``1e-15 max eig(W^-2)`` exceeds ``|r_x| / tau`` it is refined once on the augmented system,
whose residuals involve W^2 only. The tau step comes from the tau row,
``dtau = (-eta r_tau + d_kappa/tau - q'dw2 - h'dz2 - 2 w'P dw2 / tau) / den``, and the slack
step from the primal row, ``ds = -eta r_z - G dw + h dtau``, so that the primal residual shrinks
exactly by ``1 - alpha eta``.

Start. Cold: ``(P + G'G) w = G'h - q``, ``s = h - G w``, ``z = -s``, each shifted into the cone
(:func:`.cones.shift_into_cone`, Clarabel's choice), tau = kappa = 1. Warm (from the previous
plan): ``s = h - G w`` pushed ``warm_margin`` inside every cone and ``z = warm_mu s^-1``, a point
on the central path (s o z = mu0 e); about 30 % fewer iterations than the cold start, which is
used when a warm solve does not end ``Solved`` or ``PrimalInfeasible``.

Termination (on ``w/tau``, ``s/tau``, ``z/tau``): ``Solved`` when the primal and dual residuals
are below ``tol_feas`` relative to the data and iterate norms (max norms),

    |r_z| / (tau + max(tau |h|, |G w|, |s|)) <= tol_feas,   |r_x| / (tau + max(tau |q|, |P w|, |G'z|)) <= tol_feas,

and the duality gap ``|pobj - dobj|`` below ``tol_gap`` (absolute, or relative to the
objective) -- Clarabel's default tolerances; ``AlmostSolved`` when only the reduced tolerances
were met when the method stopped. ``PrimalInfeasible`` is reported only with a *verified*
Farkas certificate: for z in K* every feasible w satisfies ``h'z = (G'z)'w + s'z >= -||G'z|| X``,
where ``X = u_max sqrt(N H')`` bounds ``||w||`` on the feasible set (each 3-block of w is an
input of norm <= u_max), so ``h'z + X ||G'z|| < 0`` proves that no feasible point exists.
``Accepted``: the caller's ``accept(inputs)`` took an iterate (from the third on). Other
statuses (``MaxIterations``, ``InsufficientProgress``, ``NumericalError``) return no inputs.
"""

from __future__ import annotations

import math

import numpy as np

from .cones import NTScaling, max_step, min_eig, shift_into_cone
from .linalg import DIAG6, SYM_A, SYM_B, inf_norm

__all__ = ['InteriorPointMixin']

_STEP_FRACTION = 0.99
_REFINE_EPS, _REFINE_FRAC, _REFINE_STEPS = 1e-15, 1.0, 1   # when and how much to refine (see _ipm)


class InteriorPointMixin:
    """The homogeneous self-dual interior point of :class:`.structured.StructuredQP` (see the module docstring).

    Reads the per-solve data of :class:`.assembly.AssemblyMixin` (``G``, ``q``, ``hvec``, ``Pm``,
    ``T``, ``c``, sizes ``ml``, ``nc``, ``nq``, ``m``, ``nx``, ``x_bound``), factors with
    :meth:`.linalg.NewtonMatrixMixin._factor`, and the options ``max_iter``, ``tol_*``,
    ``warm_mu``, ``warm_margin`` and ``_accept``; on ``Solved`` sets ``_duals``.
    """

    def _certificate(self, z, hz, Gtz) -> bool:
        """True when z proves primal infeasibility: z in K* and ``h'z + X ||G'z|| < 0`` (X bounds ||w||)."""
        bound = 1.01 * self.x_bound * math.sqrt(float(Gtz @ Gtz)) + 1e-12 * float(np.abs(self.hvec) @ np.abs(z))
        return hz + bound < 0 and bool(np.all(min_eig(z, self.ml, self.nc) >= 0))

    def _start(self, guess):
        """Initial (x, [s; z], tau, kappa).

        Cold: ``(P + G'G) x = G'h - q``, ``s = h - G x``, ``z = -s``, each shifted into the cone
        (Clarabel's choice). Warm (``guess`` given): x = guess, s = h - G x pushed inside by
        ``warm_margin`` per cone, and z = mu0 s^-1 (the Jordan inverse ``J s / det s``), so that
        s o z = mu0 e: a point on the central path.
        """
        ml, nc, nq, m = self.ml, self.nc, self.nq, self.m
        G, hv = self.G, self.hvec
        SZ = np.empty((2, m))
        if guess is None:
            B6 = np.zeros((6, nq))
            B6[DIAG6] = 1.0
            c = self._factor(np.ones(ml), B6)
            if c is None:
                return None
            x = c.solve(self.G.rmv(hv) - self.q)
            SZ[0] = hv - G.mv(x)
            SZ[1] = -SZ[0]
            shift_into_cone(SZ[0], ml, nc)
            shift_into_cone(SZ[1], ml, nc)
            return x, SZ, 1.0, 1.0
        x = guess.copy()
        mu0, dl = self.warm_mu, self.warm_margin
        s = SZ[0]
        s[:] = hv - G.mv(x)
        s0, s1 = s[:nc], s[nc:].reshape(3, nq)
        nr = np.zeros(nc)
        nr[ml:] = np.sqrt(np.sum(s1 * s1, axis=0))
        np.maximum(s0, nr + dl, out=s0)
        det = (s0 - nr) * (s0 + nr)
        SZ[1, :nc] = (mu0 / det) * s0
        SZ[1, nc:] = (s1 * (-mu0 / det[ml:])).ravel()
        return x, SZ, 1.0, mu0

    def _ipm(self, guess):
        """Homogeneous self-dual interior point; returns (w flat or None, status, iterations).

        Cone vectors are stored as :mod:`.cones` describes; slacks and duals are stacked,
        ``SZ = [s; z]`` (2, m), so that the scaling and step-length computations run once for both.

        Each direction solves the augmented system ``[P G'; G -W^2] [dx; dz] = [r1; r2]`` through
        the Cholesky factor of ``P + G'W^-2 G``; once W^-2 spans many orders of magnitude (late
        iterations) its solution is refined against the augmented system itself, whose
        residuals involve W^2 only and stay accurate. The slack step is taken from the primal
        row, ``ds = -eta r_z - G dx + h dtau``, so the primal residual shrinks exactly by
        ``1 - alpha eta``.
        """
        ml, nq, nc, m, nx = self.ml, self.nq, self.nc, self.m, self.nx
        G, q, hv = self.G, self.q, self.hvec
        Pm, shp = self.Pm, (self.n, self.hw, 3)
        start = self._start(guess)
        if start is None:
            return None, 'NumericalError', 0
        x, SZ, tau, kappa = start
        V0, V1 = SZ[:, :nc], SZ[:, nc:].reshape(2, 3, nq)
        hnorm, qnorm = inf_norm(hv), inf_norm(q)
        best, status, it = None, 'MaxIterations', 0
        B6 = np.empty((6, nq))
        sc = NTScaling(ml, nq)
        for it in range(self.max_iter + 1):
            s, z = SZ
            # -- residuals and termination
            Gx = G.mv(x)
            Px = (Pm @ x.reshape(shp)).ravel()
            Gtz = G.rmv(z)
            xPx, qx, hz = float(x @ Px), float(q @ x), float(hv @ z)
            rx = Px + Gtz
            rx += q * tau
            rz = Gx + s
            rz -= hv * tau
            rtau = qx + hz + xPx / tau + kappa
            pobj = (0.5 * xPx / tau + qx) / tau
            dobj = (-0.5 * xPx / tau - hz) / tau
            gap = abs(pobj - dobj)
            gap = min(gap, gap / max(1.0, min(abs(pobj), abs(dobj))))
            if gap <= self.tol_gap_red:
                pr_rel = inf_norm(rz) / (tau + max(tau * hnorm, inf_norm(Gx), inf_norm(s)))
                du_rel = inf_norm(rx) / (tau + max(tau * qnorm, inf_norm(Px), inf_norm(Gtz)))
                if pr_rel <= self.tol_feas and du_rel <= self.tol_feas and gap <= self.tol_gap:
                    self._duals = (z[:ml] / tau, z[ml:nc] / tau)     # for the active-set warm start
                    return x / tau, 'Solved', it
                if pr_rel <= self.tol_feas_red and du_rel <= self.tol_feas_red:
                    score = max(pr_rel, du_rel, gap)
                    if best is None or score < best[0]:
                        best = (score, x / tau)
            if hz < 0 and self._certificate(z, hz, Gtz):
                return None, 'PrimalInfeasible', it
            if self._accept is not None and it >= 2 and self._accept(self.T @ (x / tau).reshape(shp) + self.c):
                return x / tau, 'Accepted', it
            if it == self.max_iter:
                break
            # -- Nesterov-Todd scaling
            det2 = V0 * V0                                      # (2, nc): s'Js, z'Jz
            det2[:, ml:] -= np.add.reduce(V1 * V1, axis=1)
            if det2.min() <= 0 or not (tau > 0 and kappa > 0):
                status = 'NumericalError'
                break
            sc.update(V0, V1, det2)
            lam = sc.wmul(z, False)
            lam0, lam1 = lam[:nc], lam[nc:].reshape(3, nq)
            mu = (float(s @ z) + tau * kappa) / (nc + 1)
            # Newton matrix: orthant W^-2 = z/s; SOC lower-right 3 x 3 block of W^-2 = (I + 2 w1 w1') / eta^2
            w1 = sc.w1
            np.multiply(w1[SYM_A], w1[SYM_B], out=B6)
            B6 *= 2.0
            B6[DIAG6] += 1.0
            B6 *= sc.ieta2[ml:]
            c = self._factor(sc.ieta2[:ml], B6)
            if c is None:
                status = 'NumericalError'
                break
            # iterative refinement once the expected error of the reduced solve, ~ eps max(W^-2) |G|^2,
            # is no longer small against the dual residual (late iterations)
            refine = _REFINE_EPS * sc.max_winv2() > _REFINE_FRAC * inf_norm(rx) / tau

            # tau direction (rhs [-q; h]) and predictor (d_s = lam o lam, so W (lam \ d_s) = s) in one solve
            r1 = np.empty((2, nx))
            np.negative(q, out=r1[0])
            np.negative(rx, out=r1[1])
            r2 = np.empty((2, m))
            r2[0] = hv
            np.subtract(s, rz, out=r2[1])
            dx, dz, gdx = self._kkt(c, sc, r1, r2, refine)
            dx1, dz1, gdx1 = dx[0], dz[0], gdx[0]
            den = float(q @ dx1 + hv @ dz1 + (2.0 / tau) * (Px @ dx1)) - xPx / tau ** 2 - kappa / tau
            tk = (tau, kappa, rtau, den, Px)

            aff = self._direction(tk, 1.0, tau * kappa, dx[1], dz[1], gdx[1], dx1, dz1, gdx1, rz)
            sigma = (1.0 - min(1.0, max_step(SZ, V0, V1, det2, tau, kappa, aff, ml, nc, nq))) ** 3
            # corrector: d_s = lam o lam + (W^-1 ds_a) o (W dz_a) - sigma mu e; W (lam \ d_s) = s + W (lam \ rest)
            _, dSZa, dtau_a, dkap_a = aff
            smu = sigma * mu
            a = sc.wmul(dSZa[0], True)
            b = sc.wmul(dSZa[1], False)
            a0, a1, b0, b1 = a[:nc], a[nc:].reshape(3, nq), b[:nc], b[nc:].reshape(3, nq)
            t = np.empty(m)
            t0, t1 = t[:nc], t[nc:].reshape(3, nq)
            np.multiply(a0, b0, out=t0)                         # Jordan product a o b ...
            t0[ml:] += np.add.reduce(a1 * b1, axis=0)
            t0 -= smu                                           # ... minus sigma mu e
            np.multiply(a1, b0[ml:], out=t1)
            t1 += b1 * a0[ml:]
            y0 = lam0 * t0                                      # lam \ t
            y0[ml:] -= np.add.reduce(lam1 * t1, axis=0)
            y0 /= sc.det_lam
            t1 -= y0[ml:] * lam1
            t1 /= lam0[ml:]
            t0[:] = y0
            wds = sc.wmul(t, False)
            wds += s
            dkap = tau * kappa + dtau_a * dkap_a - smu
            er = 1.0 - sigma
            dx2, dz2, gdx2 = self._kkt(c, sc, (-er * rx)[None], (wds - er * rz)[None], refine)
            step = self._direction(tk, er, dkap, dx2[0], dz2[0], gdx2[0], dx1, dz1, gdx1, rz)
            alpha = min(1.0, _STEP_FRACTION * max_step(SZ, V0, V1, det2, tau, kappa, step, ml, nc, nq))
            if not np.isfinite(alpha) or alpha < 1e-12:
                status = 'InsufficientProgress'
                break
            ddx, dSZ, dtau, dkappa = step
            x += alpha * ddx
            dSZ *= alpha
            SZ += dSZ
            tau += alpha * dtau
            kappa += alpha * dkappa
        if best is not None:
            return best[1], 'AlmostSolved', it
        return None, status, it

    def _kkt(self, c, sc, r1, r2, refine):
        """Solve ``[P G'; G -W^2] [dx; dz] = [r1; r2]`` for r1 (k, nx), r2 (k, m); returns (dx, dz, G dx).

        Reduced system ``(P + G'W^-2 G) dx = r1 + G'W^-2 r2``, ``dz = W^-2 (G dx - r2)``; with
        ``refine`` up to three steps of iterative refinement on the augmented system.
        """
        G, Pm = self.G, self.Pm
        dx = c.solve((r1 + G.rmv(sc.wsq(r2, True))).T).T
        gdx = G.mv(dx)
        dz = sc.wsq(gdx - r2, True)
        if refine:
            rnorm = max(inf_norm(r1), inf_norm(r2), 1.0)
            for _ in range(_REFINE_STEPS):
                e1 = r1 - (Pm @ dx.reshape(-1, self.n, self.hw, 3)).reshape(dx.shape) - G.rmv(dz)
                e2 = r2 - gdx + sc.wsq(dz, False)
                if max(inf_norm(e1), inf_norm(e2)) <= 1e-14 * rnorm:
                    break
                ddx = c.solve((e1 + G.rmv(sc.wsq(e2, True))).T).T
                gddx = G.mv(ddx)
                dx += ddx
                gdx += gddx
                dz += sc.wsq(gddx - e2, True)
        return dx, dz, gdx

    def _direction(self, tk, eta_r, dkap, dx2, dz2, gdx2, dx1, dz1, gdx1, rz):
        """The tau step from the tau row, then the whole direction (dx, d[s; z] (2, m), dtau, dkappa).

        ``dtau = (-eta r_tau + d_kappa/tau - q'dx2 - h'dz2 - 2 x'P dx2 / tau) / den``; the slack
        step comes from the primal row: ``ds = -eta r_z - G dx + h dtau``.
        """
        tau, kappa, rtau, den, Px = tk
        q, hv = self.q, self.hvec
        dtau = (-eta_r * rtau + dkap / tau - float(q @ dx2 + hv @ dz2 + (2.0 / tau) * (Px @ dx2))) / den
        dSZ = np.empty((2, self.m))
        np.multiply(dz1, dtau, out=dSZ[1])
        dSZ[1] += dz2
        np.multiply(hv, dtau, out=dSZ[0])
        dSZ[0] -= gdx2
        dSZ[0] -= dtau * gdx1
        dSZ[0] -= eta_r * rz
        return dx2 + dtau * dx1, dSZ, dtau, -(dkap + kappa * dtau) / tau
