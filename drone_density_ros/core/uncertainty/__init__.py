"""Bounded uncertainty in the loop (the paper's Section 6): wind, noisy, late and lost odometry, and the robust controller.

- :mod:`.settings`: the scenario's ``uncertainty:`` section (default none: today's closed loop, bit for bit).
- :mod:`.world`: the seeded processes the headless engine's plant applies (gusts, odometry noise, age, loss).
- :mod:`.tube`: how far a drone can be from its nominal plan under the bounds (the derivation of the guarantee).
- :mod:`.robust`: the controller that plans a nominal swarm with radii grown by that tube and feeds the
  deviation back, so the true drones keep r_i + r_j apart in continuous time for every realisation.
"""
