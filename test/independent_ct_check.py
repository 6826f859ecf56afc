"""An independent continuous-time safety checker: imports nothing from drone_density_ros.

Reads what a run leaves behind (``trajectory.npz``: ``states`` (T+1, N, 6), ``inputs`` (T, N, 3),
``radii`` (N,); and the scenario's domain as a plain dict) and computes, for the double
integrator with each input held over its step of ``dt`` seconds,

    p(t) = p_k + v_k t + a_k t^2 / 2,   t in [0, dt],

the smallest pairwise distance less r_i + r_j and the smallest boundary clearance less r_i
over *all* t, not only at the steps. Method: 64 samples per step; then, for every pair and
step that comes within 5 cm of contact or of the step's smallest sampled margin, the exact
minimum of the quartic ||dp(t)||^2 (the real roots of its cubic derivative, by numpy.roots);
for the airspace, the exact extremes of each coordinate's parabola (box) or of ||p(t) - c||
(sphere, cubic roots again). The applied acceleration is taken from the states,
a_k = (v_{k+1} - v_k) / dt (what the plant did, which is the commanded input unless it was
clamped), and the states are checked for consistency with it.
"""

from __future__ import annotations

import numpy as np

SAMPLES = 64
REFINE_WITHIN_M = 0.05


def _accelerations(states: np.ndarray, dt: float) -> np.ndarray:
    a = (states[1:, :, 3:] - states[:-1, :, 3:]) / dt
    pred = states[:-1, :, :3] + dt * states[:-1, :, 3:] + 0.5 * dt * dt * a
    err = float(np.abs(pred - states[1:, :, :3]).max(initial=0.0))
    if err > 1e-9:
        raise AssertionError(f'states are not a double integrator with held inputs (position mismatch {err:.3g} m)')
    return a


def _min_quartic(q0: np.ndarray, q1: np.ndarray, q2: np.ndarray, dt: float) -> float:
    """min over t in [0, dt] of ||q0 + q1 t + q2 t^2 / 2|| for one (3,) triple, exactly."""
    # d/dt ||q||^2 / 2 = (q0 + q1 t + q2 t^2/2) . (q1 + q2 t)
    c3 = 0.5 * q2 @ q2
    c2 = 1.5 * q1 @ q2
    c1 = q1 @ q1 + q0 @ q2
    c0 = q0 @ q1
    cands = [0.0, dt]
    coeffs = np.array([c3, c2, c1, c0])
    nz = np.flatnonzero(np.abs(coeffs) > 1e-300)
    if nz.size:
        roots = np.roots(coeffs[nz[0]:])
        cands += [float(r.real) for r in roots if abs(r.imag) < 1e-9 and 0.0 < r.real < dt]
    return min(float(np.linalg.norm(q0 + q1 * t + 0.5 * q2 * t * t)) for t in cands)


def separation(states: np.ndarray, radii: np.ndarray, dt: float) -> dict:
    """Smallest margin ||p_i - p_j|| - (r_i + r_j) [m] at the steps and in continuous time, with where."""
    states = np.asarray(states, float)
    r = np.asarray(radii, float)
    n = states.shape[1]
    out = {'sampled_m': np.inf, 'continuous_m': np.inf, 'where': None}
    if n < 2 or len(states) < 2:
        return out
    a = _accelerations(states, dt)
    i, j = np.triu_indices(n, 1)
    need = r[i] + r[j]
    t = np.linspace(0.0, dt, SAMPLES + 1)
    for k in range(len(states) - 1):
        dp = states[k, i, :3] - states[k, j, :3]
        dv = states[k, i, 3:] - states[k, j, 3:]
        da = a[k, i] - a[k, j]
        pos = dp[:, None, :] + dv[:, None, :] * t[None, :, None] + 0.5 * da[:, None, :] * t[None, :, None] ** 2
        dist = np.linalg.norm(pos, axis=-1) - need[:, None]
        out['sampled_m'] = min(out['sampled_m'], float(dist[:, 0].min()), float(dist[:, -1].min()))
        m = dist.min(axis=1)
        for p in np.flatnonzero((m < REFINE_WITHIN_M) | (m < m.min() + REFINE_WITHIN_M)):
            m[p] = min(m[p], _min_quartic(dp[p], dv[p], da[p], dt) - need[p])
        if m.min() < out['continuous_m']:
            p = int(np.argmin(m))
            out['continuous_m'] = float(m[p])
            out['where'] = {'step': k, 'pair': (int(i[p]), int(j[p]))}
    return out


def airspace(states: np.ndarray, radii: np.ndarray, domain: dict, dt: float) -> dict:
    """Smallest clearance of a safety ball from the airspace boundary [m] (clearance - r), sampled and continuous."""
    states = np.asarray(states, float)
    r = np.asarray(radii, float)
    a = _accelerations(states, dt)
    kind = domain['type']
    out = {'sampled_m': np.inf, 'continuous_m': np.inf, 'where': None}
    if kind in ('cube', 'box'):
        lo = np.zeros(3) if kind == 'cube' else np.asarray(domain['lower'], float)
        hi = np.full(3, float(domain['side'])) if kind == 'cube' else np.asarray(domain['upper'], float)
        p0, v0 = states[:-1, :, :3], states[:-1, :, 3:]
        # each coordinate's parabola: extremes at t = 0, dt and at the vertex t* = -v/a when inside
        with np.errstate(divide='ignore', invalid='ignore'):
            ts = np.where(np.abs(a) > 0, -v0 / a, 0.0)
        ts = np.clip(np.nan_to_num(ts), 0.0, dt)
        vals = [p0, states[1:, :, :3], p0 + v0 * ts + 0.5 * a * ts ** 2]
        lo_margin = np.min([v - lo for v in vals], axis=0) - r[None, :, None]
        hi_margin = np.min([hi - v for v in vals], axis=0) - r[None, :, None]
        cont = np.minimum(lo_margin, hi_margin).min(axis=-1)              # (T, N)
        samp = np.minimum(states[:, :, :3] - lo, hi - states[:, :, :3]).min(axis=-1) - r[None, :]
    elif kind == 'sphere':
        c = np.asarray(domain.get('centre', domain.get('center', [0.0, 0.0, 0.0])), float)
        big_r = float(domain['radius'])
        cont = np.empty(a.shape[:2])
        for k in range(len(a)):
            for d in range(a.shape[1]):
                q0, q1, q2 = states[k, d, :3] - c, states[k, d, 3:], a[k, d]
                c3, c2, c1, c0 = 0.5 * q2 @ q2, 1.5 * q1 @ q2, q1 @ q1 + q0 @ q2, q0 @ q1
                cands = [0.0, dt]
                coeffs = np.array([c3, c2, c1, c0])
                nz = np.flatnonzero(np.abs(coeffs) > 1e-300)
                if nz.size:
                    cands += [float(x.real) for x in np.roots(coeffs[nz[0]:]) if abs(x.imag) < 1e-9 and 0 < x.real < dt]
                far = max(float(np.linalg.norm(q0 + q1 * t + 0.5 * q2 * t * t)) for t in cands)
                cont[k, d] = big_r - far - r[d]
        samp = big_r - np.linalg.norm(states[:, :, :3] - c, axis=-1) - r[None, :]
    else:
        raise ValueError(f'unknown domain type {kind!r}')
    out['sampled_m'] = float(samp.min())
    if cont.size:
        k, d = np.unravel_index(int(np.argmin(cont)), cont.shape)
        out['continuous_m'] = float(cont[k, d])
        out['where'] = {'step': int(k), 'drone': int(d)}
    return out
