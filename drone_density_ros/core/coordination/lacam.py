"""Joint discrete motion of large agents on a roadmap: LaCAM over PIBT configurations.

**The discrete model.** A configuration Q gives every drone i a vertex Q[i] of the
:class:`~.roadmap.Roadmap` it may use. A *move* Q -> Q' takes every drone along one edge (or lets it
stay) in the same time, all at constant speed along their segments, so the pair (i, j) follows the
relative motion d(t) = d0 + t (delta_i - delta_j), t in [0, 1]. The move is *valid* when every pair keeps

    min_{t in [0,1]} |d(t)| >= min(need_ij, |d0|),

need_ij = r_i + r_j + the planning margin [m]: pairs at their distance stay there, and a pair that
starts closer (the drones stalled closer than the margin) may only separate. The minimum of |d(t)| over
a segment is exact (closest point of the segment to the origin, :func:`..segments.origin_distance`).
When both drones move, the move must in addition be safe flown one after the other in some order (the
first one's segment need_ij from the second's start, the second's from the first's end) or their
segments must be need_ij apart (:func:`..segments.segment_distances`): a drone a little ahead of or
behind the lock-step motion then does not run into the other. Because the moves are checked in
continuous time, a joint plan of valid moves, flown synchronously, keeps every pair need_ij apart
between its vertices too; vertex and swap conflicts are special cases (|d| = 0 at t = 0 or 1/2).

**The search** is LaCAM (Okumura, "LaCAM: Search-Based Algorithm for Quick Multi-Agent Pathfinding",
AAAI 2023): a depth-first search over configurations whose successors are generated lazily. Each
high-level node holds a breadth-first tree of *constraints* (drone k goes to vertex v next, for the
drones of the node's priority order one after another); a successor is made by the configuration
generator under the next constraint, so a node is revisited with ever more constrained successors
until, at depth N, every combination of next vertices has been tried. The generator is PIBT
(Okumura et al., "Priority inheritance with backtracking for iterative multi-agent path finding",
AIJ 2022), adapted to agents larger than the lattice step: the drone of highest priority takes its
best next vertex (shortest remaining path to its goal); every unassigned drone whose staying put
conflicts with that move must move first (priority inheritance, recursively); a drone that finds no
valid move makes its parent try its next vertex, and the partial assignments of that branch are undone.

**Refinement** (LaCAM*, Okumura, IJCAI 2023): after the first plan the search goes on for
:data:`REFINE_FACTOR` times the work the first one took; a successor that is already known links the two
nodes and shortens the known move counts through the explored graph (Dijkstra on unit edges), and nodes
that cannot beat the best plan (moves so far + the farthest drone's remaining path / the longest edge)
are dropped. The shortest plan found is returned.

**Guarantee, and where it ends.** LaCAM is complete on a finite graph: since the constraint trees
enumerate every successor configuration, the search either returns a sequence of valid moves from the
start configuration to the goal configuration or, when the open stack empties, proves that none exists
*on this roadmap under this move model* (``no_plan``). It is exponential in the worst case, so it runs
under a budget of successor generations (``max_successors``), of high-level nodes (``max_nodes``) and of
PIBT calls per successor; when the budget is spent it says so (``budget``), which is not a proof of
impossibility. A roadmap is a discretisation: a swap the continuous airspace allows may have no plan on
a coarse lattice (``no_plan`` then names a limit of the roadmap, not of the airspace). Plans are not
shortest in general. Deterministic for a given seed (ties are broken by a seeded generator).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .pibt import CandidateCache, candidates, moves_valid, successor
from .roadmap import Roadmap

__all__ = ['MapfResult', 'plan_moves', 'joint_moves_valid']

REFINE_FACTOR = 3
"""After the first plan, the search goes on for this many times the successors the first one took (LaCAM*),
keeping the shortest plan found (within ``max_successors`` in all)."""


@dataclass
class MapfResult:
    """What :func:`plan_moves` found.

    Attributes
    ----------
    configurations : list of arrays (N,) or None
        Vertex of every drone per step, from the start to the goal configuration; None without a plan.
    status : str
        ``found``, ``no_plan`` (the search space is exhausted: no plan on this roadmap) or ``budget``.
    nodes : int
        High-level nodes created.
    reason : str
        Why there is no plan (empty with one).
    successors : int
        Successor generations tried (the budget's unit).
    """

    configurations: list | None
    status: str
    nodes: int
    reason: str = ''
    successors: int = 0
    steps: int = field(init=False, default=0)

    def __post_init__(self):
        self.steps = 0 if self.configurations is None else len(self.configurations) - 1


def joint_moves_valid(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, need) -> np.ndarray:
    """The move rule (module docstring) for drones a: a0 -> a1 and b: b0 -> b1 [m], flown straight in the same
    time; broadcastable (..., 3) arrays and ``need`` (...) [m] (broadcast to the points' shape); bool (...).

    Valid: min_t |d(t)| >= min(need, |d0|) (exact: the closest point of a segment to the origin), and, when both
    move, also safe one after the other in some order or the two segments that far apart
    (:func:`.pibt.move_valid`, compiled, whose arithmetic is :func:`..segments.origin_distance`'s and
    :func:`..segments.segment_distances`'s).
    """
    a0, a1, b0, b1 = np.broadcast_arrays(*(np.asarray(v, float) for v in (a0, a1, b0, b1)))
    shape = a0.shape[:-1]
    need = np.broadcast_to(np.asarray(need, float), shape)
    flat = [np.ascontiguousarray(v.reshape(-1, 3)) for v in (a0, a1, b0, b1)]
    return moves_valid(*flat, np.ascontiguousarray(need.reshape(-1))).reshape(shape)


class _Generator:
    """PIBT for large agents under LaCAM's constraints (module docstring), compiled (:mod:`.pibt`): the roadmap and
    the search's arrays in the kernel's form.
    """

    def __init__(self, roadmap: Roadmap, need: np.ndarray, dist: np.ndarray, rng: np.random.Generator,
                 calls_per_successor: int):
        self.n = len(need)
        self.x = np.ascontiguousarray(roadmap.points, float)
        degrees = np.array([len(nb) for nb in roadmap.neighbours], np.int64)
        self.neighbour_start = np.concatenate([[0], np.cumsum(degrees)]).astype(np.int64)
        self.neighbour_index = (np.concatenate([np.asarray(nb, np.int64) for nb in roadmap.neighbours])
                                if len(degrees) and degrees.sum() else np.zeros(0, np.int64))
        self.owner = np.asarray(roadmap.owner, np.int64)
        self.need = np.ascontiguousarray(need, float)
        self.dist = np.ascontiguousarray(dist, float)
        self.calls_per_successor = int(calls_per_successor)
        self.tie = rng.random((self.n, len(roadmap.points))) * 1e-6
        self.cache = CandidateCache(self.n, len(self.x), int(degrees.max()) if len(degrees) else 0)

    def candidates(self, i: int, v: int) -> np.ndarray:
        """Vertices drone i may take from v, best first (shortest remaining path, seeded ties)."""
        return candidates(i, v, self.neighbour_start, self.neighbour_index, self.owner, self.dist, self.tie,
                          self.cache.order, self.cache.count)

    def successor(self, frm: np.ndarray, order: np.ndarray, constraints: list) -> np.ndarray | None:
        """The next configuration from ``frm`` with ``constraints`` [(drone, vertex)], or None."""
        fixed = np.array(constraints, np.int64).reshape(-1, 2)
        found, to = successor(np.asarray(frm, np.int64), np.asarray(order, np.int64), fixed[:, 0].copy(),
                              fixed[:, 1].copy(), self.x, self.neighbour_start, self.neighbour_index, self.owner,
                              self.dist, self.tie, self.need, self.cache.order, self.cache.count,
                              self.calls_per_successor)
        return to if found else None


class _Node:
    __slots__ = ('config', 'parent', 'order', 'tree', 'g', 'neighbours')

    def __init__(self, config: tuple, parent, order: np.ndarray):
        self.config = config
        self.parent = parent
        self.order = order
        self.g = 0 if parent is None else parent.g + 1   # moves from the start on the best known way
        self.neighbours: set = set()
        self.tree = deque([(None, None, None, 0)])     # constraint: (parent constraint, drone, vertex, depth)


def plan_moves(roadmap: Roadmap, starts: np.ndarray, goals: np.ndarray, need: np.ndarray, *,
               seed: int = 0, max_nodes: int = 20000,
               max_successors: int = 20000, calls_per_successor: int | None = None) -> MapfResult:
    """A sequence of valid moves (module docstring) from vertex configuration ``starts`` (N,) to ``goals`` (N,).

    ``need`` (N, N) [m]: the distance every pair must keep.
    """
    starts = np.asarray(starts, int)
    goals = np.asarray(goals, int)
    n = len(starts)
    unique, inverse = np.unique(goals, return_inverse=True)
    dist = roadmap.distances_to(unique)[inverse]              # (N, V) path length to each drone's goal [m]
    if np.any(~np.isfinite(dist[np.arange(n), starts])):
        bad = int(np.flatnonzero(~np.isfinite(dist[np.arange(n), starts]))[0])
        return MapfResult(None, 'no_plan', 0, f'drone {bad}: its goal vertex is not connected to its position')
    rng = np.random.default_rng(seed)
    gen = _Generator(roadmap, np.asarray(need, float), dist, rng,
                     calls_per_successor if calls_per_successor is not None else 20 * n + 50)
    goal_key = tuple(int(g) for g in goals)

    def order_of(config: tuple) -> np.ndarray:
        remaining = dist[np.arange(n), np.asarray(config)]
        return np.lexsort((rng.random(n), -remaining))          # farthest from its goal first

    start_key = tuple(int(s) for s in starts)
    edge_max = max((float(np.linalg.norm(roadmap.points[nb] - roadmap.points[v], axis=1).max())
                    for v, nb in enumerate(roadmap.neighbours) if len(nb)), default=1.0)

    def steps_left(config: tuple) -> int:         # a lower bound on the moves left: the farthest drone's
        return int(np.ceil(dist[np.arange(n), np.asarray(config)].max() / edge_max - 1e-9))

    root = _Node(start_key, None, order_of(start_key))
    stack, explored, nodes, tried = [root], {start_key: root}, 1, 0
    best, budget = None, max_successors
    while stack and tried < budget:
        node = stack[-1]
        if node.config == goal_key:
            if best is None:                        # first plan: refine it for a while (LaCAM*)
                budget = min(max_successors, tried + REFINE_FACTOR * max(tried, 1))
            best = node
            stack.pop()
            continue
        if best is not None and node.g + steps_left(node.config) >= best.g:
            stack.pop()                             # cannot lead to a shorter plan
            continue
        if not node.tree:
            stack.pop()
            continue
        constraint = node.tree.popleft()
        depth = constraint[3]
        if depth < n:
            k = int(node.order[depth])
            for u in gen.candidates(k, node.config[k]):
                node.tree.append((constraint, k, int(u), depth + 1))
        fixed_moves = []
        c = constraint
        while c is not None and c[1] is not None:
            fixed_moves.append((c[1], c[2]))
            c = c[0]
        tried += 1
        nxt = gen.successor(np.asarray(node.config), node.order, fixed_moves[::-1])
        if nxt is None:
            continue
        key = tuple(int(v) for v in nxt)
        known = explored.get(key)
        if known is not None:
            node.neighbours.add(known)
            _rewire(node)                           # a shorter way to known configurations (LaCAM*)
            stack.append(known)                     # and search on from there again
            continue
        if nodes >= max_nodes:
            break
        child = _Node(key, node, order_of(key))
        node.neighbours.add(child)
        explored[key] = child
        stack.append(child)
        nodes += 1
    if best is not None:
        path = []
        node = best
        while node is not None:
            path.append(np.array(node.config))
            node = node.parent
        return MapfResult(path[::-1], 'found', nodes, successors=tried)
    if not stack:
        return MapfResult(None, 'no_plan', nodes, 'the search exhausted every configuration reachable on the roadmap', tried)
    if nodes >= max_nodes:
        return MapfResult(None, 'budget', nodes, f'no plan within {max_nodes} search nodes', tried)
    return MapfResult(None, 'budget', nodes, f'no plan within {max_successors} successor generations', tried)


def _rewire(start: _Node) -> None:
    """Shortest known move counts from ``start`` on through the explored graph (Dijkstra on unit edges)."""
    queue = deque([start])
    while queue:
        a = queue.popleft()
        for b in a.neighbours:
            if a.g + 1 < b.g:
                b.g = a.g + 1
                b.parent = a
                queue.append(b)
