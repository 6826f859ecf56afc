"""The one definition of separation and of a safe plan, used by MPC, engine, nodes and analysis.

Separation (Section 3.2, Eq. (3)): ||p_k - p_l|| >= r_k + r_l for every pair k != l.
A plan is *safe* when its exact roll-out keeps every pair separated, every speed
||v|| <= v_max, every input ||u|| <= u_max and every safety ball inside the airspace, at
every predicted step. The MPC accepts a solution only after :func:`check_plan` passes on
it with the true nonconvex constraints, whatever the solver reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .domain import Domain
from .prediction import rollout

__all__ = ['SEPARATION_TOL_M', 'intersample_dip_bound_m', 'pairwise_distances', 'separation_margins', 'min_separation',
           'PlanCheck', 'check_plan', 'violations']

SEPARATION_TOL_M = 1e-6
"""Tolerance of every separation check [m]: a distance >= r_k + r_l - 1e-6 counts as separated."""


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


@dataclass(frozen=True)
class PlanCheck:
    """Result of checking a plan against the true constraints.

    Attributes
    ----------
    ok : bool
        Every constraint holds at every step (within the tolerances).
    min_separation_margin_m : float
        Smallest ||p_k - p_l|| - (r_k + r_l) over the predicted steps [m].
    max_speed_excess_mps, max_accel_excess_mps2, min_clearance_margin_m : float
        Largest ||v|| - v_max, largest ||u|| - u_max, smallest boundary clearance - r.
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

    Separation, speed and airspace are checked at h = 1..H, the input norm at h = 0..H-1;
    relative tolerance 1e-6 on the norms, ``tol`` [m] on distances. ``pairs`` (M, 2) restricts
    the separation check to those drone pairs (the same check on a subset, for callers that
    know the other pairs cannot fail: the braking QP of :mod:`.braking`); default every pair
    k < l. ``need`` replaces r_k + r_l per checked pair ((P,) in upper-triangle order, or (M,)
    with ``pairs``) where a pair may not be held to it (frozen drones, see
    :meth:`.mpc.JointMPC.solve`); it is never larger than r_k + r_l.
    """
    traj = rollout(states, inputs, dt)
    pos = traj[:, 1:, :3]                                     # (N, H, 3)
    r = np.asarray(radii, float)
    if pairs is not None:
        k, m = np.asarray(pairs, int).reshape(-1, 2).T
        d = r[k] + r[m] if need is None else np.minimum(need, r[k] + r[m])
        sep = (np.linalg.norm(pos[k] - pos[m], axis=-1) - d[:, None]).T      # (H, M)
    else:
        sep = separation_margins(np.swapaxes(pos, 0, 1), r)   # (H, pairs)
    if need is not None and sep.size and pairs is None:
        i, j = np.triu_indices(len(r), 1)
        sep = sep + (r[i] + r[j] - np.minimum(need, r[i] + r[j]))[None, :]
    min_sep = float(sep.min()) if sep.size else float('inf')
    speed = float(np.linalg.norm(traj[:, 1:, 3:], axis=-1).max() - v_max) if inputs.size else -v_max
    accel = float(np.linalg.norm(inputs, axis=-1).max() - u_max) if inputs.size else -u_max
    clear = float((domain.clearance(pos) - r[:, None]).min()) if inputs.size else float('inf')
    ok = (min_sep >= -tol and speed <= 1e-6 * v_max and accel <= 1e-6 * u_max and clear >= -tol
          and bool(np.all(np.isfinite(traj))))
    return PlanCheck(ok, min_sep, speed, accel, clear, traj)


def intersample_dip_bound_m(distance_m: float, v_max: float, u_max: float, dt: float) -> float:
    """How much closer than at the control steps two drones can come between them [m].

    Two double integrators with inputs held over a step of dt [s], speeds <= v_max [m/s]
    and inputs <= u_max [m/s^2]: the relative position over the step is a parabola whose
    chord has length L <= 2 v_max dt and from which it deviates by at most
    2 u_max dt^2 / 8. If both ends of the step are at least D = ``distance_m`` apart, the
    chord stays at least sqrt(D^2 - L^2 / 4) away, so the dip below D is at most

        D - sqrt(D^2 - (v_max dt)^2) + u_max dt^2 / 4.

    Keeping ``separation_margin_m`` >= this bound at the steps (with D = r_k + r_l plus the
    margin) keeps every pair separated in continuous time. Requires D > v_max dt.
    """
    half_chord = v_max * dt
    if not distance_m > half_chord:
        raise ValueError(f'distance_m: the bound needs distance_m > v_max dt = {half_chord:g} m, got {distance_m:g}')
    return float(distance_m - np.sqrt(distance_m ** 2 - half_chord ** 2) + 0.25 * u_max * dt * dt)
