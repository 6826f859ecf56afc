name: cube8_random_n8_wind
description: >-
  Eight r = 0.5 m drones between random starts and goals in [0,8]^3 under issue 18's bounds: gusts up to
  0.5 m/s^2, odometry with 2 cm / 5 cm/s errors, 50 ms old, commands computed 50 ms ahead. The robust
  controller (default) keeps every pair r_i + r_j apart for any realisation within these bounds; set
  robust: false to fly the MPC on the estimates as if they were exact.
domain: {type: cube, side: 8.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 8, radius: 0.5, generator: random, seed: 3}
mpc: {horizon: 5}
run: {time_limit_s: 60.0}
uncertainty:
  accel_disturbance_max: 0.5
  position_noise_m: 0.02
  velocity_noise_mps: 0.05
  odom_latency_max_s: 0.05
  command_latency_max_s: 0.05
  seed: 1
