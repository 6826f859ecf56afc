"""Every density bound of the paper (Sections 4 and 5), one function each.

Notation: r safety radius [m], V = v_max [m/s], U = u_max [m/s^2], H horizon [steps],
dt step [s], |Omega| volume [m^3], A area [m^2]. The formulas of Theorems 1-3 and
Definition 2 are *asymptotic* (large domains, boundary terms O(A/r^2) dropped); a real
cube of side 5 with r = 1 holds far fewer than 22 balls. :mod:`.packing` computes a
constructive finite-domain number to put beside them.

Two conventions for the dynamic jamming number exist in the paper and both are offered,
named for what they are:

* :func:`dynamic_jamming_number_tables` -- delta3 |Omega| / V(B_rho_dyn_jam), Eq. of Section
  5.3.2, which produces Tables 1 and 2 and the 6.28 of Section 5.2 (the default);
* :func:`dynamic_jamming_number_definition2` -- theta3 |Omega| / V(B_rho), Definition 2,
  with rho = rho_dyn of Lemma 1 by default.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .domain import Domain
from .limits import MAX_FINITE_PACKING
from .segments import segment_distances

__all__ = [
    'DELTA3', 'THETA3', 'ball_volume', 'packing_number', 'static_jamming_number',
    'rho_dyn', 'rho_dyn_jam', 'jamming_number', 'dynamic_jamming_number_tables',
    'dynamic_jamming_number_definition2', 'headway_min', 'cut_set_capacity', 'throughput_bound',
    'kappa', 'conflict_graph', 'max_degree', 'horizon_infeasible', 'statistical_threshold',
    'estimate_conflict_constant', 'covered_fraction', 'cover_points', 'BoundsReport',
    'bounds_report', 'DEFAULT_CONFLICT_CONSTANT',
]

DELTA3 = math.pi / math.sqrt(18.0)
"""Densest packing density in R^3 (Kepler, proved by Hales), about 0.7405 (Thm 1)."""

THETA3 = 5.0 * math.sqrt(5.0) * math.pi / 24.0
"""Thinnest lattice covering density in R^3 (body-centred cubic), about 1.4635 (Cor 1)."""

DEFAULT_CONFLICT_CONSTANT = 1.0
"""Default c of Corollary 2 (the paper leaves it open); estimate it with
:func:`estimate_conflict_constant` for a given domain, radius and limits."""


def ball_volume(radius: float) -> float:
    """V(B_r) = 4/3 pi r^3 [m^3]."""
    return 4.0 / 3.0 * math.pi * radius ** 3


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f'{name}: must be a positive finite number, got {value!r}')
    return float(value)


def packing_number(volume: float, radius: float) -> float:
    """Asymptotic packing number N_pack ~ delta3 |Omega| / V(B_r) (Theorem 1, Section 5.1).

    The leading term only; the boundary layer C A/r^2 of Theorem 1 is not included (it
    *reduces* the count for balls that must lie inside Omega). [0,5]^3, r = 1 -> 22.1,
    so "N <= 22" (Section 5.1); [0,8]^3 -> 90; [0,9]^3 -> 128 (r = 1), 38 (1.5), 16 (2).
    """
    return DELTA3 * _positive('volume', volume) / ball_volume(_positive('radius', radius))


def static_jamming_number(volume: float, radius: float) -> float:
    """Asymptotic static jamming number N_jam(static) ~ theta3 |Omega| / V(B_2r) (Cor 1).

    Balls of radius 2r centred on the drones covering Omega freeze all motion (Thm 2);
    the thinnest covering needs about this many of them.
    """
    return THETA3 * _positive('volume', volume) / ball_volume(2.0 * _positive('radius', radius))


def rho_dyn(radius: float, v_max: float, u_max: float) -> float:
    """Conservative dynamic exclusion radius rho_dyn = 2r + V^2/U [m] (Lemma 1).

    Head-on pair, relative speed 2V, relative deceleration 2U: the relative stopping
    distance (2V)^2 / (2 * 2U) = V^2/U is added to the hard separation 2r.
    [0,5]^3 example (r = 1, V = 2.5, U = 3): 4.08 m (Section 5.2).
    """
    return 2.0 * _positive('radius', radius) + _positive('v_max', v_max) ** 2 / _positive('u_max', u_max)


def rho_dyn_jam(radius: float, v_max: float, u_max: float) -> float:
    """Per-drone exclusion radius under symmetric braking rho = r + V^2/(4U) [m] (Sec 5.2).

    Each drone covers half of the relative stopping distance of Lemma 1 with the
    single-drone formula V^2/(2U): r + V^2/(4U). [0,5]^3 example: 1.52 m; the rho column
    of Tables 1 and 2.
    """
    return _positive('radius', radius) + _positive('v_max', v_max) ** 2 / (4.0 * _positive('u_max', u_max))


def jamming_number(volume: float, exclusion_radius: float, density: float) -> float:
    """Return density * |Omega| / V(B_rho): the covering count at radius ``exclusion_radius`` [m]."""
    return _positive('density', density) * _positive('volume', volume) / ball_volume(
        _positive('exclusion_radius', exclusion_radius))


def dynamic_jamming_number_tables(volume: float, radius: float, v_max: float, u_max: float) -> float:
    """N_dyn_jam = delta3 |Omega| / V(B_rho_dyn_jam), the convention of Tables 1-2 (Sec 5.3.2).

    [0,5]^3 example: 6.28 (Section 5.2); [0,8]^3, r = 1, U = 3, V = 2.5: 25.7 (Table 1).
    """
    return jamming_number(volume, rho_dyn_jam(radius, v_max, u_max), DELTA3)


def dynamic_jamming_number_definition2(volume: float, radius: float, v_max: float, u_max: float,
                                       exclusion: str = 'rho_dyn') -> float:
    """N_jam(dyn) ~ theta3 |Omega| / V(B_rho), Definition 2 (covering density theta3).

    ``exclusion`` picks rho: ``'rho_dyn'`` (Lemma 1, 2r + V^2/U, as Definition 2 states) or
    ``'rho_dyn_jam'`` (Section 5.2's symmetric-braking radius).
    """
    if exclusion == 'rho_dyn':
        rho = rho_dyn(radius, v_max, u_max)
    elif exclusion == 'rho_dyn_jam':
        rho = rho_dyn_jam(radius, v_max, u_max)
    else:
        raise ValueError(f"exclusion: must be 'rho_dyn' or 'rho_dyn_jam', got {exclusion!r}")
    return jamming_number(volume, rho, THETA3)


def headway_min(radius: float, v_max: float, u_max: float) -> float:
    """Minimum time headway on one lane h_min = 2r/V + V/U [s] (Lemma 2); tau_clear of Lemma 3."""
    return 2.0 * _positive('radius', radius) / _positive('v_max', v_max) + v_max / _positive('u_max', u_max)


def cut_set_capacity(area: float, radius: float) -> float:
    """Geometric lane count of a separating surface C_geom = A(S) / (pi r^2) (Section 4.4)."""
    return _positive('area', area) / (math.pi * _positive('radius', radius) ** 2)


def throughput_bound(area: float, radius: float, v_max: float, u_max: float) -> float:
    """Maximum flow across a surface Phi <= C_geom / h_min [drones/s] (Theorem 4)."""
    return cut_set_capacity(area, radius) / headway_min(radius, v_max, u_max)


def kappa(horizon: int, dt: float, radius: float, v_max: float, u_max: float) -> int:
    """Conflict budget of a horizon kappa(H) = floor(H dt / h_min) (Lemma 3).

    A tiny tolerance keeps exact multiples (H dt = m h_min) from flooring to m - 1.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f'horizon: must be an integer >= 1, got {horizon!r}')
    return int(math.floor(horizon * _positive('dt', dt) / headway_min(radius, v_max, u_max) + 1e-12))


def _reach_segments(positions: np.ndarray, goals: np.ndarray, v_max: float, window_s: float):
    """Start and end of the straight path each drone can cover toward its goal in the window."""
    d = goals - positions
    dist = np.linalg.norm(d, axis=1)
    reach = np.minimum(dist, v_max * window_s)
    unit = np.divide(d, dist[:, None], out=np.zeros_like(d), where=dist[:, None] > 0)
    return positions, positions + unit * reach[:, None]


def conflict_graph(positions: np.ndarray, goals: np.ndarray, radii: np.ndarray | float, v_max: float,
                   horizon: int, dt: float) -> np.ndarray:
    """Conflict graph of a configuration (Section 4.5), as a boolean adjacency matrix.

    Edge (i, j) when the straight tubes of radius r_i and r_j from p_i toward its goal and
    from p_j toward its goal, each cut to the part reachable at v_max within [0, H dt],
    intersect: segment distance < r_i + r_j. This is the spatial (time-free) reading of the
    paper's definition, so it is a superset of the time-synchronised conflicts.

    Parameters
    ----------
    positions, goals : arrays (N, 3)
        Current positions and goals [m; world].
    radii : float or array (N,)
        Safety radii [m].
    v_max : float
        Speed limit [m/s].
    horizon, dt : int, float
        Horizon [steps] and step [s]; the window is H dt seconds.
    """
    p = np.asarray(positions, float).reshape(-1, 3)
    g = np.asarray(goals, float).reshape(-1, 3)
    n = len(p)
    adj = np.zeros((n, n), dtype=bool)
    if n < 2:
        return adj
    r = np.broadcast_to(np.asarray(radii, float), (n,))
    a0, a1 = _reach_segments(p, g, v_max, horizon * dt)
    i, j = np.triu_indices(n, 1)
    dist = segment_distances(a0[i], a1[i], a0[j], a1[j])
    hit = dist < r[i] + r[j]
    adj[i[hit], j[hit]] = True
    adj[j[hit], i[hit]] = True
    return adj


def max_degree(adjacency: np.ndarray) -> int:
    """Delta(G), the largest number of conflicts incident to one drone."""
    adjacency = np.asarray(adjacency, bool)
    return int(adjacency.sum(axis=1).max()) if adjacency.size else 0


def horizon_infeasible(adjacency: np.ndarray, budget: int) -> bool:
    """Theorem 5's test: Delta(G) > kappa(H) means no feasible MPC solution."""
    return max_degree(adjacency) > budget


def statistical_threshold(volume: float, radius: float, budget: int,
                          conflict_constant: float = DEFAULT_CONFLICT_CONSTANT) -> float:
    """Overload threshold N ~ kappa(H) |Omega| / (c V(B_2r)) (Corollary 2).

    Above it, the expected conflict degree c N V(B_2r)/|Omega| exceeds the horizon's budget.
    With kappa = 0 the threshold is 0: every conflict already overloads the horizon.
    """
    return budget * _positive('volume', volume) / (
        _positive('conflict_constant', conflict_constant) * ball_volume(2.0 * _positive('radius', radius)))


def estimate_conflict_constant(domain: Domain, radius: float, v_max: float, horizon: int, dt: float,
                               n_drones: int = 20, samples: int = 200, seed: int = 0) -> float:
    """Monte-Carlo estimate of Corollary 2's c for uniform i.i.d. starts and goals.

    c = E[deg] |Omega| / (N V(B_2r)), with the degree taken in :func:`conflict_graph`
    (starts and goals drawn uniformly from the admissible centres; no separation imposed,
    matching the corollary's i.i.d. assumption).
    """
    rng = np.random.default_rng(seed)
    region = domain.admissible_centres(radius)
    degrees = []
    for _ in range(samples):
        p = region.sample_uniform(rng, n_drones)
        g = region.sample_uniform(rng, n_drones)
        degrees.append(conflict_graph(p, g, radius, v_max, horizon, dt).sum(axis=1).mean())
    return float(np.mean(degrees) * domain.volume / (n_drones * ball_volume(2.0 * radius)))


def cover_points(domain: Domain, per_axis: int = 24) -> np.ndarray:
    """A fixed grid of sample points of Omega (cell centres inside it), for coverage checks."""
    lo, hi = domain.bounding_box
    axes = [lo[k] + (np.arange(per_axis) + 0.5) * (hi[k] - lo[k]) / per_axis for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    return grid[domain.clearance(grid) >= 0.0]


def covered_fraction(points: np.ndarray, centres: np.ndarray, radius: float | np.ndarray,
                     *more_radii: float | np.ndarray) -> float | tuple[float, ...]:
    """Fraction of the sample ``points`` of Omega inside the union of B_radius(centres).

    Evaluates the covering conditions of Theorem 2 (radius 2r) and Theorem 3 (rho_dyn) on
    a configuration: 1.0 means the union covers Omega (at the sampling resolution), which
    the theorems call a kinematic jam. ``radius`` is one radius [m] or one per centre; with
    ``more_radii`` the fractions for each radius come back as a tuple, from one pass over the
    point-centre distances.
    """
    pts = np.asarray(points, float)
    c = np.asarray(centres, float).reshape(-1, 3)
    radii = (radius, *more_radii)
    if len(pts) == 0 or len(c) == 0:
        out = tuple(0.0 for _ in radii)
    else:
        # Squared distances laid out centres x points, so that the reductions over centres run along the long
        # axis (numpy's min over a short trailing axis is ~5x slower); |p|^2 is added after the min.
        d2_less_p2 = np.einsum('ij,ij->i', c, c)[:, None] - 2.0 * (c @ pts.T)
        p2 = np.einsum('ij,ij->i', pts, pts)
        nearest = None
        out = []
        for rad in radii:
            rad = np.asarray(rad, float)
            if rad.ndim == 0:                                  # one radius: the nearest centre decides
                if nearest is None:
                    nearest = d2_less_p2.min(axis=0) + p2
                out.append(float(np.mean(nearest <= rad * rad)))
            else:
                rad = np.broadcast_to(rad, (len(c),))
                out.append(float(np.mean((d2_less_p2 <= (rad ** 2)[:, None] - p2[None, :]).any(axis=0))))
        out = tuple(out)
    return out if more_radii else out[0]


@dataclass
class BoundsReport:
    """All bounds of the paper for one airspace, radius, limits and horizon.

    Counts are floats as the paper prints them (e.g. 6.28); the ``*_floor`` values are the
    integer populations they imply ("N <= 22").
    """

    domain: str
    volume_m3: float
    surface_area_m2: float
    radius_m: float
    v_max_mps: float
    u_max_mps2: float
    horizon: int
    dt_s: float
    n_drones: int | None
    packing_number: float
    packing_number_floor: int
    packing_finite_lower_bound: int | None
    packing_finite_method: str | None
    static_jamming_number: float
    rho_dyn_m: float
    rho_dyn_jam_m: float
    dynamic_jamming_number: float
    dynamic_jamming_number_theta3_rho_dyn_jam: float
    dynamic_jamming_number_definition2: float
    headway_min_s: float
    kappa: int
    statistical_threshold: float
    conflict_constant: float
    cut_surface_area_m2: float
    cut_set_lanes: float
    throughput_bound_per_s: float
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain dictionary (JSON-ready)."""
        return asdict(self)

    def lines(self) -> list[str]:
        """A human-readable report, one bound per line, with the paper's reference."""
        fin = ('n/a' if self.packing_finite_lower_bound is None
               else f'{self.packing_finite_lower_bound} ({self.packing_finite_method}, verified arrangement)')
        out = [
            f'airspace          {self.domain}: |Omega| = {self.volume_m3:.2f} m^3, A = {self.surface_area_m2:.2f} m^2',
            f'drones            r = {self.radius_m:g} m, V = {self.v_max_mps:g} m/s, U = {self.u_max_mps2:g} m/s^2, '
            f'H = {self.horizon}, dt = {self.dt_s:g} s' + (f', N = {self.n_drones}' if self.n_drones is not None else ''),
            f'packing (Thm 1)   N_pack ~ delta3|Omega|/V(B_r) = {self.packing_number:.2f}  ->  N <= {self.packing_number_floor}'
            ' (asymptotic)',
            f'packing, finite   N >= {fin}  (lower bound: balls fully inside this domain)',
            f'static jam (Cor 1) N_jam ~ theta3|Omega|/V(B_2r) = {self.static_jamming_number:.2f}',
            f'rho_dyn (Lemma 1) 2r + V^2/U = {self.rho_dyn_m:.2f} m',
            f'rho_dyn_jam (5.2) r + V^2/(4U) = {self.rho_dyn_jam_m:.2f} m',
            f'dynamic jam (Tables 1-2) delta3|Omega|/V(B_rho_dyn_jam) = {self.dynamic_jamming_number:.2f}',
            f'dynamic jam, theta3 at rho_dyn_jam = {self.dynamic_jamming_number_theta3_rho_dyn_jam:.2f}',
            f'dynamic jam (Def 2) theta3|Omega|/V(B_rho_dyn) = {self.dynamic_jamming_number_definition2:.3f}',
            f'headway (Lemma 2) h_min = 2r/V + V/U = {self.headway_min_s:.3f} s',
            f'conflict budget (Lemma 3) kappa(H) = floor(H dt/h_min) = {self.kappa}',
            f'overload (Cor 2)  N ~ kappa|Omega|/(c V(B_2r)) = {self.statistical_threshold:.2f} (c = {self.conflict_constant:g})',
            f'cut set (Thm 4)   S = mid-plane, A(S) = {self.cut_surface_area_m2:.2f} m^2: '
            f'C_geom = {self.cut_set_lanes:.2f} lanes, '
            f'Phi <= {self.throughput_bound_per_s:.2f} drones/s',
        ]
        return out + [f'note: {n}' for n in self.notes]


def mid_plane_area(domain: Domain) -> float:
    """Area of the default separating surface: the plane x = centre through the domain [m^2]."""
    lo, hi = domain.bounding_box
    if domain.kind == 'sphere':
        return math.pi * float(domain.radius) ** 2
    return float((hi[1] - lo[1]) * (hi[2] - lo[2]))


def bounds_report(domain: Domain, radius: float, v_max: float, u_max: float, horizon: int = 5,
                  dt: float = 0.1, n_drones: int | None = None, finite_packing: bool = True,
                  conflict_constant: float = DEFAULT_CONFLICT_CONSTANT,
                  cut_surface_area: float | None = None) -> BoundsReport:
    """Gather every bound for a domain, one safety radius, the limits and the horizon.

    ``finite_packing`` also runs the constructive finite-domain packing (:mod:`.packing`),
    a verified arrangement of balls inside the domain (a lower bound on N_pack), when N_pack is
    at most :data:`.limits.MAX_FINITE_PACKING` (else a note says it was skipped).
    ``cut_surface_area`` defaults to the mid-plane x = centre.
    """
    vol = domain.volume
    budget = kappa(horizon, dt, radius, v_max, u_max)
    area = mid_plane_area(domain) if cut_surface_area is None else float(cut_surface_area)
    fin, method = None, None
    notes = ['Theorems 1-3 and Definition 2 are asymptotic; the finite-domain packing is a constructive lower bound.']
    pack = packing_number(vol, radius)
    if finite_packing and pack > MAX_FINITE_PACKING:
        notes.append(f'finite-domain packing skipped: N_pack = {pack:.0f} > {MAX_FINITE_PACKING} (its time and memory '
                     'grow as N_pack^2: 17 s and 3 GiB at N_pack = 724).')
    elif finite_packing:
        from .packing import best_packing
        pk = best_packing(domain, radius)
        fin, method = pk.count, pk.method
    if budget == 0:
        notes.append('kappa(H) = 0: the horizon is shorter than one headway, any conflict overloads it (Thm 5).')
    return BoundsReport(
        domain=_describe(domain), volume_m3=vol, surface_area_m2=domain.surface_area, radius_m=radius,
        v_max_mps=v_max, u_max_mps2=u_max, horizon=horizon, dt_s=dt, n_drones=n_drones,
        packing_number=pack, packing_number_floor=int(math.floor(pack)),
        packing_finite_lower_bound=fin, packing_finite_method=method,
        static_jamming_number=static_jamming_number(vol, radius),
        rho_dyn_m=rho_dyn(radius, v_max, u_max), rho_dyn_jam_m=rho_dyn_jam(radius, v_max, u_max),
        dynamic_jamming_number=dynamic_jamming_number_tables(vol, radius, v_max, u_max),
        dynamic_jamming_number_theta3_rho_dyn_jam=dynamic_jamming_number_definition2(
            vol, radius, v_max, u_max, exclusion='rho_dyn_jam'),
        dynamic_jamming_number_definition2=dynamic_jamming_number_definition2(vol, radius, v_max, u_max),
        headway_min_s=headway_min(radius, v_max, u_max), kappa=budget,
        statistical_threshold=statistical_threshold(vol, radius, budget, conflict_constant),
        conflict_constant=conflict_constant, cut_surface_area_m2=area,
        cut_set_lanes=cut_set_capacity(area, radius),
        throughput_bound_per_s=throughput_bound(area, radius, v_max, u_max), notes=notes)


def _describe(domain: Domain) -> str:
    if domain.kind == 'sphere':
        return f'sphere(centre={tuple(round(c, 3) for c in domain.centre)}, R={domain.radius:g} m)'
    lo, hi = domain.bounding_box
    if domain.is_cube and np.allclose(lo, 0):
        return f'[0,{hi[0]:g}]^3'
    return f'box({tuple(lo)}..{tuple(hi)})'
