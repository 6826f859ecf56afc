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

from ..segments import origin_distance, segment_distances
from .roadmap import Roadmap

__all__ = ['MapfResult', 'plan_moves', 'joint_moves_valid']

_TOL_M = 1e-9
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
    """

    configurations: list | None
    status: str
    nodes: int
    reason: str = ''
    steps: int = field(init=False, default=0)

    def __post_init__(self):
        self.steps = 0 if self.configurations is None else len(self.configurations) - 1


MOVE_MEMO_MAX = 400_000
"""Verdicts of pairs of moves a search keeps (:meth:`_Generator._clear`; about 60 MB); beyond, it starts afresh."""


class _Budget(Exception):
    pass


def joint_moves_valid(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, need) -> np.ndarray:
    """The move rule (module docstring) for drones a: a0 -> a1 and b: b0 -> b1 [m], flown straight in the same
    time; broadcastable (..., 3) arrays and ``need`` (...) [m]; bool (...).

    Valid: min_t |d(t)| >= min(need, |d0|) (exact, :func:`..segments.origin_distance`), and, when both move,
    also safe one after the other in some order or the two segments that far apart.
    """
    a0, a1, b0, b1 = np.broadcast_arrays(*(np.asarray(v, float) for v in (a0, a1, b0, b1)))
    d0 = a0 - b0
    need_eff = np.minimum(np.broadcast_to(np.asarray(need, float), a0.shape[:-1]), np.linalg.norm(d0, axis=-1)) - _TOL_M
    ok = np.array(origin_distance(d0, d0 + (a1 - a0) - (b1 - b0)) >= need_eff)     # a fresh, contiguous array
    both = np.flatnonzero(ok & np.any(a1 != a0, axis=-1) & np.any(b1 != b0, axis=-1))
    if both.size:                   # the cheap point-segment tests first, the segment-segment one where they fail
        x0, x1, y0, y1 = (v.reshape(-1, 3)[both] for v in (a0, a1, b0, b1))
        nb = need_eff.reshape(-1)[both]
        # a first: a's segment clear of b at its start, then b's segment clear of a at its end (and b first alike);
        # the distance of point q to segment [p0, p1] is origin_distance(p0 - q, p1 - q)
        fine = ((origin_distance(x0 - y0, x1 - y0) >= nb) & (origin_distance(y0 - x1, y1 - x1) >= nb)) | \
            ((origin_distance(y0 - x0, y1 - x0) >= nb) & (origin_distance(x0 - y1, x1 - y1) >= nb))
        rest = np.flatnonzero(~fine)
        if rest.size:
            fine[rest] = segment_distances(x0[rest], x1[rest], y0[rest], y1[rest]) >= nb[rest]
        ok.reshape(-1)[both] = fine
    return ok


class _Node:
    __slots__ = ('config', 'parent', 'order', 'tree', 'g', 'neighbours')

    def __init__(self, config: tuple, parent, order: np.ndarray):
        self.config = config
        self.parent = parent
        self.order = order
        self.g = 0 if parent is None else parent.g + 1   # moves from the start on the best known way
        self.neighbours: set = set()
        self.tree = deque([(None, None, None, 0)])     # constraint: (parent constraint, drone, vertex, depth)


class _Generator:
    """PIBT for large agents under LaCAM's constraints (module docstring)."""

    def __init__(self, roadmap: Roadmap, need: np.ndarray, dist: np.ndarray, rng: np.random.Generator,
                 calls_per_successor: int):
        self.rm = roadmap
        self.x = roadmap.points
        self.need = need
        self.dist = dist
        self.n = len(need)
        self.calls_per_successor = calls_per_successor
        self.tie = rng.random((self.n, len(roadmap.points))) * 1e-6
        self.cands = {}
        self.moves: dict = {}       # (v, u, a, b, need) -> joint_moves_valid of x[v] -> x[u] against x[a] -> x[b]

    def candidates(self, i: int, v: int) -> np.ndarray:
        """Vertices drone i may take from v, best first (shortest remaining path, seeded ties)."""
        key = (i, v)
        c = self.cands.get(key)
        if c is None:
            nb = np.array([u for u in self.rm.neighbours[v] if self.rm.usable(u, i)] + [v], int)
            c = nb[np.argsort(self.dist[i, nb] + self.tie[i, nb], kind='stable')]
            c = c[np.isfinite(self.dist[i, c])]
            self.cands[key] = c
        return c

    def _clear(self, i: int, v: int, targets: np.ndarray, others: np.ndarray, to: np.ndarray,
               frm: np.ndarray) -> np.ndarray:
        """Whether drone i moving v -> u is valid against each of ``others`` moving frm -> to, for every u of
        ``targets`` (K,): bool (K, M). Valid: the pair keeps its distance flown together (module docstring),
        and, when both move, also one after the other in some order or their segments are that far apart.

        The verdict of a pair of moves depends on the four vertices and the distance only, and the search asks
        the same ones again and again (most of a failing search's time went into them): each is computed once
        per search (:func:`joint_moves_valid`, vectorised over those not seen yet) and remembered.
        """
        x, memo = self.x, self.moves
        a, b, need = frm[others].tolist(), to[others].tolist(), self.need[i, others].tolist()
        keys = [(v, u, a[m], b[m], need[m]) for u in targets.tolist() for m in range(len(a))]
        got = [memo.get(k) for k in keys]
        new = [c for c, g in enumerate(got) if g is None]
        if new:
            if len(memo) > MOVE_MEMO_MAX:
                memo.clear()
            q = np.array([keys[c][:4] for c in new])
            ok = joint_moves_valid(x[q[:, 0]], x[q[:, 1]], x[q[:, 2]], x[q[:, 3]], [keys[c][4] for c in new])
            for c, r in zip(new, ok.tolist()):
                memo[keys[c]] = got[c] = r
        return np.array(got, bool).reshape(len(targets), len(a))

    def successor(self, frm: np.ndarray, order: np.ndarray, constraints: list) -> np.ndarray | None:
        """The next configuration from ``frm`` with ``constraints`` [(drone, vertex)], or None."""
        to = np.full(self.n, -1)
        self.calls = 0
        for i, u in constraints:
            assigned = np.flatnonzero(to >= 0)
            if assigned.size and not self._clear(i, frm[i], np.array([u]), assigned, to, frm).all():
                return None
            to[i] = u
        try:
            # a constrained move pushes the unconstrained drones whose staying it conflicts with (as PIBT does)
            for i, u in constraints:
                v, target = int(frm[i]), np.array([u])
                free = np.flatnonzero(to < 0)
                blocked = free[~self._clear(i, v, target, free, frm, frm)[0]] if free.size else free
                if not self._push(i, v, target, blocked, frm, to):
                    return None
            for i in order:
                if to[i] < 0 and not self._pibt(int(i), frm, to):
                    return None
        except _Budget:
            return None
        return to

    def _push(self, i: int, v: int, target: np.ndarray, blocked: np.ndarray, frm: np.ndarray,
              to: np.ndarray) -> bool:
        """Drone i, assigned v -> ``target`` (1,), makes each of the ``blocked`` drones (unassigned when the move
        was chosen, and conflicting with it if they stayed) move first (recursively). On failure the caller
        restores ``to``.
        """
        for k in blocked:
            if to[k] >= 0:                          # moved by an earlier blocker's recursion: still compatible?
                if not self._clear(i, v, target, np.array([k]), to, frm)[0, 0]:
                    return False
            elif not self._pibt(int(k), frm, to):
                return False
        return True

    def _pibt(self, i: int, frm: np.ndarray, to: np.ndarray) -> bool:
        self.calls += 1
        if self.calls > self.calls_per_successor:
            raise _Budget
        v = int(frm[i])
        cands = self.candidates(i, v)
        assigned = np.flatnonzero(to >= 0)
        if assigned.size:
            cands = cands[self._clear(i, v, cands, assigned, to, frm).all(axis=1)]
        free = np.flatnonzero(to < 0)
        free = free[free != i]
        blocking = self._clear(i, v, cands, free, frm, frm) if free.size else np.ones((len(cands), 0), bool)
        for c, u in enumerate(cands):
            saved = to.copy()
            to[i] = int(u)
            if self._push(i, v, cands[c:c + 1], free[~blocking[c]], frm, to):
                return True
            to[:] = saved
        return False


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
        return MapfResult(path[::-1], 'found', nodes)
    if not stack:
        return MapfResult(None, 'no_plan', nodes, 'the search exhausted every configuration reachable on the roadmap')
    if nodes >= max_nodes:
        return MapfResult(None, 'budget', nodes, f'no plan within {max_nodes} search nodes')
    return MapfResult(None, 'budget', nodes, f'no plan within {max_successors} successor generations')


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
