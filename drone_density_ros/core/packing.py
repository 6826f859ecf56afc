"""Constructive finite-domain packings: a verified lower bound on N_pack(Omega, r).

Theorem 1's delta3 |Omega| / V(B_r) is asymptotic and ignores the boundary layer; for the
paper's small domains it overstates the real capacity (22 for [0,5]^3 with r = 1, where
no more than 14 balls are known to fit). This module finds an explicit arrangement of
balls of radius r *fully inside* Omega with pairwise centre distance >= 2r:

1. the best fitted lattice (FCC, HCP, BCC, simple cubic, nearest-neighbour distance 2r)
   over a set of orientations and offsets, counting lattice points in the admissible
   centres Omega ⊖ B_r;
2. a greedy pass that inserts a ball wherever a grid candidate still has room.

The result is checkable (:meth:`Packing.verify`) and is a *lower* bound on the packing
number; Definition 1's N_pack is at least this count.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .domain import Domain

__all__ = ['Packing', 'best_packing', 'lattice_packing', 'best_lattice_points', 'greedy_fill', 'verify_packing']

_TOL = 1e-9


@dataclass(frozen=True)
class Packing:
    """An explicit packing of equal balls in a domain.

    Attributes
    ----------
    centres : array (N, 3)
        Ball centres [m; world frame].
    radius : float
        Ball radius r [m].
    method : str
        How it was found, e.g. ``'fcc lattice + greedy'``.
    """

    centres: np.ndarray
    radius: float
    method: str

    @property
    def count(self) -> int:
        """Number of balls."""
        return int(len(self.centres))

    def verify(self, domain: Domain, tol: float = _TOL) -> bool:
        """Every ball inside ``domain`` and every pair at distance >= 2r (up to ``tol``)."""
        return verify_packing(domain, self.centres, self.radius, tol)


def verify_packing(domain: Domain, centres: np.ndarray, radius: float, tol: float = _TOL) -> bool:
    """Check an arrangement: B_r(c_i) subset Omega and ||c_i - c_j|| >= 2r for all i != j."""
    c = np.asarray(centres, float).reshape(-1, 3)
    if not np.all(domain.contains_ball(c, radius, tol)):
        return False
    if len(c) < 2:
        return True
    d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return bool(d2.min() >= (2.0 * radius - tol) ** 2)


def _lattices(nn: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(basis rows, motif) of each lattice with nearest-neighbour distance ``nn``."""
    fcc_a = nn * math.sqrt(2.0)
    bcc_a = 2.0 * nn / math.sqrt(3.0)
    c = nn * math.sqrt(8.0 / 3.0)
    return {
        'fcc': (np.eye(3) * fcc_a, np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) * fcc_a),
        'hcp': (np.array([[nn, 0, 0], [nn / 2, nn * math.sqrt(3) / 2, 0], [0, 0, c]]),
                np.array([[0, 0, 0], [nn / 2, nn / (2 * math.sqrt(3)), c / 2]])),
        'bcc': (np.eye(3) * bcc_a, np.array([[0, 0, 0], [0.5, 0.5, 0.5]]) * bcc_a),
        'sc': (np.eye(3) * nn, np.zeros((1, 3))),
    }


def _rotations(count: int, seed: int) -> list[np.ndarray]:
    """Identity, the rotation taking [1,1,1] to z, and ``count`` seeded random rotations."""
    rots = [np.eye(3)]
    z = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)
    axis = np.cross(z, [0, 0, 1.0])
    ang = math.acos(z[2])
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rots.append(np.eye(3) + math.sin(ang) * kx + (1 - math.cos(ang)) * kx @ kx)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        rots.append(q)
    return rots


def lattice_packing(domain: Domain, radius: float, rotations: int = 24, offsets_per_axis: int = 5,
                    seed: int = 0) -> Packing:
    """Best lattice arrangement of balls of ``radius`` [m] inside ``domain``.

    Tries each lattice with nearest-neighbour distance 2r (times 1 + 1e-12, so rounding
    never brings a pair below 2r), in every orientation of :func:`_rotations`, at
    ``offsets_per_axis``^3 offsets within the unit cell, and keeps the arrangement with the
    most centres in the admissible region.
    """
    pts, name = best_lattice_points(domain.admissible_centres(radius), 2.0 * radius * (1.0 + 1e-12),
                                    rotations, offsets_per_axis, seed)
    return Packing(pts, float(radius), f'{name} lattice')


def best_lattice_points(region: Domain, spacing: float, rotations: int = 24, offsets_per_axis: int = 5,
                        seed: int = 0) -> tuple[np.ndarray, str]:
    """Most points of a lattice with nearest-neighbour distance ``spacing`` [m] inside ``region``.

    Returns the points and the lattice's name (fcc, hcp, bcc or sc).
    """
    lo, hi = region.bounding_box
    mid = 0.5 * (lo + hi)
    reach = 0.5 * float(np.linalg.norm(hi - lo))
    best = (np.zeros((0, 3)), 'none')
    for name, (basis, motif) in _lattices(spacing).items():
        cell = float(np.linalg.norm(basis, axis=1).max())
        n = int(math.ceil((reach + 2 * cell) / (min(np.linalg.norm(basis, axis=1)) * 0.5))) + 1
        ijk = np.stack(np.meshgrid(*[np.arange(-n, n + 1)] * 3, indexing='ij'), -1).reshape(-1, 3)
        pts = ((ijk @ basis)[:, None, :] + motif[None, :, :]).reshape(-1, 3)
        pts = pts[np.linalg.norm(pts, axis=1) <= reach + 2 * cell]
        fr = (np.arange(offsets_per_axis) + 0.5) / offsets_per_axis
        offs = np.stack(np.meshgrid(fr, fr, fr, indexing='ij'), -1).reshape(-1, 3) @ basis
        for rot in _rotations(rotations, seed):
            cand = (pts @ rot.T)[None, :, :] + (offs @ rot.T)[:, None, :] + mid
            inside = region.clearance(cand) >= -_TOL
            k = int(np.argmax(inside.sum(axis=1)))
            if inside[k].sum() > len(best[0]):
                best = (cand[k][inside[k]], name)
    return best


def greedy_fill(domain: Domain, radius: float, centres: np.ndarray, spacing: float | None = None) -> np.ndarray:
    """Add balls at grid candidates of the admissible region that still have room.

    Candidates on a grid of ``spacing`` (default r/4) are scanned in order; each one at
    distance >= 2r from every centre so far is taken. Returns the extended centre array.
    """
    region = domain.admissible_centres(radius)
    lo, hi = region.bounding_box
    h = spacing or radius / 4.0
    axes = [np.arange(lo[k], hi[k] + 1e-12, h) for k in range(3)]
    cand = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 3)
    cand = cand[region.clearance(cand) >= 0.0]
    out = [np.asarray(centres, float).reshape(-1, 3)]
    limit2 = (2.0 * radius * (1.0 + 1e-12)) ** 2
    if len(out[0]):
        mind2 = ((cand[:, None, :] - out[0][None, :, :]) ** 2).sum(-1).min(axis=1)
    else:
        mind2 = np.full(len(cand), np.inf)
    while True:
        free = np.flatnonzero(mind2 >= limit2)
        if len(free) == 0:
            break
        new = cand[free[0]]
        out.append(new[None, :])
        mind2 = np.minimum(mind2, ((cand - new) ** 2).sum(-1))
    return np.vstack(out)


@functools.lru_cache(maxsize=64)
def _best_packing_cached(domain: Domain, radius: float) -> Packing:
    lat = lattice_packing(domain, radius)
    filled = greedy_fill(domain, radius, lat.centres)
    method = lat.method + (' + greedy' if len(filled) > lat.count else '')
    pk = Packing(filled, radius, method)
    if not pk.verify(domain):
        raise AssertionError('constructed packing failed verification')  # pragma: no cover
    return pk


def best_packing(domain: Domain, radius: float) -> Packing:
    """The best verified arrangement found (lattice fit, then greedy insertion); cached."""
    if not (math.isfinite(radius) and radius > 0):
        raise ValueError(f'radius: must be positive, got {radius}')
    return _best_packing_cached(domain, float(radius))
