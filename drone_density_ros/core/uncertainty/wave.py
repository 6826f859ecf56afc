"""How one drone's perturbation spreads through the swarm (the paper's Section 6 "wave-like delay spreading").

:func:`perturbation_response` flies a scenario twice with the same controller, bounds and odometry noise:
once with ``disturbance: pulse`` (one drone pushed back along its path at the full bound W for a while),
once with ``disturbance: none``. Everything that differs between the two runs is caused by the pulse. Per
drone j:

- ``hops``: its distance from the pulsed drone in the swap's conflict graph (an edge where two straight
  start-to-goal paths come within r_i + r_j, :func:`..bounds.conflict_graph` over the whole swap); None when
  not connected;
- ``onset_s``: the first time its true position differs from the unperturbed run's by more than
  ``onset_m`` (1 cm): when the wave reaches it; None if it never does;
- ``delay_s``: its arrival time (:func:`drone_arrivals`) in the pulsed run minus the unperturbed one.

The wave's speed is read from onset against hops (hops per second), its decay from delay against hops.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from ..bounds import conflict_graph

__all__ = ['perturbation_response', 'hop_distances', 'drone_arrivals', 'ONSET_M']

ONSET_M = 0.01
"""A drone is reached by the wave when it is this far [m] from where it was without the pulse."""


def drone_arrivals(goal_distance_m: np.ndarray, tolerance_m: float, dt: float) -> list:
    """Per drone the time [s] from which its distance to the goal (``goal_distance_m`` (T+1, N), one row per
    tick) stays within ``tolerance_m`` to the end of the run; None for a drone outside at the end.
    """
    d = np.asarray(goal_distance_m, float)
    out = []
    for j in range(d.shape[1]):
        outside = np.flatnonzero(d[:, j] > tolerance_m)
        if outside.size and outside[-1] == len(d) - 1:
            out.append(None)
        else:
            out.append(float((outside[-1] + 1) * dt) if outside.size else 0.0)
    return out


def hop_distances(scenario, source: int) -> list:
    """Hops from drone ``source`` in the swap's conflict graph (module docstring); None where not connected."""
    sc = scenario
    travel = float(np.linalg.norm(sc.goals - sc.starts, axis=1).max(initial=0.0))
    horizon = max(1, math.ceil(travel / (sc.v_max * sc.dt)) + 1)        # the whole path is within reach
    adj = conflict_graph(sc.starts, sc.goals, sc.radii, sc.v_max, horizon, sc.dt)
    hops: list = [None] * sc.n
    hops[source] = 0
    queue = deque([source])
    while queue:
        i = queue.popleft()
        for j in np.flatnonzero(adj[i]):
            if hops[j] is None:
                hops[j] = hops[i] + 1
                queue.append(int(j))
    return hops


def perturbation_response(scenario, onset_m: float = ONSET_M) -> dict:
    """The pulsed and the unperturbed run of ``scenario`` (its ``uncertainty.disturbance`` must be ``pulse``) and
    the wave per drone (module docstring): ``{'pulsed': RunResult, 'unperturbed': RunResult, 'hops', 'onset_s',
    'delay_s'}``.
    """
    from ..engine import simulate

    u = scenario.uncertainty
    if u.disturbance != 'pulse':
        raise ValueError(f"uncertainty.disturbance: the perturbation response needs 'pulse', got {u.disturbance!r}")
    pulsed = simulate(scenario)
    quiet = simulate(dataclasses.replace(scenario, uncertainty=dataclasses.replace(u, disturbance='none')))
    steps = min(len(pulsed.states), len(quiet.states))
    gap = np.linalg.norm(pulsed.states[:steps, :, :3] - quiet.states[:steps, :, :3], axis=-1)    # (T, N)
    onset = [float(np.argmax(gap[:, j] > onset_m) * scenario.dt) if (gap[:, j] > onset_m).any() else None
             for j in range(scenario.n)]
    a, b = pulsed.uncertainty['drone_arrival_s'], quiet.uncertainty['drone_arrival_s']
    delay = [None if x is None or y is None else x - y for x, y in zip(a, b)]
    return {'pulsed': pulsed, 'unperturbed': quiet, 'hops': hop_distances(scenario, u.pulse_drone),
            'onset_s': onset, 'delay_s': delay}
