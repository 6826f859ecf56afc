"""The coordination layer above the MPC: stall detection, joint discrete plans, and flying them.

- :mod:`.settings`: the scenario's ``coordination:`` section;
- :mod:`.roadmap`: the lattice over the admissible centres the plans are made on;
- :mod:`.lacam`: LaCAM over PIBT for drones larger than the lattice step (complete on the roadmap);
- :mod:`.schedule`: a plan flown on one clock, as goals for the MPC;
- :mod:`.layer`: :class:`~.layer.CoordinatedController`, the :class:`~..controller.Controller` that runs them.
"""
