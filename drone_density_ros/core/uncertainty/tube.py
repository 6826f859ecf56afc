"""The robust tube: how far a drone under bounded disturbance and noise can be from its nominal plan.

The robust controller (:mod:`.robust`) flies a *nominal* double integrator x_nom (no disturbance, exact
state) along certified plans, and commands every drone

    u = u_nom + c,   c = -k_p (p_hat - p_nom) - k_v (v_hat - v_nom)                      (1)

where (p_hat, v_hat) is the drone's estimated state at the tick. The deviation e = x - x_nom of the
true state then obeys, over one control period with tau in [0, dt] (input held, the disturbance w_k
constant over the period as the simulated gusts are; any bounded w gives the same bounds below, as
only ||w|| <= W enters):

    e_p(tau) = e_p + tau e_v + tau^2 / 2 (c + w),    e_v(tau) = e_v + tau (c + w),
    c = -K (e + eps),   K = [k_p, k_v],                                                    (2)

where eps = x_hat - x is the estimation error. Per axis (gains isotropic, so each axis of the 3-D
vectors obeys the same scalar recursion) e(tau) = M(tau) e_k + B(tau) (w_k - K eps_k) with
M(tau) = A(tau) - B(tau) K, A(tau) = [[1, tau], [0, 1]], B(tau) = [tau^2/2, tau]; the period map is
Phi = M(dt). Unrolled from the start (e_0 = -eps_0: the nominal starts at the first estimate),

    e_k = Phi^k e_0 + sum_{j=1..k} Phi^{j-1} B(dt) (w_{k-j} - K eps_{k-j}).                (3)

Every term is a 2x2 scalar coefficient times a 3-vector bounded in norm: ||w|| <= W and, for
information of age a <= A (latency, lost messages), an estimate propagated to the tick with the
commanded inputs has ||eps_p|| <= E_p + E_v A + W A^2 / 2 and ||eps_v|| <= E_v + W A (noise carried
over the age, plus the unknown disturbance over it). By the triangle inequality

    ||e_p(tau)|| <= sum over terms |coefficient(tau)| x bound,                             (4)

and this is attained in 1-D (every vector along one axis with the sign of its coefficient), so the
bound is the smallest that holds for every realisation of the declared bounds (for independent
channels; eps and w share the disturbance over the age, which the sum counts twice: sound, slightly
conservative). :func:`tube_bounds` evaluates (4) for every tick k and tau on a grid of ``GRID`` points
per period: z_p = sup of the position bound, plus the grid's slack z_v h / 2 (the bound's derivative in
tau is at most the velocity bound, since d/dtau of a position coefficient is the velocity
coefficient), z_v = sup of the velocity bound (affine in tau: the grid's end points are exact), and
c_max the bound of ||c|| by the same sums. The sums over j are cut at J where ||Phi^J||_2 < 1e-13, and
the tail is bounded by ||Phi^J|| / (1 - ||Phi^J||) times the sums so far (submultiplicativity) and added.

**The guarantee.** Plan the nominal swarm with radii r_i + z_p, speed limit v_max - z_v and input limit
u_max - c_max (:func:`.robust.nominal_scenario`), with every guarantee the package gives a plan
(continuous-time separation and airspace, certified stop, recursive feasibility: the nominal system is
exact). Then at every time ||p_i - p_nom,i|| <= z_p, so

    ||p_i - p_j|| >= ||p_nom,i - p_nom,j|| - 2 z_p >= (r_i + z_p) + (r_j + z_p) - 2 z_p = r_i + r_j,

the true ball of radius r_i is inside the nominal ball of radius r_i + z_p, hence inside the airspace,
||v_i|| <= v_max - z_v + z_v = v_max and ||u_i|| <= u_max - c_max + c_max = u_max: the declared limits
hold for the true drones in continuous time, for every disturbance and noise within the bounds.

**Where it ends.** Disturbances above W, noise above E_p / E_v, information older than A (more lost
messages in a row, a later command) void it; :class:`.robust.RobustController` reports an estimated
deviation larger than the bounds allow (``tube_exceeded``). The bound assumes the controller runs
every period: a drone left alone under wind drifts (its last certified plan is open loop).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ['Tube', 'tube_bounds', 'choose_gains', 'estimate_error_bounds', 'describe', 'GRID']

GRID = 41
"""Points per control period at which the position bound is evaluated (the slack is z_v dt / (2 (GRID - 1)))."""
SEARCH_GRID = 11
"""The same while :func:`choose_gains` searches (the chosen gains' tube is evaluated at :data:`GRID`)."""

_TAIL = 1e-13
_MAX_STEPS = 5000


@dataclass(frozen=True)
class Tube:
    """The deviation bounds of one set of gains and uncertainty bounds (see the module docstring).

    Attributes
    ----------
    k_p, k_v : float
        Feedback gains [1/s^2], [1/s].
    z_p, z_v : float
        Sup over all time of ||p - p_nom|| [m] and ||v - v_nom|| [m/s].
    c_max : float
        Sup of the correction's norm ||c|| [m/s^2].
    eps_p, eps_v : float
        Bounds of the estimate's error at a tick [m], [m/s] (noise carried over the oldest age, plus
        the disturbance over it).
    spectral_radius : float
        Of the period map Phi (< 1: the deviation stays bounded).
    """

    k_p: float
    k_v: float
    z_p: float
    z_v: float
    c_max: float
    eps_p: float
    eps_v: float
    spectral_radius: float

    def to_dict(self) -> dict:
        """The fields as plain floats (summary.json)."""
        return {k: float(v) for k, v in self.__dict__.items()}


def estimate_error_bounds(w_max: float, e_p: float, e_v: float, age_s: float) -> tuple[float, float]:
    """(eps_p [m], eps_v [m/s]): the error of an estimate propagated over ``age_s`` from a measurement with
    errors ``e_p``, ``e_v``, under disturbances ``w_max`` [m/s^2]: E_p + E_v A + W A^2 / 2 and E_v + W A.
    """
    return e_p + e_v * age_s + 0.5 * w_max * age_s * age_s, e_v + w_max * age_s


def _m(tau: np.ndarray, gains: np.ndarray) -> np.ndarray:
    """M(tau) = A(tau) - B(tau) K, shape (len(tau), 2, 2)."""
    m = np.zeros((len(tau), 2, 2))
    m[:, 0, 0] = 1.0 - gains[0] * tau * tau / 2.0
    m[:, 0, 1] = tau - gains[1] * tau * tau / 2.0
    m[:, 1, 0] = -gains[0] * tau
    m[:, 1, 1] = 1.0 - gains[1] * tau
    return m


def _apply(m_tau: np.ndarray, x: np.ndarray) -> np.ndarray:
    """M(tau) x for every tau and every row of ``x``: (len(tau), len(x), 2) (2 x 2 products written out)."""
    a, b, c, d = (m_tau[:, None, i, j] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
    return np.stack([a * x[None, :, 0] + b * x[None, :, 1], c * x[None, :, 0] + d * x[None, :, 1]], axis=-1)


@functools.lru_cache(maxsize=4096)
def tube_bounds(k_p: float, k_v: float, dt: float, w_max: float, e_p: float, e_v: float, age_s: float,
                grid: int = GRID) -> Tube | None:
    """The :class:`Tube` of gains (``k_p`` [1/s^2], ``k_v`` [1/s]) for a control period ``dt`` [s],
    disturbances up to ``w_max`` [m/s^2], odometry errors ``e_p`` [m] / ``e_v`` [m/s] and information up to
    ``age_s`` [s] old (module docstring, Eq. (3)-(4)), the position bound evaluated at ``grid`` points per
    period; None when the loop is not stable enough to bound (spectral radius of Phi above 0.99, or
    ||Phi^k|| still above 1e-13 after 5,000 periods).
    """
    gains = np.array([k_p, k_v], dtype=float)
    eps_p, eps_v = estimate_error_bounds(w_max, e_p, e_v, age_s)
    tau = np.linspace(0.0, dt, grid)
    m_tau = _m(tau, gains)
    phi = _m(np.array([dt]), gains)[0]
    rho = float(max(abs(np.linalg.eigvals(phi))))
    if not rho <= 0.99:
        return None
    powers = [np.eye(2)]                              # Phi^0 .. Phi^63, then doubling: Phi^J ... by batches
    for _ in range(63):
        powers.append(phi @ powers[-1])
    powers = np.array(powers)
    while np.abs(powers[-1]).sum() >= _TAIL:           # the entry-wise sum bounds the 2-norm
        if len(powers) > _MAX_STEPS:
            return None
        powers = np.concatenate([powers, (phi @ powers[-1]) @ powers])     # Phi^{n + i} = Phi^n Phi^i
    last = np.flatnonzero(np.abs(powers).sum(axis=(1, 2)) < _TAIL)[0]
    powers = powers[:last + 1]                         # (J+1, 2, 2): Phi^0 .. Phi^J, ||Phi^J|| < 1e-13
    b = np.array([dt * dt / 2.0, dt])
    # channels entering at each period: disturbance, position error, velocity error (coefficient, bound)
    channels = ((b, w_max), (-b * k_p, eps_p), (-b * k_v, eps_v))
    lag = np.zeros((len(tau), len(powers) - 1, 2))     # per tau, per lag j = 1..J, (position, velocity)
    lag_c = np.zeros(len(powers) - 1)
    for vec, bound in channels:
        x = powers[:-1] @ vec                          # Phi^{j-1} b, (J, 2)
        lag += np.abs(_apply(m_tau, x)) * bound        # M(tau) Phi^{j-1} b
        lag_c += np.abs(x @ gains) * bound
    cum = np.concatenate([np.zeros((len(tau), 1, 2)), np.cumsum(lag, axis=1)], axis=1)   # tick k = 0 .. J
    cum_c = np.concatenate([[0.0], np.cumsum(lag_c)])
    init_vec = np.array([eps_p, eps_v])
    init = sum(np.abs(_apply(m_tau, powers[:, :, c])) * init_vec[c] for c in (0, 1))   # |M(tau) Phi^k| (eps_p, eps_v)
    init_c = np.abs(powers.transpose(0, 2, 1) @ gains) @ init_vec                    # |K Phi^k| (eps_p, eps_v)
    # the current period's own disturbance and estimation error
    cur = np.stack([tau * tau / 2.0, tau], axis=1) * (w_max + k_p * eps_p + k_v * eps_v)   # (tau, 2)
    total = cur[:, None, :] + cum + init                # (tau, k, 2)
    # beyond J: the remaining lags and the initial error, bounded by ||Phi^J|| (submultiplicativity)
    phi_j = float(np.abs(powers[-1]).sum())
    sum_norms = float(np.abs(powers[:-1]).sum(axis=(1, 2)).sum())
    size = sum(float(np.linalg.norm(v)) * bd for v, bd in channels)
    geometric = phi_j / (1.0 - phi_j) * sum_norms * size + phi_j * float(np.linalg.norm(init_vec))
    scale = max(float(np.abs(m_tau).sum(axis=(1, 2)).max()), 1.0)
    z_v = float(total[:, :, 1].max()) + scale * geometric
    z_p = float(total[:, :, 0].max()) + scale * geometric + z_v * (dt / (grid - 1)) / 2.0
    c_max = float((cum_c + init_c).max()) + k_p * eps_p + k_v * eps_v + float(np.abs(gains).sum()) * geometric
    return Tube(k_p=float(k_p), k_v=float(k_v), z_p=z_p, z_v=z_v, c_max=c_max, eps_p=eps_p, eps_v=eps_v,
                spectral_radius=rho)


@functools.lru_cache(maxsize=256)
def choose_gains(dt: float, w_max: float, e_p: float, e_v: float, age_s: float, c_limit: float,
                 z_v_limit: float) -> Tube | None:
    """The gains with the smallest position tube z_p among those whose correction stays within ``c_limit``
    [m/s^2] and velocity tube within ``z_v_limit`` [m/s]: an 18 x 15 logarithmic grid (k_p in [0.25, 400]
    1/s^2, k_v in [0.25, 40] 1/s), then a pattern search around the best point (steps of 10 %, 5 %,
    2.5 %). None when no gains of the grid qualify (the bounds are too large for the limits).
    """
    def feasible(kp, kv, grid=SEARCH_GRID):
        t = tube_bounds(float(kp), float(kv), dt, w_max, e_p, e_v, age_s, grid)
        return t if t is not None and t.c_max <= c_limit and t.z_v <= z_v_limit else None

    best = None
    for kp in np.geomspace(0.25, 400.0, 18):
        for kv in np.geomspace(0.25, 40.0, 15):
            t = feasible(kp, kv)
            if t is not None and (best is None or t.z_p < best.z_p):
                best = t
    if best is None:
        return None
    for step in (1.1, 1.05, 1.025):
        improved = True
        while improved:
            improved = False
            for fp, fv in ((step, 1), (1 / step, 1), (1, step), (1, 1 / step), (step, step), (1 / step, 1 / step)):
                t = feasible(best.k_p * fp, best.k_v * fv)
                if t is not None and t.z_p < best.z_p - 1e-12:
                    best, improved = t, True
    return feasible(best.k_p, best.k_v, GRID)


def describe(tube: Tube) -> str:
    """One line: the gains and the bounds."""
    return (f'k_p {tube.k_p:.3g} 1/s^2, k_v {tube.k_v:.3g} 1/s: deviation <= {tube.z_p:.4f} m and '
            f'{tube.z_v:.4f} m/s, correction <= {tube.c_max:.3f} m/s^2 (estimate error <= {tube.eps_p:.4f} m, '
            f'{tube.eps_v:.4f} m/s)')

