# [0,5]^3 example of Section 5 with N = 4: r = 1 m, V = 2.5 m/s, U = 3 m/s^2, H = 5, antipodal.
name: cube5_antipodal_n4
description: '[0,5]^3 example of Section 5 with N = 4: r = 1 m, V = 2.5 m/s, U = 3
  m/s^2, H = 5, antipodal.'
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 4, radius: 1.0, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
