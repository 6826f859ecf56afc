# Validation configuration of Section 5.3.2 / Figure 7b: [0,9]^3, r = 2 m, U = 1 m/s^2, V = 2.5 m/s, H = 5, N = 2 antipodal (Qp = 1 I, R = 1 I as in the authors' runs).
name: cube9_r2_u1_v2.5_n2
description: 'Validation configuration of Section 5.3.2 / Figure 7b: [0,9]^3, r =
  2 m, U = 1 m/s^2, V = 2.5 m/s, H = 5, N = 2 antipodal (Qp = 1 I, R = 1 I as in the
  authors'' runs).'
domain: {type: cube, side: 9.0}
v_max: 2.5
u_max: 1.0
dt: 0.1
drones: {count: 2, radius: 2.0, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 1.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
