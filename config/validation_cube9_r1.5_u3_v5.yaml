# Validation configuration of Section 5.3.2 / Figure 7b: [0,9]^3, r = 1.5 m, U = 3 m/s^2, V = 5 m/s, H = 5, N = 2 antipodal (Qp = 5 I, R = 0.8 I as in the authors' runs).
name: cube9_r1.5_u3_v5_n2
description: 'Validation configuration of Section 5.3.2 / Figure 7b: [0,9]^3, r =
  1.5 m, U = 3 m/s^2, V = 5 m/s, H = 5, N = 2 antipodal (Qp = 5 I, R = 0.8 I as in
  the authors'' runs).'
domain: {type: cube, side: 9.0}
v_max: 5.0
u_max: 3.0
dt: 0.1
drones: {count: 2, radius: 1.5, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 5.0, q_velocity: 1.0, r_input: 0.8, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
