# Validation configuration of Section 5.3.2 / Figure 7a: [0,8]^3, r = 1 m, U = 3 m/s^2, V = 2.5 m/s, H = 5, N = 25 antipodal.
name: cube8_u3_v2.5_n25
description: 'Validation configuration of Section 5.3.2 / Figure 7a: [0,8]^3, r =
  1 m, U = 3 m/s^2, V = 2.5 m/s, H = 5, N = 25 antipodal.'
domain: {type: cube, side: 8.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 25, radius: 1.0, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
