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

Many drones (N above :data:`.pairs.CANDIDATE_MIN_DRONES`): the checks run on candidate pairs,
never on arrays of all N (N - 1) / 2 pairs times the steps. Over a plan from centres c_k
(the positions at its start), drone k stays within

    R_k = max_h max(||p_k(h) - c_k||, ||e_k(h) - c_k||) + max_h ||u_k(h)|| dt^2 / 8

of c_k in continuous time (:func:`plan_reach`): over step h its position is the parabola
p(h) + v(h) t + u(h) t^2 / 2, which differs from its chord, the segment from p(h) to its
end e(h) = p(h) + v(h) dt + u(h) dt^2 / 2 (= p(h + 1) for a roll-out), by u t (dt - t) / 2,
at most ||u|| dt^2 / 8; every point of the chord is within max(||p(h) - c||, ||e(h) - c||)
of c (the norm is convex). By the triangle inequality ||p_k(t) - p_l(t)|| >=
||c_k - c_l|| - R_k - R_l, so a pair with ||c_k - c_l|| > r_k + r_l + R_k + R_l + E stays
more than r_k + r_l + E apart at every time of the plan: it can neither violate (a required
distance is never above r_k + r_l) nor hold a margin of E or less. The candidates
(:func:`.pairs.candidate_pairs`: a KD-tree on the c_k with radius 2 max (r + R) + E, then
that exact rule per pair) are checked exactly as all pairs would be, with E the smallest
margin at the plan's start (its exact value from a KD-tree, :func:`min_separation`), or 0
when that is negative: the smallest margin over the plan is at most that one, so the pair
that holds it is a candidate too. Verdict, violations and minimum margin are those of the
all-pairs check; at most that many drones, all pairs are checked as before (bit-identical).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .domain import Domain
from .pairs import CANDIDATE_MIN_DRONES, CANDIDATE_SLACK_M, candidate_pairs, pair_positions
from .prediction import rollout
from .segments import chord_lower_bound, norm_extremes

__all__ = ['SEPARATION_TOL_M', 'pairwise_distances', 'separation_margins', 'min_separation', 'PlanCheck', 'check_plan',
           'violations', 'pair_margins_over_steps', 'StepMargins', 'step_margins', 'plan_reach', 'plan_pairs',
           'pairs_that_can_matter']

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
    """(minimum distance [m], minimum margin [m], closest pair) over all pairs of one configuration.

    The closest pair is the one of least margin ||p_k - p_l|| - (r_k + r_l), the first in
    ``triu_indices`` order among equal ones. With more than :data:`.pairs.CANDIDATE_MIN_DRONES`
    finite positions the same numbers come from the pairs a KD-tree finds: every drone's nearest
    neighbour gives a distance d* and a margin m* that some pair has, so the least distance is
    at most d* and the pair of least margin is at most m* + 2 max r apart; the pairs within
    max(d*, m* + 2 max r) are computed exactly as all pairs would be (the same values).
    """
    p = np.asarray(positions, float).reshape(-1, 3)
    if len(p) < 2:
        return float('inf'), float('inf'), None
    r = np.asarray(radii, float)
    if len(p) > CANDIDATE_MIN_DRONES and np.all(np.isfinite(p)):
        from scipy.spatial import cKDTree

        tree = cKDTree(p)
        dist, near = tree.query(p, k=2)
        d_near = dist[:, 1]                        # the nearest other drone (a coincident one may come first)
        other = np.where(near[:, 1] == np.arange(len(p)), near[:, 0], near[:, 1])
        reach = max(float(d_near.min()), float((d_near - r - r[other]).min()) + 2.0 * float(r.max()))
        found = tree.query_pairs((reach + CANDIDATE_SLACK_M) * (1.0 + 1e-12), output_type='ndarray')
        order = np.argsort(pair_positions(found[:, 0], found[:, 1], len(p)), kind='stable')
        i, j = found[order, 0], found[order, 1]
    else:
        i, j = np.triu_indices(len(p), 1)
    d = np.linalg.norm(p[i] - p[j], axis=1)
    m = d - (r[i] + r[j])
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


def plan_reach(traj: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """R (N,) [m]: how far each drone gets from its start ``traj[:, 0, :3]`` over the steps of ``inputs``
    (N, H, 3) [m/s^2] held for ``dt`` [s] from the samples ``traj`` (N, H+1, 6), in continuous time:
    the farthest sample or step end e(h) = p(h) + v(h) dt + u(h) dt^2 / 2 plus the largest chord
    deviation max ||u|| dt^2 / 8 (module docstring).
    """
    x, u = np.asarray(traj, float), np.asarray(inputs, float)
    c = x[:, :1, :3]
    far = np.linalg.norm(x[:, :, :3] - c, axis=-1).max(axis=1)
    if not u.shape[1]:
        return far
    ends = x[:, :-1, :3] + x[:, :-1, 3:] * dt + 0.5 * dt * dt * u
    far = np.maximum(far, np.linalg.norm(ends - c, axis=-1).max(axis=1))
    return far + 0.125 * dt * dt * np.linalg.norm(u, axis=-1).max(axis=1)


def plan_pairs(traj: np.ndarray, inputs: np.ndarray, radii: np.ndarray, dt: float,
               need: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j) to check of the plan ``inputs`` (N, H, 3) over its samples ``traj`` (N, H+1, 6):
    all pairs in ``triu_indices`` order for at most :data:`.pairs.CANDIDATE_MIN_DRONES` drones, else the
    candidates of the module docstring (every pair that can come within r_k + r_l, or hold the least
    margin against ``need``, (P,) in upper-triangle order; default r_k + r_l), in the same order.
    """
    r = np.asarray(radii, float)
    n = len(r)
    if n <= CANDIDATE_MIN_DRONES:
        return np.triu_indices(n, 1)
    start = np.asarray(traj, float)[:, 0, :3]
    _, least, pair = min_separation(start, r)
    if pair is not None and need is not None:
        k = pair_positions(pair[0], pair[1], n)
        least += r[pair[0]] + r[pair[1]] - min(float(need[k]), r[pair[0]] + r[pair[1]])
    extra = max(float(least), 0.0) if np.isfinite(least) else 0.0
    cand = candidate_pairs(start, r, plan_reach(traj, inputs, dt), extra)
    return cand[:, 0], cand[:, 1]


def pairs_that_can_matter(traj: np.ndarray, inputs: np.ndarray, i: np.ndarray, j: np.ndarray, need: np.ndarray,
                          dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (i, j, need) among the given ones that can come within ``need`` [m] over the plan ``inputs`` (N, H, 3)
    from its samples ``traj`` (N, H+1, 6), or hold the least margin: the candidate rule of the module docstring on a
    given list (pair (k, l) kept iff ||c_k - c_l|| - R_k - R_l - need_kl <= E, E the pairs' least margin at the start,
    or 0 when that is negative). A dropped pair stays more than max(E, 0) above its need at every time, so the
    verdict and the least margin over the given pairs are those of checking them all (bit-identical: the same
    numbers for the pairs kept).
    """
    start = traj[:, 0, :3]
    d0 = np.linalg.norm(start[i] - start[j], axis=1) - need
    least = max(float(d0.min()), 0.0)
    reach = plan_reach(traj, inputs, dt)
    keep = d0 - reach[i] - reach[j] <= least
    return i[keep], j[keep], need[keep]


@dataclass(frozen=True)
class PlanCheck:
    """Result of checking a plan against the true constraints.

    Attributes
    ----------
    ok : bool
        Every constraint holds at every time of the plan (within the tolerances).
    min_separation_margin_m : float
        Smallest ||p_k - p_l|| - (r_k + r_l) (or less the relaxed ``need``) over the plan, in
        continuous time [m]; with many drones the exact minimum over the candidate pairs
        (module docstring), which hold the all-pairs minimum, so it is that one; +inf for fewer
        than two drones (or pairs to check), NaN for a plan that is not finite.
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
    :meth:`.mpc.JointMPC.solve`); it is never larger than r_k + r_l. Without ``pairs``, more
    than :data:`.pairs.CANDIDATE_MIN_DRONES` drones are checked on their candidate pairs
    (:func:`plan_pairs`, module docstring): the same verdict and minimum; with ``pairs``, those of them that can
    matter by the same rule (:func:`pairs_that_can_matter`).
    """
    u = np.asarray(inputs, float)
    traj = rollout(states, u, dt)
    r = np.asarray(radii, float)
    finite = bool(np.all(np.isfinite(traj)))
    candidates = pairs is None and len(r) > CANDIDATE_MIN_DRONES
    if pairs is not None:
        i, j = np.asarray(pairs, int).reshape(-1, 2).T
    else:
        i, j = plan_pairs(traj, u, r, dt, need)
        if need is not None and candidates:
            need = np.asarray(need, float)[pair_positions(i, j, len(r))]
    d = r[i] + r[j] if need is None else np.minimum(need, r[i] + r[j])
    if pairs is not None and finite and len(i):
        i, j, d = pairs_that_can_matter(traj, u, i, j, d, dt)
    sep = pair_margins_over_steps(traj, u, i, j, d, dt)
    min_sep = float(sep.min()) if sep.size else float('inf')
    if candidates and not finite:                   # drones without a finite plan are in no candidate pair
        min_sep = float('nan')
    speed = float(np.linalg.norm(traj[:, 1:, 3:], axis=-1).max() - v_max) if u.size else -v_max
    accel = float(np.linalg.norm(u, axis=-1).max() - u_max) if u.size else -u_max
    clear = (float((domain.clearance_over_step(traj[:, :-1, :3], traj[:, :-1, 3:], u, dt) - r[:, None]).min())
             if u.size else float('inf'))
    ok = (min_sep >= -tol and speed <= 1e-6 * v_max and accel <= 1e-6 * u_max and clear >= -tol and finite)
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
    [m/s^2] the plant applied, held for ``dt`` [s] (the same computation as :func:`check_plan`, on the
    candidate pairs of :func:`plan_pairs` with many drones; the margin at the step's end then from
    :func:`min_separation`: the same numbers).
    """
    x0 = np.asarray(state, float)
    a = np.asarray(accel, float).reshape(-1, 1, 3)
    traj = np.stack([x0, np.asarray(next_state, float)], axis=1)
    r = np.asarray(radii, float)
    i, j = plan_pairs(traj, a, r, dt)
    need = r[i] + r[j]
    ct = pair_margins_over_steps(traj, a, i, j, need, dt)[:, 0]
    if len(r) > CANDIDATE_MIN_DRONES:
        end = np.array([min_separation(traj[:, 1, :3], r)[1]])
    else:
        end = np.linalg.norm(traj[i, 1, :3] - traj[j, 1, :3], axis=-1) - need
    clear_ct = domain.clearance_over_step(x0[:, :3], x0[:, 3:], a[:, 0], dt) - r
    clear_end = domain.clearance(traj[:, 1, :3]) - r
    bad = np.flatnonzero(ct < -tol)
    out = np.flatnonzero(clear_ct < -tol)
    inf = float('inf')
    return StepMargins(float(end.min()) if end.size else inf, float(ct.min()) if ct.size else inf,
                       float(clear_end.min()), float(clear_ct.min()),
                       [(int(i[b]), int(j[b]), float(-ct[b])) for b in bad], [(int(k), float(-clear_ct[k])) for k in out])
