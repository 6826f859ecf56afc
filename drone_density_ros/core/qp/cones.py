"""The cone algebra of the interior point: storage, Nesterov-Todd scaling, step length, interior shift.

The cone K of the structured QP (:mod:`.assembly`) is a product of nonnegative rows and
4-dimensional second-order cones ``{(t, y): ||y|| <= t}``. A cone vector of length
m = ml + 4 nq is stored "ragged structure of arrays": ``v[:nc]`` (nc = ml + nq) holds the
first component of every cone (the ml orthant rows first, then the nq SOCs), ``v[nc:]``
reshaped (3, nq) the other three components of the SOCs. An orthant row is the cone
{(s, 0, 0, 0)}, so one formula serves both (its vector part is simply absent), each a few
numpy calls on contiguous arrays; slacks and duals are stacked, ``SZ = [s; z]`` (2, m), so
that scaling and step length run once for both. Units: an orthant row is in metres (a box or
separation slack), a SOC is scaled to a unit bound, ``(1, u/u_max)`` and so on (dimensionless).

With ``J = diag(1, -1, -1, -1)``: ``det v = v'Jv = v0^2 - ||v1||^2``, the eigenvalues are
``v0 -/+ ||v1||``, the Jordan product is ``(a o b)0 = a'b``, ``(a o b)1 = a0 b1 + b0 a1``,
the identity ``e = (1, 0, 0, 0)`` and the inverse ``v^-1 = J v / det v``.
"""

from __future__ import annotations

import numpy as np

from .linalg import inf_norm

__all__ = ['NTScaling', 'max_step', 'min_eig', 'shift_into_cone']


class NTScaling:
    """Nesterov-Todd scaling of all cones, W = eta Wbar, ``Wbar = [[w0, w1'], [w1, I + w1 w1'/(1 + w0)]]``.

    With ``sbar = s/sqrt(s'Js)``, ``zbar = z/sqrt(z'Jz)``, ``2 gamma = sqrt(2 + 2 sbar'zbar)``:
    ``wbar = (sbar + J zbar) / (2 gamma)`` (w0^2 - |w1|^2 = 1), ``eta = (s'Js / z'Jz)^(1/4)``;
    then ``W z = W^-1 s = lambda``. On an orthant row this is ``W = sqrt(s/z)``.
    """

    def __init__(self, ml, nq):
        self.ml, self.nq, self.nc = ml, nq, ml + nq

    def update(self, V0, V1, det2):
        """Scaling for stacked first components V0 (2, nc), vector parts V1 (2, 3, nq), determinants det2."""
        ml = self.ml
        dets = np.sqrt(det2)
        B0 = V0 / dets
        B1 = V1 / dets[:, None, ml:]
        g2 = B0[0] * B0[1]
        g2[ml:] += np.add.reduce(B1[0] * B1[1], axis=0)
        g2 = np.sqrt(2.0 + 2.0 * g2)                            # 2 gamma
        self.w0 = w0 = (B0[0] + B0[1]) / g2
        self.w1 = (B1[0] - B1[1]) / g2[ml:]
        self.eta = eta = np.sqrt(dets[0] / dets[1])
        self.ieta = 1.0 / eta
        self.f = 1.0 / (1.0 + w0[ml:])
        self.eta_q, self.ieta_q = eta[ml:], self.ieta[ml:]
        self.ieta2 = self.ieta * self.ieta
        self.eta2 = eta * eta
        self.det_lam = dets[0] * dets[1]                        # det(lambda) = sqrt(det s det z)

    def max_winv2(self) -> float:
        """Upper bound of the largest eigenvalue of W^-2 over all cones, max eta^-2 (w0 + |w1|)^2 <= 4 eta^-2 w0^2."""
        return 4.0 * float((self.ieta2 * self.w0 * self.w0).max())

    def wmul(self, v, inv):
        """W v (``inv``: W^-1 v) for cone vectors v (..., m)."""
        nc, ml, nq = self.nc, self.ml, self.nq
        w0, w1 = self.w0, self.w1
        v0, v1 = v[..., :nc], v[..., nc:].reshape(v.shape[:-1] + (3, nq))
        d = np.add.reduce(w1 * v1, axis=-2)
        out = np.empty_like(v)
        o0, o1 = out[..., :nc], out[..., nc:].reshape(v1.shape)
        np.multiply(w0, v0, out=o0)
        if inv:                                                 # Wbar^-1 = J Wbar J
            o0[..., ml:] -= d
            o0 *= self.ieta
            np.multiply((d * self.f - v0[..., ml:])[..., None, :], w1, out=o1)
            o1 += v1
            o1 *= self.ieta_q
        else:
            o0[..., ml:] += d
            o0 *= self.eta
            np.multiply((d * self.f + v0[..., ml:])[..., None, :], w1, out=o1)
            o1 += v1
            o1 *= self.eta_q
        return out

    def wsq(self, v, inv):
        """W^2 v = eta^2 (2 w (w'v) - J v) (``inv``: W^-2 v = eta^-2 (2 Jw ((Jw)'v) - J v))."""
        nc, ml, nq = self.nc, self.ml, self.nq
        w0, w1 = self.w0, self.w1
        v0, v1 = v[..., :nc], v[..., nc:].reshape(v.shape[:-1] + (3, nq))
        d = w0 * v0
        if inv:
            d[..., ml:] -= np.add.reduce(w1 * v1, axis=-2)
            scl = self.ieta2
        else:
            d[..., ml:] += np.add.reduce(w1 * v1, axis=-2)
            scl = self.eta2
        d *= 2.0
        out = np.empty_like(v)
        o0, o1 = out[..., :nc], out[..., nc:].reshape(v1.shape)
        np.multiply(d, w0, out=o0)
        o0 -= v0
        o0 *= scl
        np.multiply(d[..., None, ml:], w1, out=o1)
        if inv:
            np.subtract(v1, o1, out=o1)
        else:
            o1 += v1
        o1 *= scl[ml:]
        return out


def max_step(SZ, V0, V1, det2, tau, kappa, d, ml, nc, nq):
    """Largest alpha keeping s, z, tau, kappa in their cones along direction d.

    det(s + alpha d) = c + 2 b alpha + a alpha^2 (c = det s > 0) vanishes at beta = 1/alpha with
    c beta^2 + 2 b beta + a = 0; the first crossing is the largest root
    beta = (sqrt(b^2 - a c) - b) / c. Without real roots (b^2 < a c) the cone is never left. An
    orthant row has b^2 = a c exactly, hence the relative tolerance.
    """
    _, dSZ, dtau, dkappa = d
    beta = max(0.0, -dtau / tau, -dkappa / kappa)
    D0, D1 = dSZ[:, :nc], dSZ[:, nc:].reshape(2, 3, nq)
    a_ = D0 * D0
    a_[:, ml:] -= np.add.reduce(D1 * D1, axis=1)
    b_ = V0 * D0
    b_[:, ml:] -= np.add.reduce(V1 * D1, axis=1)
    bb = b_ * b_
    disc = bb - a_ * det2
    root = np.sqrt(np.abs(disc))
    root -= b_
    root /= det2
    root[disc < -1e-12 * bb] = 0.0
    beta = max(beta, float(root.max()))
    return 1.0 / beta if beta > 0 else np.inf


def min_eig(v, ml, nc):
    """Smallest eigenvalue v0 - ||v1|| of every cone of a cone vector (orthant rows: v0)."""
    e = v[:nc].copy()
    e[ml:] -= np.sqrt(np.sum(v[nc:].reshape(3, -1) ** 2, axis=0))
    return e


def shift_into_cone(v, ml, nc):
    """Shift a cone vector into the interior in place: add (1 + t) e when its min eigenvalue -t >= -1e-8 (CVXOPT)."""
    t = -float(min_eig(v, ml, nc).min())
    if t >= -1e-8 * max(inf_norm(v), 1.0):
        v[:nc] += 1.0 + t
