# [0,5]^3, r = 1 m, V = 2.5 m/s, U = 3 m/s^2, N = 8 antipodal at H = 10: the MPC alone deadlocks (21.9 s);
# with the coordination layer (a joint plan on a lattice, flown on one clock) the swap arrives.
name: cube5_antipodal_n8_coordinated
description: '[0,5]^3 example of Section 5 with N = 8 at H = 10, with the coordination layer: the MPC alone
  deadlocks, the layer''s joint plan brings every drone to its goal.'
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 8, radius: 1.0, generator: antipodal, seed: 0}
mpc: {horizon: 10, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
coordination: {method: mapf}
