"""Shorter plans from the same search: a plan of :mod:`.lacam` made straighter and shorter in time, every move still valid.

A plan is a sequence of configurations x (T+1, N, 3) [m; world] whose moves obey the move rule of :mod:`.lacam`
(:func:`.lacam.joint_moves_valid`: flown in lock-step, all drones along straight segments in the same time, every
pair keeps min(need_ij, its distance at the start of the move); when both move, also one after the other in some
order, or their segments need_ij apart). LaCAM's plans obey it but are long: PIBT moves every drone that can move
toward its goal, and in a jammed swarm they wander (the [0,5]^3 N = 8 swap at H = 2, r = 1 m: 90 moves in which the
drones fly 55-94 m each between starts and goals 2-4 m apart). Two transformations shorten them, each accepting a
change only when every move it creates obeys the same rule, checked exactly (:func:`.lacam.joint_moves_valid`):

- :func:`straighten` (spatial): one drone's positions over the steps a..b replaced by the straight segment from its
  position at a to its position at b, flown at constant speed over those steps, the other drones' moves unchanged;
- :func:`shortcut` (temporal): configurations dropped where the direct joint move obeys the rule.

**Guarantee.** Every move of the result obeys the move rule, so the guarantee of :mod:`.lacam` (a plan flown in
lock-step keeps every pair min(need_ij, its distance at the start) apart, in continuous time) holds for it; the
first and last configurations are unchanged. Positions off the lattice lie on straight segments between admissible
centres, so they are admissible too: the admissible centres are convex for the airspaces there are (box, ball).
Neither transformation makes a drone's path longer (a straight segment is the shortest between its ends; dropping
configurations replaces a polygon by its chord). Plain numpy, deterministic.
"""

from __future__ import annotations

import numpy as np

from .lacam import joint_moves_valid

__all__ = ['shortcut', 'straighten', 'smooth']

SMOOTH_ROUNDS = 4
"""At most this many rounds of straighten-then-shortcut (:func:`smooth`; a round that removes no step ends it)."""


def shortcut(positions: np.ndarray, need: np.ndarray) -> np.ndarray:
    """A plan (T+1, N, 3) [m] with configurations dropped where the direct move stays valid (temporal shortcut).

    From configuration k the move goes on to the farthest m = k+1, k+2, ... such that every move k -> k+1 ...
    k -> m taken straight is valid for every pair (:func:`.lacam.joint_moves_valid`, ``need`` (N, N) [m]); the moves
    of the plan are valid, so m = k+1 always is. A drone then flies straight from its vertex at k to its vertex
    at m, in step with the others, instead of along the lattice and waiting its turn: fewer, straighter steps
    (the drones that moved in different steps move together).
    """
    x = np.asarray(positions, float)
    steps, n = len(x) - 1, x.shape[1]
    if steps < 2 or n < 2:
        return x
    i, j = np.triu_indices(n, 1)
    need_ij = np.asarray(need, float)[i, j]
    keep, k = [0], 0
    while k < steps:
        m = k + 1
        while m < steps and joint_moves_valid(x[k, i], x[m + 1, i], x[k, j], x[m + 1, j], need_ij).all():
            m += 1
        keep.append(m)
        k = m
    return x[keep]


def _chord(x: np.ndarray, drone: int, a: int, b: int) -> np.ndarray:
    """Drone ``drone``'s positions (b - a + 1, 3) [m] on the straight segment from x[a] to x[b], equal steps."""
    f = np.arange(b - a + 1, dtype=float)[:, None] / float(b - a)
    return x[a, drone] + f * (x[b, drone] - x[a, drone])


def straighten(positions: np.ndarray, need: np.ndarray) -> np.ndarray:
    """A plan (T+1, N, 3) [m] in which each drone, in turn, flies straight where the others' moves let it.

    For drone i and a = 0, 1, ...: the farthest b > a + 1 (grown one step at a time, stopping at the first that
    fails) such that drone i flown along the chord from x[a, i] to x[b, i], (b - a) equal pieces over the steps
    a..b, makes every one of those moves valid against every other drone's unchanged move (``need`` (N, N) [m]);
    the chord replaces drone i's positions there and the sweep goes on from b. Drones in index order, one pass.
    A drone that waited at a vertex and then moved spreads its move over the wait; one that wandered flies the
    chord of its wander. The moves that are not changed were valid, and every changed one is checked, so the
    result obeys the move rule (module docstring).
    """
    x = np.array(positions, float)
    steps, n = len(x) - 1, x.shape[1]
    if steps < 2 or n < 2:
        return x
    need = np.asarray(need, float)
    for i in range(n):
        others = np.flatnonzero(np.arange(n) != i)
        need_i = need[i, others][None, :]
        a = 0
        while a < steps - 1:
            best, best_chord = None, None
            for b in range(a + 2, steps + 1):
                chord = _chord(x, i, a, b)
                if not joint_moves_valid(chord[:-1, None, :], chord[1:, None, :], x[a:b, others],
                                         x[a + 1:b + 1, others], need_i).all():
                    break
                best, best_chord = b, chord
            if best is None:
                a += 1
                continue
            x[a:best + 1, i] = best_chord
            a = best
    return x


def smooth(positions: np.ndarray, need: np.ndarray, rounds: int = SMOOTH_ROUNDS) -> np.ndarray:
    """:func:`straighten` then :func:`shortcut`, repeated while a round removes a step (at most ``rounds``).

    Measured on the plan of the [0,5]^3 N = 8 swap at H = 2 (r = 1 m, V = 2.5 m/s, the first plan of the sweep case
    ``hs_cube5_r1_v2.5_u3_n8_h2_s1``): 90 moves, 64.7 s at 0.8 v_max (:func:`.schedule.plan_duration_s`);
    :func:`shortcut` alone 61 moves, 45.4 s; smoothed 48 moves, 31.8 s, the drones' paths 17-43 m instead of 45-63 m.
    """
    x = np.asarray(positions, float)
    for _ in range(max(0, int(rounds))):
        before = len(x)
        x = shortcut(straighten(x, need), need)
        if len(x) >= before:
            break
    return x
