"""The composed graph's simulators on one physics timer: every drone's step in one vectorised ``plant.step``.

In ``swarm --composed`` each ``drone_sim`` node had its own real-time physics timer: at N = 25 and 50 Hz
odometry that is 1250 calls a second, each integrating one 6-vector with numpy (about 30 us of numpy
overhead for 1 us of arithmetic), 19 % of the one executor's time (measured 2026-12-24), which the
controller's tick then waited for. :class:`DroneGroup` cancels those timers and steps the drones from one:
per physics step it takes each drone's input in force (:meth:`.drone_sim.DroneSim.physics_input`: the same
command queue, braking timeouts and counts), integrates all that have one with one
:meth:`..core.dynamics.DoubleIntegrator.step` over the rows, brakes the others one by one
(:func:`..core.prediction.brake_straight`, as each drone does), and hands every drone its state to publish
(:meth:`.drone_sim.DroneSim.take_step`). Each drone keeps its node, namespace, topics, TF frame,
subscriptions and diagnostics: only who calls the integration changed.

The same numbers as each drone alone: ``plant.step`` is row by row (the 2-norms are reductions over each
row's three components, the rest elementwise), so row i of the stacked step is bit for bit drone i's own
step (``test/test_drone_group.py`` checks it on random and clamped inputs, and the graph with the group
against the drones' own timers). Drones that step differently -- setpoint drones (their commands' pieces
within a step) and drones in a scenario's wind -- keep their own timers, as do drones whose physics step or
limits differ from the first's, or whose clocks disagree (a drone whose state is not at the group's time is
stepped by its own :meth:`~.drone_sim.DroneSim.on_physics` that call).
"""

from __future__ import annotations

import numpy as np

__all__ = ['DroneGroup']


class DroneGroup:
    """The physics of ``drones`` (real-time :class:`.drone_sim.DroneSim` nodes of one process) on one timer.

    Parameters
    ----------
    drones : list of DroneSim
        The composed simulators; those that cannot join (module docstring) keep their own timers.
    """

    def __init__(self, drones):
        joinable = [d for d in drones if d.physics_timer is not None and not d.steps_alone]
        first = joinable[0] if joinable else None
        self.members = [d for d in joinable if d.physics_ns == first.physics_ns and d.plant == first.plant]
        self.timer = None
        if len(self.members) < 2:
            self.members = []
            return
        for d in self.members:
            d.physics_timer.cancel()
            d.destroy_timer(d.physics_timer)
            d.physics_timer = None
        self.plant, self.physics_ns = first.plant, first.physics_ns
        self.timer = first.create_timer(first.plant.dt, self.on_physics)   # destroyed with the first member's node

    def on_physics(self) -> None:
        """Every whole physics step up to now, for every member (:meth:`.drone_sim.DroneSim.on_physics`, stacked)."""
        now = self.members[0].sync_physics_clock()
        for d in self.members[1:]:
            d.sync_physics_clock()
        t = self.members[0].t_state
        together = [d for d in self.members if d.t_state == t]
        for d in self.members:
            if d.t_state != t:
                d.on_physics()
        while together and t + self.physics_ns <= now:
            inputs = [d.physics_input() for d in together]
            moving = [k for k, u in enumerate(inputs) if u is not None]
            if moving:
                states, u_over, v_over = self.plant.step(np.array([together[k].state for k in moving]),
                                                         np.array([inputs[k] for k in moving]))
            for k, d in enumerate(together):
                if inputs[k] is None:
                    d._brake(self.plant)
                    d.take_step(d.state, False, False)
            for row, k in enumerate(moving):
                together[k].take_step(states[row], bool(u_over[row]), bool(v_over[row]))
            t += self.physics_ns
