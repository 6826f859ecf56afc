# The spherical domain of radius 3.1 m of Section 5.3.1 (|Omega| = 124.8 m^3): r = 1 m, V = 2.5 m/s, U = 3 m/s^2, N = 6, antipodal.
name: sphere3.1_antipodal_n6
description: 'The spherical domain of radius 3.1 m of Section 5.3.1 (|Omega| = 124.8
  m^3): r = 1 m, V = 2.5 m/s, U = 3 m/s^2, N = 6, antipodal.'
domain:
  type: sphere
  radius: 3.1
  centre: [0.0, 0.0, 0.0]
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 6, radius: 1.0, generator: antipodal, seed: 0}
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
