# The paper's [0,5]^3 example (Section 5): r = 1 m, V = 2.5 m/s, U = 3 m/s^2, N = 6, H = 5, antipodal swap,
# with the coordination layer, which stays out of the way unless the swarm stalls (the MPC alone resolves this
# swap for plan-following drones, and the layer never plans there; for setpoint drones, whose certificates need
# 0.22 m of room per pair, the MPC alone jams and the layer's plan brings them home). The MPC alone:
# config/paper_cube5_n6.yaml.
name: cube5_antipodal_n6
description: 'The paper''s [0,5]^3 example (Section 5): r = 1 m, V = 2.5 m/s, U =
  3 m/s^2, N = 6, H = 5, antipodal swap, with the coordination layer (engaged on a stall).'
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 6, radius: 1.0, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
# behind_factor 0: the layer plans on a stall only, not when the swarm's pace would miss the time limit (the layer's
# default, 1, plans here at 4.9 s and the drones arrive at 19.4 s instead of 25.7 s; but `make run` is lock-step,
# where the plan is made inside a tick, and a tick of more than about 3 s of wall time -- this search under load --
# is taken by the monitor for a lost coordinator).
coordination: {method: mapf, behind_factor: 0}
