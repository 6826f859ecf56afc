"""The one definition of separation and of a safe plan, in continuous time, used by MPC, engine, nodes and analysis.

Separation (Section 3.2, Eq. (3)): ||p_k - p_l|| >= r_k + r_l for every pair k != l. The paper
imposes it at the control steps t = k dt; here it holds at every time: with the inputs held
over each step, positions between the steps are parabolas (:mod:`.segments`), and every check
takes the exact minimum over each step.

A plan is *safe* when its exact roll-out, in continuous time, keeps every pair separated and
every safety ball inside the airspace, every speed ||v|| <= v_max (the speed is affine in t
over a step, so its norm is convex and largest at a step's ends: the samples suffice) and every
input ||u|| <= u_max. The MPC accepts a solution only after :func:`check_plan` passes on it
with the true nonconvex constraints, whatever the solver reported; the closed loop's minima
and violations come from :func:`step_margins` over each applied step.

Cost: a pair is first bounded below by its chord (:func:`.segments.chord_lower_bound`, a few
vector operations for all pairs and steps); the exact minimum (:func:`.segments.norm_extremes`)
is computed only where that bound does not already clear the constraint, and where it could
hold the smallest margin (within the bound's slack of ||a_k - a_l|| dt^2 / 4 of the least
bound), so the reported minimum is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .domain import Domain
from .prediction import rollout
from .segments import chord_lower_bound, norm_extremes

__all__ = ['SEPARATION_TOL_M', 'pairwise_distances', 'separation_margins', 'min_separation', 'PlanCheck', 'check_plan',
           'violations', 'pair_margins_over_steps', 'StepMargins', 'step_margins']

SEPARATION_TOL_M = 1e-9
"""Tolerance of every separation and airspace check [m]: a distance >= r_k + r_l - 1e-9 counts as separated
(float64 positions of tens of metres resolve about 1e-14 m; the solvers keep 1e-5 m on the safe side)."""


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """Matrix of centre distances ||p_k - p_l|| [m], shape (..., N, N)."""
    p = np.asarray(positions, float)
    return np.linalg.norm(p[..., :, None, :] - p[..., None, :, :], axis=-1)


def separation_margins(positions: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """||p_k - p_l|| - (r_k + r_l) [m] for every pair (upper triangle), shape (..., N(N-1)/2)."""
    p = np.asarray(positions, float)
    n = p.shape[-2]
    i, j = np.triu_indices(n, 1)
    r = np.asarray(radii, float)
    return np.linalg.norm(p[..., i, :] - p[..., j, :], axis=-1) - (r[i] + r[j])


def min_separation(positions: np.ndarray, radii: np.ndarray) -> tuple[float, float, tuple[int, int] | None]:
    """(minimum distance [m], minimum margin [m], closest pair) over all pairs of one configuration."""
    p = np.asarray(positions, float).reshape(-1, 3)
    if len(p) < 2:
        return float('inf'), float('inf'), None
    i, j = np.triu_indices(len(p), 1)
    d = np.linalg.norm(p[i] - p[j], axis=1)
    m = d - (np.asarray(radii, float)[i] + np.asarray(radii, float)[j])
    k = int(np.argmin(m))
    return float(d.min()), float(m[k]), (int(i[k]), int(j[k]))


def violations(positions: np.ndarray, radii: np.ndarray, tol: float = SEPARATION_TOL_M) -> list[tuple[int, int, float]]:
    """Pairs (k, l, depth [m]) with ||p_k - p_l|| < r_k + r_l - tol."""
    p = np.asarray(positions, float).reshape(-1, 3)
    i, j = np.triu_indices(len(p), 1)
    m = np.linalg.norm(p[i] - p[j], axis=1) - (np.asarray(radii)[i] + np.asarray(radii)[j])
    bad = np.flatnonzero(m < -tol)
    return [(int(i[b]), int(j[b]), float(-m[b])) for b in bad]


def pair_margins_over_steps(traj: np.ndarray, inputs: np.ndarray, i: np.ndarray, j: np.ndarray, need: np.ndarray,
                            dt: float) -> np.ndarray:
    """Min over each step of ||p_i(t) - p_j(t)|| - need [m], shape (P, H), in continuous time.

    ``traj`` (N, H+1, 6) is the roll-out of ``inputs`` (N, H, 3) [m/s^2] held over steps of
    ``dt`` [s]; ``i``, ``j``, ``need`` (P,) the pairs and their required distances [m]. Exact
    wherever the chord bound is negative or could hold the least margin (module docstring);
    elsewhere that bound, which is already larger.
    """
    if not len(i) or not inputs.shape[1]:
        return np.zeros((len(i), inputs.shape[1]))
    q0 = traj[i, :-1, :3] - traj[j, :-1, :3]
    q2 = inputs[i] - inputs[j]
    margin = chord_lower_bound(q0, traj[i, 1:, :3] - traj[j, 1:, :3], q2, dt) - need[:, None]
    slack = 0.25 * dt * dt * float(np.sqrt(np.max(np.sum(q2 * q2, axis=-1))))
    exact = (margin < 0.0) | (margin <= margin.min() + slack + 1e-12)
    if exact.any():
        low, _ = norm_extremes(q0[exact], traj[i, :-1, 3:][exact] - traj[j, :-1, 3:][exact], q2[exact], dt)
        margin[exact] = low - np.broadcast_to(need[:, None], margin.shape)[exact]
    return margin


@dataclass(frozen=True)
class PlanCheck:
    """Result of checking a plan against the true constraints.

    Attributes
    ----------
    ok : bool
        Every constraint holds at every time of the plan (within the tolerances).
    min_separation_margin_m : float
        Smallest ||p_k - p_l|| - (r_k + r_l) over the plan, in continuous time [m].
    max_speed_excess_mps, max_accel_excess_mps2, min_clearance_margin_m : float
        Largest ||v|| - v_max, largest ||u|| - u_max, smallest boundary clearance - r (continuous time).
    trajectory : array (N, H+1, 6)
        The exact roll-out that was checked.
    """

    ok: bool
    min_separation_margin_m: float
    max_speed_excess_mps: float
    max_accel_excess_mps2: float
    min_clearance_margin_m: float
    trajectory: np.ndarray


def check_plan(states: np.ndarray, inputs: np.ndarray, radii: np.ndarray, domain: Domain, v_max: float,
               u_max: float, dt: float, tol: float = SEPARATION_TOL_M, need: np.ndarray | None = None,
               pairs: np.ndarray | None = None) -> PlanCheck:
    """Roll ``inputs`` (N, H, 3) [m/s^2] out exactly from ``states`` (N, 6) [m, m/s] and check every constraint.

    Separation and the airspace in continuous time over every step (module docstring), speed
    at h = 1..H (its norm is convex over a step), the input norm at h = 0..H-1; relative
    tolerance 1e-6 on the norms, ``tol`` [m] on distances. ``pairs`` (M, 2) restricts the
    separation check to those drone pairs (the same check on a subset, for callers that know
    the other pairs cannot fail: the braking QP of :mod:`.braking`); default every pair k < l.
    ``need`` replaces r_k + r_l per checked pair ((P,) in upper-triangle order, or (M,) with
    ``pairs``) where a pair may not be held to it (frozen drones, see
    :meth:`.mpc.JointMPC.solve`); it is never larger than r_k + r_l.
    """
    u = np.asarray(inputs, float)
    traj = rollout(states, u, dt)
    r = np.asarray(radii, float)
    if pairs is not None:
        i, j = np.asarray(pairs, int).reshape(-1, 2).T
    else:
        i, j = np.triu_indices(len(r), 1)
    d = r[i] + r[j] if need is None else np.minimum(need, r[i] + r[j])
    sep = pair_margins_over_steps(traj, u, i, j, d, dt)
    min_sep = float(sep.min()) if sep.size else float('inf')
    speed = float(np.linalg.norm(traj[:, 1:, 3:], axis=-1).max() - v_max) if u.size else -v_max
    accel = float(np.linalg.norm(u, axis=-1).max() - u_max) if u.size else -u_max
    clear = (float((domain.clearance_over_step(traj[:, :-1, :3], traj[:, :-1, 3:], u, dt) - r[:, None]).min())
             if u.size else float('inf'))
    ok = (min_sep >= -tol and speed <= 1e-6 * v_max and accel <= 1e-6 * u_max and clear >= -tol
          and bool(np.all(np.isfinite(traj))))
    return PlanCheck(ok, min_sep, speed, accel, clear, traj)


@dataclass(frozen=True)
class StepMargins:
    """Separation and airspace over one applied step of the closed loop, sampled and in continuous time.

    Attributes
    ----------
    separation_m, separation_ct_m : float
        Smallest ||p_k - p_l|| - (r_k + r_l) [m] at the step's end, and over the whole step.
    clearance_m, clearance_ct_m : float
        Smallest boundary clearance - r_k [m] at the step's end, and over the whole step.
    pair_violations : list of (k, l, depth_m)
        Pairs closer than r_k + r_l - tol at some time of the step, with the deepest overlap.
    airspace_violations : list of (k, depth_m)
        Drones whose safety ball leaves the airspace by more than tol during the step.
    """

    separation_m: float
    separation_ct_m: float
    clearance_m: float
    clearance_ct_m: float
    pair_violations: list
    airspace_violations: list


def step_margins(state: np.ndarray, accel: np.ndarray, next_state: np.ndarray, radii: np.ndarray, domain: Domain,
                 dt: float, tol: float = SEPARATION_TOL_M) -> StepMargins:
    """:class:`StepMargins` of the step from ``state`` (N, 6) to ``next_state`` under the input ``accel`` (N, 3)
    [m/s^2] the plant applied, held for ``dt`` [s] (the same computation as :func:`check_plan`).
    """
    x0 = np.asarray(state, float)
    a = np.asarray(accel, float).reshape(-1, 1, 3)
    traj = np.stack([x0, np.asarray(next_state, float)], axis=1)
    r = np.asarray(radii, float)
    i, j = np.triu_indices(len(r), 1)
    need = r[i] + r[j]
    ct = pair_margins_over_steps(traj, a, i, j, need, dt)[:, 0]
    end = np.linalg.norm(traj[i, 1, :3] - traj[j, 1, :3], axis=-1) - need
    clear_ct = domain.clearance_over_step(x0[:, :3], x0[:, 3:], a[:, 0], dt) - r
    clear_end = domain.clearance(traj[:, 1, :3]) - r
    bad = np.flatnonzero(ct < -tol)
    out = np.flatnonzero(clear_ct < -tol)
    inf = float('inf')
    return StepMargins(float(end.min()) if end.size else inf, float(ct.min()) if ct.size else inf,
                       float(clear_end.min()), float(clear_ct.min()),
                       [(int(i[b]), int(j[b]), float(-ct[b])) for b in bad], [(int(k), float(-clear_ct[k])) for k in out])
