"""Speed-dependent separation margins (the paper's Section 6): pairs closing fast plan farther apart.

The paper's conclusion proposes replacing "the fixed safety radius with an adaptive, speed-dependent
safety margin using barrier functions", so that "slower drones fly closer together, while faster
drones automatically maintain a greater distance to account for longer braking distances". Here it is
a margin option of the MPC's plans (``mpc.speed_margin``); the distance every pair is planned at in a
tick (:meth:`.mpc.JointMPC.tick_for`) is

    d_kl = r_k + r_l + m + b_kl,

m the fixed margin (``mpc.separation_margin_m``; ``auto``: the continuous-time margin of
:mod:`.segments`) and b_kl the speed term:

* ``none`` (default): b_kl = 0 -- today's plans, bit for bit;
* ``braking``: b_kl = c_kl^2 / (4 U), with the closing speed of the pair along its line of centres

      c_kl = max(0, -(p_k - p_l) . (v_k - v_l) / ||p_k - p_l||)   [m/s]

  (0 for a pair at rest relative to each other or moving apart). b_kl is the distance the pair
  closes when both drones brake along that line at the full U [m/s^2]: the relative speed falls at
  2 U, so it covers c^2 / (2 (2 U)) before it stops closing. A pair planned at d_kl therefore keeps,
  at every step of its plan, the room to stop its closing there before r_k + r_l + m -- the barrier
  h_kl = ||p_k - p_l|| - (r_k + r_l + m) - c_kl^2 / (4 U) >= 0 of the classic pairwise safety barrier
  certificates for double integrators (Wang, Ames and Egerstedt, IEEE T-RO 33(3), 2017: their
  D_s + (relative speed)^2 / (4 alpha_max) with alpha_max = U), evaluated at the tick's state and
  held over the plan.

A slow pair packs as close as the fixed margin allows (b = 0 at rest); a head-on pair at full speed
keeps up to (2 V)^2 / (4 U) = V^2 / U more. The fixed margin with the same braking room at every
speed is m + V^2 / U (:func:`fixed_equivalent_m`: 2.08 m more for V = 2.5 m/s, U = 3 m/s^2),
which is what a designer without the speed term must set: the paper's inflation of the safety radius
by the stopping distance V^2 / (2 U) per drone.

Feasibility: the barrier level. The distance is planned at every step of the horizon, so a pair
with less room than that after braking would make the problem infeasible. A pair whose distance
when both brake now, ``dist - b_kl``, is below d_kl is planned at that distance (never below the
distance the checks require) instead of today's ``dist``: the level h = dist - c^2 / (4 U) of the
barrier, which braking at the full rate along the line keeps constant (the relative speed falls
from c to c' while the distance falls by (c^2 - c'^2) / (4 U)), so the problem keeps the solution
that brakes and the pair comes to rest no closer than that level. In effect a pair closing at c
starts braking once it is within r_k + r_l + m + c^2 / (2 U) (the stopping distance of a drone
braking alone at U from the closing speed) and the plans never let its barrier level fall.

What it does not change: safety. Every applied plan is still checked against the true constraints
(r_k + r_l) in continuous time and certified by the safety filter (a verified stop); the speed term
decides which plans the MPC looks for, so it changes arrival, fallbacks and jams, never the guarantee.

Pair pruning (:meth:`.pairs.PairGeometry.kept`) must keep every pair that can come within its planning
distance: b_kl <= (||v_k|| + ||v_l||)^2 / (4 U) <= s_k + s_l with the stopping distance
s_k = ||v_k||^2 / (2 U) of each drone (:func:`stopping_distances_m`), an extra reach per drone.
"""

from __future__ import annotations

import numpy as np

__all__ = ['SPEED_MARGINS', 'closing_speeds_mps', 'speed_terms_m', 'stopping_distances_m', 'fixed_equivalent_m']

SPEED_MARGINS = ('none', 'braking')
"""Values of ``mpc.speed_margin`` (module docstring)."""


def closing_speeds_mps(states: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Closing speeds c_kl [m/s] of the pairs (i, j) at states (N, 6) [m, m/s]: the rate at which their
    distance falls, max(0, -(p_i - p_j) . (v_i - v_j) / ||p_i - p_j||); 0 for coincident drones.
    """
    x = np.asarray(states, float)
    rel_p = x[i, :3] - x[j, :3]
    rel_v = x[i, 3:6] - x[j, 3:6]
    dist = np.linalg.norm(rel_p, axis=1)
    rate = np.sum(rel_p * rel_v, axis=1) / np.where(dist > 0, dist, 1.0)
    return np.where(dist > 0, np.maximum(-rate, 0.0), 0.0)


def speed_terms_m(states: np.ndarray, i: np.ndarray, j: np.ndarray, u_max: float) -> np.ndarray:
    """b_kl = c_kl^2 / (4 U) [m] of the pairs (i, j) (module docstring): the distance a pair closing at c_kl
    covers while both drones brake along its line of centres at U = ``u_max`` [m/s^2].
    """
    c = closing_speeds_mps(states, i, j)
    return c * c / (4.0 * float(u_max))


def stopping_distances_m(states: np.ndarray, u_max: float) -> np.ndarray:
    """s_k = ||v_k||^2 / (2 U) [m] per drone: with b_kl <= s_k + s_l, the extra reach pair pruning allows for."""
    v = np.asarray(states, float)[:, 3:6]
    return np.sum(v * v, axis=1) / (2.0 * float(u_max))


def fixed_equivalent_m(v_max: float, u_max: float) -> float:
    """V^2 / U [m]: the largest speed term, a head-on pair at V each (closing at 2 V) -- the fixed margin that
    keeps the same braking room at every speed (module docstring).
    """
    return float(v_max) ** 2 / float(u_max)
