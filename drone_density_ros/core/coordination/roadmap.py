"""The graph the coordination layer plans on: a lattice over the airspace's admissible centres.

Vertices are the points of an axis-aligned lattice of spacing h (per axis: the admissible interval
divided into equal steps, so the lattice reaches the faces of a box) whose balls of the largest
radius r_max plus the controller's airspace margin lie inside the airspace, plus one private
vertex per drone for its current position and one for its goal (those only that drone may
use: they are admissible for its own radius), plus *shell* vertices on the boundary of the admissible
centres where the lattice leaves it uncovered (:func:`shell_points`: in a sphere the lattice's points
stay inside, and two drones that fill it can only swap by turning about its centre along that
boundary; in a box the lattice reaches the faces and no shell vertex is added). Edges join lattice
points that differ by at most one step on every axis (26 neighbours), each shell vertex to the lattice
and shell vertices within one lattice diagonal h sqrt(3), and each private vertex to the lattice and
shell vertices within that distance (its 8 nearest when none is that close). Every airspace the package
knows is convex, so every edge's segment is admissible when its ends are.

The lattice is *finer* than the drones: h is about a third of the smallest pair distance, so
two drones never sit on neighbouring vertices; which vertices may be held at once, and which
moves may be made together, is decided by distances, not by vertex identity (:mod:`.lacam`).

Lengths in metres, positions in the ``world`` frame. Plain numpy and scipy, no ROS.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ['Roadmap', 'lattice_points', 'shell_points']

_NEAREST_FALLBACK = 8


def lattice_points(domain, clearance_m: float, step_m: float,
                   max_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Lattice points p [m] with ``domain.clearance(p) >= clearance_m``, spacing about ``step_m`` [m]: the points
    (P, 3), their integer lattice indices (P, 3), each axis' step [m] (3,), and the spacing used (larger when
    ``max_points`` would otherwise be exceeded). Per axis of the domain's bounding box the admissible interval
    [lo + c, hi - c] is divided into equal steps no longer than the spacing.
    """
    lo, hi = (np.asarray(b, float) for b in domain.bounding_box)
    lo, hi = lo + clearance_m, hi - clearance_m
    span = np.maximum(hi - lo, 0.0)
    step = float(step_m)
    while True:
        counts = [max(1, int(math.ceil(s / step - 1e-9)) + 1) if s > 0 else 1 for s in span]
        if int(np.prod(counts)) <= max_points:
            break
        step *= 1.1
    axes = [np.linspace(lo[a], hi[a], counts[a]) if counts[a] > 1 else np.array([0.5 * (lo[a] + hi[a])])
            for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    index = np.indices(counts).reshape(3, -1).T
    steps = np.array([ax[1] - ax[0] if len(ax) > 1 else 1.0 for ax in axes])
    keep = domain.clearance(grid) >= clearance_m - 1e-9
    return grid[keep], index[keep], steps, step


def shell_points(domain, clearance_m: float, step_m: float, lattice: np.ndarray) -> np.ndarray:
    """Points (S, 3) [m] on the boundary of the admissible centres {p : clearance(p) >= ``clearance_m``}, about
    ``step_m`` apart, farther than ``step_m`` / 2 from every ``lattice`` point (P, 3).

    Directions of a Fibonacci sphere and their opposites (so the set is symmetric about the centre: two drones
    that fill a sphere stay opposite each other when they move), sent far out from the domain's centre and
    projected onto the admissible region (``domain.project_inside``). Enough directions that neighbours on the
    largest enclosed sphere are about ``step_m`` apart. In a box the projections land on corners and edges,
    which the lattice holds, so none is kept.
    """
    lo, hi = (np.asarray(b, float) for b in domain.bounding_box)
    half = 0.5 * float(np.max(hi - lo)) - clearance_m
    if half <= 0 or step_m <= 0:
        return np.zeros((0, 3))
    count = int(min(2000, max(6, math.ceil(4.0 * math.pi * half * half / (step_m * step_m)))))
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / (2 * count)                              # the upper hemisphere's Fibonacci points ...
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    ring = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    dirs = np.stack([ring * np.cos(phi), ring * np.sin(phi), z], axis=1)
    dirs = np.vstack([dirs, -dirs])                              # ... and their opposites
    far = np.asarray(domain.center, float) + 4.0 * (half + clearance_m + 1.0) * dirs
    pts = domain.project_inside(far, clearance_m)
    pts = pts[domain.clearance(pts) >= clearance_m - 1e-9]
    if len(lattice) and len(pts):
        from scipy.spatial import cKDTree

        d, _ = cKDTree(lattice).query(pts)
        pts = pts[d > 0.5 * step_m]
    return pts


@dataclass
class Roadmap:
    """A planning graph (see the module docstring).

    Attributes
    ----------
    points : array (V, 3)
        Vertex positions [m; world].
    neighbours : list of arrays
        Vertices one move away from each vertex (without itself).
    owner : array (V,) int
        -1 for lattice vertices, else the only drone that may use the vertex.
    step_m : float
        Lattice spacing h [m].
    """

    points: np.ndarray
    neighbours: list
    owner: np.ndarray
    step_m: float

    @classmethod
    def build(cls, domain, clearance_m: float, step_m: float, private: np.ndarray, owners: np.ndarray,
              max_points: int = 4000) -> Roadmap:
        """The lattice of :func:`lattice_points` plus the ``private`` points (P, 3) [m], point p usable by drone
        ``owners[p]`` only.
        """
        grid, index, ax_step, step = lattice_points(domain, clearance_m, step_m, max_points)
        reach = float(np.linalg.norm(ax_step)) * (1 + 1e-6)
        shell = shell_points(domain, clearance_m, step, grid)
        lattice_count = len(grid)
        shared = np.vstack([grid, shell])
        g = len(shared)
        private = np.asarray(private, float).reshape(-1, 3)
        points = np.vstack([shared, private])
        owner = np.concatenate([np.full(g, -1), np.asarray(owners, int).reshape(-1)])
        # lattice edges: index offsets on the integer lattice
        lookup = {tuple(k): n for n, k in enumerate(index)}
        rows, cols = [], []
        for n, k in enumerate(index):
            for off in itertools.product((-1, 0, 1), repeat=3):
                if off == (0, 0, 0):
                    continue
                m = lookup.get((k[0] + off[0], k[1] + off[1], k[2] + off[2]))
                if m is not None:
                    rows.append(n)
                    cols.append(m)
        for q, x in enumerate(shell):                   # shell vertices: to the shared vertices within reach
            n = lattice_count + q
            near = np.flatnonzero(np.linalg.norm(shared - x, axis=1) <= reach)
            for m in near[near != n]:
                rows += [n, int(m)]
                cols += [int(m), n]
        for p, x in enumerate(private):
            d = np.linalg.norm(shared - x, axis=1) if g else np.zeros(0)
            near = np.flatnonzero(d <= reach)
            if near.size == 0 and g:
                near = np.argsort(d)[:_NEAREST_FALLBACK]
            for m in near:
                rows += [g + p, int(m)]
                cols += [int(m), g + p]
        neighbours = [[] for _ in range(len(points))]
        for a, b in zip(rows, cols):
            neighbours[a].append(b)
        return cls(points, [np.unique(np.asarray(nb, int)) for nb in neighbours], owner, float(step))

    def usable(self, vertex: int, drone: int) -> bool:
        """Whether ``drone`` may stand on ``vertex``."""
        o = int(self.owner[vertex])
        return o < 0 or o == drone

    def distances_to(self, targets) -> np.ndarray:
        """Shortest path lengths [m] (edges weighted by their length) from every vertex to each of ``targets``
        (T,), shape (T, V); np.inf where unreachable.
        """
        rows = np.repeat(np.arange(len(self.points)), [len(nb) for nb in self.neighbours])
        cols = np.concatenate(self.neighbours) if len(rows) else np.zeros(0, int)
        w = np.linalg.norm(self.points[rows] - self.points[cols], axis=1) if len(rows) else np.zeros(0)
        graph = csr_matrix((np.maximum(w, 1e-9), (rows, cols)), shape=(len(self.points),) * 2)
        return dijkstra(graph, directed=False, indices=np.asarray(targets, int))

