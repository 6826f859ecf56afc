"""Continuous time over one control step: a double integrator with its input held is a parabola.

Over a step of length T [s] with the input a held (zero-order hold, Section 3.1), a drone's
position is p(t) = p0 + v0 t + a t^2 / 2, t in [0, T]; the difference of two drones is the same
kind of curve, q(t) = q0 + q1 t + q2 t^2 / 2 (q0 = p_k - p_l, q1 = v_k - v_l, q2 = a_k - a_l).
The constraints of the paper hold at t = k dt; this module gives them between the samples:

* :func:`norm_extremes`: the exact minimum and maximum of ||q(t)|| over [0, T] (separation of a
  pair; distance from a sphere's centre). ||q||^2 is a quartic in t whose derivative
  2 q . q' = 2 [c3 t^3 + c2 t^2 + c1 t + c0] with c3 = q2.q2 / 2, c2 = 3 q1.q2 / 2,
  c1 = q1.q1 + q0.q2, c0 = q0.q1 is a cubic: the extremes are at t = 0, t = T or one of its
  real roots in between (found from the companion matrix, polished by Newton steps).
* :func:`chord_lower_bound`: a cheap lower bound of min ||q(t)||. The chord from q(0) to q(T),
  parametrised in time, differs from the curve by q2 t (T - t) / 2, at most ||q2|| T^2 / 8, so
  min ||q(t)|| >= dist(0, chord segment) - ||q2|| T^2 / 8.

Derivation of the planning margins that make the sampled constraints hold in continuous time
(:func:`separation_margin_m`, :func:`airspace_margin_m`). With ||v|| <= V at the samples and
||a|| <= U, a drone moves (v0 + v1) T / 2, at most V T, over a step: the chord of a pair is
at most 2 V T long, and the curve leaves it by at most 2 U T^2 / 8. If both ends of the chord are
at least D from the origin, every point of the chord is at least sqrt(D^2 - (V T)^2) from it
(the foot of the perpendicular splits the chord in two, one part at most V T long, whose end is
at least D away), so min ||q(t)|| >= sqrt(D^2 - (V T)^2) - U T^2 / 4. That is >= d as soon as

    D >= sqrt((d + U T^2 / 4)^2 + (V T)^2),   i.e. a margin  m(d) = sqrt((d + U T^2/4)^2 + (V T)^2) - d

at the samples keeps a pair at least d apart in continuous time; m(d) decreases with d, so the
margin for the smallest pair distance serves every pair. For the airspace, a convex set: the
chord between two admissible centres is admissible, and the curve leaves it by at most
U T^2 / 8, so a clearance margin of U T^2 / 8 suffices.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['norm_extremes', 'chord_lower_bound', 'origin_distance', 'segment_distances', 'separation_margin_m',
           'airspace_margin_m']


def separation_margin_m(distance_m: float, v_max: float, u_max: float, dt: float) -> float:
    """Margin [m] at the samples that keeps two drones ``distance_m`` apart in continuous time (module docstring).

    m(d) = sqrt((d + U dt^2 / 4)^2 + (V dt)^2) - d, for speeds <= V [m/s] at the samples, inputs
    <= U [m/s^2] held over steps of dt [s]. About 2.3 cm for d = 2 m, V = 2.5, U = 3, dt = 0.1.
    """
    c = 0.25 * u_max * dt * dt
    return float(math.hypot(distance_m + c, v_max * dt) - distance_m)


def airspace_margin_m(u_max: float, dt: float) -> float:
    """Clearance margin [m] at the samples that keeps a ball inside a convex airspace in continuous time:
    U dt^2 / 8 (the curve's largest distance from its chord; module docstring). 3.75 mm for U = 3, dt = 0.1.
    """
    return 0.125 * u_max * dt * dt


def chord_lower_bound(q0: np.ndarray, q_end: np.ndarray, q2: np.ndarray, duration: float) -> np.ndarray:
    """A lower bound of min_t ||q(t)|| over a step (module docstring), for (..., 3) arrays.

    ``q0``, ``q_end``: the curve at t = 0 and t = ``duration`` [m]; ``q2``: its second derivative
    [m/s^2]. Returns dist(0, segment [q0, q_end]) - ||q2|| duration^2 / 8 [m].
    """
    return origin_distance(q0, q_end) - 0.125 * duration * duration * np.linalg.norm(q2, axis=-1)


def origin_distance(q0: np.ndarray, q_end: np.ndarray) -> np.ndarray:
    """dist(0, segment [q0, q_end]) [m] for (..., 3) arrays: the least ||q(t)|| of a difference that moves at
    constant velocity from q0 to q_end (two drones flying straight segments in the same time).
    """
    q0, q_end = np.asarray(q0, float), np.asarray(q_end, float)
    e = q_end - q0
    ee = np.sum(e * e, axis=-1)
    s = np.clip(-np.sum(q0 * e, axis=-1) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
    return np.linalg.norm(q0 + s[..., None] * e, axis=-1)


def segment_distances(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Minimum distance between segments [a0, a1] and [b0, b1] [m], for broadcastable (..., 3) arrays.

    Standard clamped closest-point computation (Ericson, Real-Time Collision Detection 5.1.9),
    with the degenerate (point) segments handled.
    """
    a0, a1, b0, b1 = (np.asarray(v, float) for v in (a0, a1, b0, b1))
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    d1, d2, r = np.broadcast_arrays(d1, d2, r)
    a = np.einsum('...i,...i->...', d1, d1)
    e = np.einsum('...i,...i->...', d2, d2)
    f = np.einsum('...i,...i->...', d2, r)
    c = np.einsum('...i,...i->...', d1, r)
    b = np.einsum('...i,...i->...', d1, d2)
    eps = 1e-12
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.where(denom > eps, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(e <= eps, np.clip(-c / np.where(a > eps, a, 1.0), 0.0, 1.0), s)    # [b0, b1] a point
    s = np.where(a <= eps, 0.0, s)
    t = np.where(e > eps, (b * s + f) / np.where(e > eps, e, 1.0), 0.0)
    # Re-clamp t and recompute s where t left [0, 1].
    t_cl = np.clip(t, 0.0, 1.0)
    s_re = np.where(a > eps, np.clip((t_cl * b - c) / np.where(a > eps, a, 1.0), 0.0, 1.0), 0.0)
    s = np.where(t != t_cl, s_re, s)
    return np.linalg.norm(r + d1 * s[..., None] - d2 * t_cl[..., None], axis=-1)


def _critical_times(q0, q1, q2, duration):
    """Candidate times (M, 5) in [0, duration]: the ends and the real parts of the roots of the cubic
    q . q' = 0 (module docstring), clipped; extra candidates only add points of the curve.
    """
    T = float(duration)
    # in s = t / T the cubic is (c3 T^3) s^3 + (c2 T^2) s^2 + (c1 T) s + c0
    a3 = 0.5 * np.sum(q2 * q2, axis=-1) * T ** 3
    a2 = 1.5 * np.sum(q1 * q2, axis=-1) * T ** 2
    a1 = (np.sum(q1 * q1, axis=-1) + np.sum(q0 * q2, axis=-1)) * T
    a0 = np.sum(q0 * q1, axis=-1)
    m = len(a0)
    roots = np.full((m, 3), 0.0)
    scale = np.maximum.reduce([np.abs(a3), np.abs(a2), np.abs(a1), np.abs(a0), np.full(m, 1e-300)])
    cubic = np.abs(a3) > 1e-10 * scale
    quad = ~cubic & (np.abs(a2) > 1e-10 * scale)
    lin = ~cubic & ~quad & (np.abs(a1) > 1e-10 * scale)
    if cubic.any():
        b2, b1, b0 = a2[cubic] / a3[cubic], a1[cubic] / a3[cubic], a0[cubic] / a3[cubic]
        comp = np.zeros((int(cubic.sum()), 3, 3))
        comp[:, 0, :] = -np.stack([b2, b1, b0], axis=1)
        comp[:, 1, 0] = 1.0
        comp[:, 2, 1] = 1.0
        roots[cubic] = np.linalg.eigvals(comp).real
    if quad.any():
        b, c, d = a2[quad], a1[quad], a0[quad]
        disc = np.sqrt(np.maximum(c * c - 4 * b * d, 0.0))
        roots[quad, 0] = (-c + disc) / (2 * b)
        roots[quad, 1] = (-c - disc) / (2 * b)
    if lin.any():
        roots[lin, 0] = -a0[lin] / a1[lin]
    s = np.clip(roots, 0.0, 1.0)
    for _ in range(3):                               # Newton polish on the cubic itself (clipped to the step)
        f = ((a3[:, None] * s + a2[:, None]) * s + a1[:, None]) * s + a0[:, None]
        df = (3 * a3[:, None] * s + 2 * a2[:, None]) * s + a1[:, None]
        ok = np.abs(df) > 1e-12 * scale[:, None]
        s = np.clip(np.where(ok, s - f / np.where(ok, df, 1.0), s), 0.0, 1.0)
    return T * np.concatenate([np.zeros((m, 1)), np.ones((m, 1)), s], axis=1)


def norm_extremes(q0: np.ndarray, q1: np.ndarray, q2: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact (min, max) over t in [0, ``duration``] of ||q0 + q1 t + q2 t^2 / 2|| for (M, 3) arrays [m, m/s, m/s^2]."""
    q0, q1, q2 = (np.asarray(a, float).reshape(-1, 3) for a in (q0, q1, q2))
    if not len(q0):
        return np.zeros(0), np.zeros(0)
    t = _critical_times(q0, q1, q2, duration)[:, :, None]              # (M, 5, 1)
    norms = np.linalg.norm(q0[:, None] + q1[:, None] * t + 0.5 * q2[:, None] * t * t, axis=-1)
    return norms.min(axis=1), norms.max(axis=1)
