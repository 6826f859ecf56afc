"""Bounded airspaces Omega: axis-aligned boxes (the paper's cubes) and spheres.

All lengths in metres, all positions in the ENU ``world`` frame. The paper requires every
safety ball to lie inside the airspace, B_r(p) subset Omega (Section 3.2, airspace
constraint), so the *admissible centres* for radius r form the shrunk domain
``Omega ⊖ B_r``: for a box, the box shrunk by r on every side; for a sphere, the
concentric sphere of radius R - r.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ['Domain', 'Box', 'Sphere', 'cube', 'domain_from_dict']


class Domain:
    """An airspace Omega subset R^3 (abstract base of :class:`Box` and :class:`Sphere`)."""

    kind: str = 'domain'

    @property
    def volume(self) -> float:
        """Lebesgue volume |Omega| [m^3]."""
        raise NotImplementedError

    @property
    def surface_area(self) -> float:
        """Boundary area A(dOmega) [m^2]."""
        raise NotImplementedError

    @property
    def center(self) -> np.ndarray:
        """Centre of the domain [m; world frame], the point of reflection for antipodal goals."""
        raise NotImplementedError

    @property
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner of the smallest axis-aligned box containing Omega [m]."""
        raise NotImplementedError

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each centre to the boundary, positive inside, negative outside [m].

        A ball B_r(p) lies inside Omega exactly when ``clearance(p) >= r``.
        """
        raise NotImplementedError

    def contains_ball(self, points: np.ndarray, radius: float | np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether B_radius(p) subset Omega for each row p of ``points`` (shape (..., 3))."""
        return self.clearance(points) >= np.asarray(radius, dtype=float) - tol

    def clearance_over_step(self, p0: np.ndarray, v0: np.ndarray, accel: np.ndarray, duration: float) -> np.ndarray:
        """The smallest clearance [m] of p(t) = p0 + v0 t + accel t^2 / 2 over t in [0, ``duration``] [s],
        exactly (continuous time between control steps; :mod:`.segments`), for (..., 3) arrays.
        """
        raise NotImplementedError

    def project_inside(self, points: np.ndarray, clearance: float | np.ndarray) -> np.ndarray:
        """The nearest points [m] of (N, 3) ``points`` with at least ``clearance`` [m] (a number, or one per
        point) from the boundary; points already there unchanged.
        """
        raise NotImplementedError

    def admissible_centres(self, radius: float) -> Domain:
        """The region Omega ⊖ B_r of centres whose ball of radius ``radius`` [m] fits inside.

        Raises ``ValueError`` when no centre is admissible (the ball is larger than Omega).
        """
        raise NotImplementedError

    def sample_uniform(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``count`` points drawn uniformly from Omega [m], shape (count, 3)."""
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The YAML form of this domain (see :func:`domain_from_dict`)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Box(Domain):
    """Axis-aligned box [lower, upper] subset R^3; the paper's cube [0, L]^3 is ``cube(L)``.

    Attributes
    ----------
    lower, upper : tuple of 3 floats
        Corners [m; world frame], ``lower < upper`` component-wise.
    """

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    kind = 'box'

    def __post_init__(self):
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError('domain: box corners must be three finite numbers each')
        if np.any(hi <= lo):
            raise ValueError(f'domain: box upper {tuple(hi)} must exceed lower {tuple(lo)} on every axis')
        object.__setattr__(self, 'lower', tuple(float(v) for v in lo))
        object.__setattr__(self, 'upper', tuple(float(v) for v in hi))

    @property
    def lo(self) -> np.ndarray:
        """Lower corner as an array [m]."""
        return np.array(self.lower)

    @property
    def hi(self) -> np.ndarray:
        """Upper corner as an array [m]."""
        return np.array(self.upper)

    @property
    def sides(self) -> np.ndarray:
        """Edge lengths [m]."""
        return self.hi - self.lo

    @property
    def is_cube(self) -> bool:
        """Whether all three edges are equal."""
        s = self.sides
        return bool(np.allclose(s, s[0]))

    @property
    def volume(self) -> float:
        """|Omega| = product of the edges [m^3]."""
        return float(np.prod(self.sides))

    @property
    def surface_area(self) -> float:
        """2 (ab + bc + ca) [m^2]."""
        a, b, c = self.sides
        return float(2.0 * (a * b + b * c + c * a))

    @property
    def center(self) -> np.ndarray:
        """Midpoint of the box [m]."""
        return 0.5 * (self.lo + self.hi)

    @property
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The box itself."""
        return self.lo, self.hi

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the nearest face (positive inside) [m].

        Inside a box the distance to the boundary is the smallest distance to a face; this
        is exactly the largest r with B_r(p) inside (the airspace constraint r <= p <= L - r).
        """
        p = np.asarray(points, dtype=float)
        return np.minimum(p - self.lo, self.hi - p).min(axis=-1)

    def clearance_over_step(self, p0: np.ndarray, v0: np.ndarray, accel: np.ndarray, duration: float) -> np.ndarray:
        """Exact smallest clearance over a step (see :meth:`Domain.clearance_over_step`): each coordinate is a
        parabola, whose extremes over [0, T] are at t = 0, t = T or its vertex t = -v0 / a.
        """
        p0, v0, a = (np.asarray(x, float) for x in (p0, v0, accel))
        with np.errstate(divide='ignore', invalid='ignore'):
            tv = np.where(a != 0.0, -v0 / np.where(a != 0.0, a, 1.0), 0.0)
        tv = np.clip(tv, 0.0, duration)
        ends = (p0, p0 + v0 * duration + 0.5 * a * duration * duration, p0 + v0 * tv + 0.5 * a * tv * tv)
        return np.min([np.minimum(q - self.lo, self.hi - q).min(axis=-1) for q in ends], axis=0)

    def project_inside(self, points: np.ndarray, clearance: float) -> np.ndarray:
        """Clip each coordinate into [lower + clearance, upper - clearance]."""
        c = np.asarray(clearance, float)[..., None]
        return np.clip(np.asarray(points, float), self.lo + c, self.hi - c)

    def admissible_centres(self, radius: float) -> Box:
        """The box shrunk by ``radius`` on every side: r <= p - lower <= L - r per axis."""
        if np.any(self.sides <= 2.0 * radius):
            raise ValueError(f'domain: a ball of radius {radius} m does not fit in a box with sides {tuple(self.sides)} m')
        return Box(tuple(self.lo + radius), tuple(self.hi - radius))

    def sample_uniform(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform samples in the box [m]."""
        return self.lo + rng.random((count, 3)) * self.sides

    def to_dict(self) -> dict[str, Any]:
        """``{type: cube, side, origin}`` for cubes anchored at a corner, else ``{type: box, ...}``."""
        if self.is_cube:
            return {'type': 'cube', 'side': float(self.sides[0]), 'origin': list(self.lower)}
        return {'type': 'box', 'lower': list(self.lower), 'upper': list(self.upper)}


@dataclass(frozen=True)
class Sphere(Domain):
    """Ball {p : ||p - centre|| <= radius} (the paper's spherical domain of radius 3.1 m).

    Attributes
    ----------
    centre : tuple of 3 floats
        Centre [m; world frame].
    radius : float
        Radius R > 0 [m].
    """

    centre: tuple[float, float, float]
    radius: float
    kind = 'sphere'

    def __post_init__(self):
        c = np.asarray(self.centre, float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError('domain: sphere centre must be three finite numbers')
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f'domain: sphere radius must be a positive number, got {self.radius}')
        object.__setattr__(self, 'centre', tuple(float(v) for v in c))
        object.__setattr__(self, 'radius', float(self.radius))

    @property
    def volume(self) -> float:
        """4/3 pi R^3 [m^3]."""
        return 4.0 / 3.0 * math.pi * self.radius ** 3

    @property
    def surface_area(self) -> float:
        """4 pi R^2 [m^2]."""
        return 4.0 * math.pi * self.radius ** 2

    @property
    def center(self) -> np.ndarray:
        """The sphere's centre [m]."""
        return np.array(self.centre)

    @property
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre -/+ R on every axis [m]."""
        return self.center - self.radius, self.center + self.radius

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """R - ||p - c|| [m]: B_r(p) inside exactly when ||p - c|| <= R - r."""
        p = np.asarray(points, dtype=float)
        return self.radius - np.linalg.norm(p - self.center, axis=-1)

    def clearance_over_step(self, p0: np.ndarray, v0: np.ndarray, accel: np.ndarray, duration: float) -> np.ndarray:
        """Exact smallest clearance over a step (see :meth:`Domain.clearance_over_step`): R less the largest
        distance from the centre, :func:`.segments.norm_extremes`.
        """
        from .segments import norm_extremes

        p0 = np.asarray(p0, float)
        _, far = norm_extremes(p0 - self.center, v0, accel, duration)
        return self.radius - far.reshape(p0.shape[:-1])

    def project_inside(self, points: np.ndarray, clearance: float) -> np.ndarray:
        """Pull points radially to at most R - clearance from the centre."""
        p = np.asarray(points, float)
        d = p - self.center
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        reach = self.radius - np.asarray(clearance, float)[..., None]
        return np.where(norm > reach, self.center + d * (reach / np.maximum(norm, 1e-300)), p)

    def admissible_centres(self, radius: float) -> Sphere:
        """The concentric sphere of radius R - r."""
        if self.radius <= radius:
            raise ValueError(f'domain: a ball of radius {radius} m does not fit in a sphere of radius {self.radius} m')
        return Sphere(self.centre, self.radius - radius)

    def sample_uniform(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """Uniform samples in the ball (direction uniform, radius ~ R u^(1/3)) [m]."""
        d = rng.normal(size=(count, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rad = self.radius * rng.random(count) ** (1.0 / 3.0)
        return self.center + d * rad[:, None]

    def to_dict(self) -> dict[str, Any]:
        """``{type: sphere, centre, radius}``."""
        return {'type': 'sphere', 'centre': list(self.centre), 'radius': self.radius}


def cube(side: float, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Box:
    """The cube [0, side]^3 shifted to ``origin`` [m] (Section 5: [0,5]^3, [0,8]^3, [0,9]^3)."""
    o = np.asarray(origin, dtype=float)
    return Box(tuple(o), tuple(o + float(side)))


def domain_from_dict(spec: Any, field: str = 'domain') -> Domain:
    """Build a domain from its YAML form; errors name ``field`` and the problem.

    Forms: ``{type: cube, side: L[, origin: [x, y, z]]}``, ``{type: box, lower: [...],
    upper: [...]}``, ``{type: sphere, radius: R[, centre: [x, y, z]]}`` (``center`` accepted).
    """
    from .config_checks import ConfigError, expect_mapping, expect_number, expect_vector, reject_unknown, shown

    spec = expect_mapping(spec, field)
    kind = spec.get('type')
    if kind == 'cube':
        reject_unknown(spec, {'type', 'side', 'origin'}, field)
        side = expect_number(spec.get('side'), f'{field}.side', positive=True)
        origin = expect_vector(spec.get('origin', [0.0, 0.0, 0.0]), f'{field}.origin')
        return cube(side, tuple(origin))
    if kind == 'box':
        reject_unknown(spec, {'type', 'lower', 'upper'}, field)
        lower = expect_vector(spec.get('lower'), f'{field}.lower')
        upper = expect_vector(spec.get('upper'), f'{field}.upper')
        if np.any(upper <= lower):
            raise ConfigError(field, f'upper {upper.tolist()} must exceed lower {lower.tolist()} on every axis')
        return Box(tuple(lower), tuple(upper))
    if kind == 'sphere':
        reject_unknown(spec, {'type', 'radius', 'centre', 'center'}, field)
        radius = expect_number(spec.get('radius'), f'{field}.radius', positive=True)
        centre = expect_vector(spec.get('centre', spec.get('center', [0.0, 0.0, 0.0])), f'{field}.centre')
        return Sphere(tuple(centre), radius)
    raise ConfigError(f'{field}.type', f"must be one of 'cube', 'box', 'sphere', got {shown(kind)}")
