"""The paper's drone model: a 3-D double integrator with bounded speed and acceleration.

Section 3.1: state x = (p, v) in R^6 (position [m], velocity [m/s], world frame), input
u = acceleration [m/s^2], x_{k+1} = A x_k + B u_k with

    A = [[I, dt I], [0, I]],   B = [[dt^2/2 I], [dt I]],

which is the exact discretisation of p'' = u under a zero-order hold (constant acceleration
over each step of dt = 0.1 s). Limits are Euclidean 2-norms: ||u|| <= u_max, ||v|| <= v_max
(Section 3.2, Eq. (4)-(5)), not per-axis bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['DEFAULT_DT', 'transition_matrices', 'step', 'DoubleIntegrator', 'clamp_norm']

DEFAULT_DT = 0.1
"""Control and simulation period of the paper [s]."""


def transition_matrices(dt: float = DEFAULT_DT) -> tuple[np.ndarray, np.ndarray]:
    """A (6x6) and B (6x3) of the double integrator for a step of ``dt`` [s] (Section 3.1)."""
    if not dt > 0:
        raise ValueError(f'dt: must be positive, got {dt}')
    eye = np.eye(3)
    a = np.block([[eye, dt * eye], [np.zeros((3, 3)), eye]])
    b = np.vstack([0.5 * dt * dt * eye, dt * eye])
    return a, b


def step(state: np.ndarray, accel: np.ndarray, dt: float = DEFAULT_DT) -> np.ndarray:
    """One exact step x+ = A x + B u for any number of drones.

    Parameters
    ----------
    state : array (..., 6)
        Positions [m] and velocities [m/s], world frame.
    accel : array (..., 3)
        Accelerations [m/s^2], held constant for ``dt``.
    dt : float
        Step [s].
    """
    x = np.asarray(state, dtype=float)
    u = np.asarray(accel, dtype=float)
    p, v = x[..., :3], x[..., 3:]
    out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (6,)))
    out[..., :3] = p + dt * v + 0.5 * dt * dt * u
    out[..., 3:] = v + dt * u
    return out


def clamp_norm(vectors: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Scale each row down to 2-norm <= ``limit``; returns (clamped, which rows were clamped)."""
    w = np.asarray(vectors, dtype=float)
    norms = np.linalg.norm(w, axis=-1, keepdims=True)
    over = norms[..., 0] > limit
    scale = np.where(norms > limit, limit / np.maximum(norms, 1e-300), 1.0)
    return w * scale, over


@dataclass(frozen=True)
class DoubleIntegrator:
    """Plant with the physical limits the paper imposes (Section 3.2).

    Attributes
    ----------
    v_max : float
        Speed limit, 2-norm of the velocity [m/s].
    u_max : float
        Acceleration limit, 2-norm of the input [m/s^2].
    dt : float
        Step [s].
    """

    v_max: float
    u_max: float
    dt: float = DEFAULT_DT

    def __post_init__(self):
        for name in ('v_max', 'u_max', 'dt'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'{name}: must be a positive finite number, got {value}')

    @property
    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) for this plant's ``dt``."""
        return transition_matrices(self.dt)

    @property
    def stopping_time(self) -> float:
        """Time to brake from v_max to rest at full deceleration, v_max / u_max [s]."""
        return self.v_max / self.u_max

    @property
    def stopping_distance(self) -> float:
        """Single-drone braking distance from v_max, v_max^2 / (2 u_max) [m] (Section 5.2)."""
        return self.v_max ** 2 / (2.0 * self.u_max)

    def step(self, state: np.ndarray, accel: np.ndarray, tol: float = 1e-9):
        """Advance by one step, enforcing the limits physically.

        The input is clamped to ||u|| <= u_max before integration, and the resulting
        velocity to ||v|| <= v_max (the position keeps the integrated value). Returns
        ``(next_state, accel_clamped, speed_clamped)``; the flags say which drones were
        clamped (beyond ``tol``), so callers can count limit violations by the controller.
        """
        nxt, _, u_over, v_over = self.step_in_wind(state, accel, None, tol)
        return nxt, u_over, v_over

    def step_in_wind(self, state: np.ndarray, accel: np.ndarray, disturbance: np.ndarray | None, tol: float = 1e-9):
        """:meth:`step` with an acceleration ``disturbance`` [m/s^2] added to the clamped input (the wind is not
        clamped: it is not the actuators'; None: none). Returns ``(next_state, commanded, accel_clamped,
        speed_clamped)``, ``commanded`` the input as the actuators applied it (clamped).
        """
        u, u_over = clamp_norm(accel, self.u_max * (1.0 + tol))
        nxt = step(state, u if disturbance is None else u + disturbance, self.dt)
        v, v_over = clamp_norm(nxt[..., 3:], self.v_max * (1.0 + tol))
        nxt[..., 3:] = v
        return nxt, u, u_over, v_over

    def within_limits(self, state: np.ndarray, accel: np.ndarray | None = None, tol: float = 1e-6) -> bool:
        """Whether every ||v|| <= v_max and (if given) every ||u|| <= u_max, up to ``tol``."""
        x = np.asarray(state, dtype=float)
        ok = bool(np.all(np.linalg.norm(x[..., 3:], axis=-1) <= self.v_max + tol))
        if accel is not None:
            ok &= bool(np.all(np.linalg.norm(np.asarray(accel, float), axis=-1) <= self.u_max + tol))
        return ok
