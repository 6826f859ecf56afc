# Issue 16's ROS-graph case: 100 drones at the density of the N = 25 benchmark ([0,8]^3), r = 1 m, V = 2.5 m/s,
# U = 3 m/s^2, H = 5, random start and goal positions (the `bench --scaling 100` scenario, `cli/scaling.py`).
name: scale_random_n100
description: 'Scale case: N = 100 random in [0,12.7]^3 (the density of the N = 25 benchmark), r = 1 m, V = 2.5 m/s,
  U = 3 m/s^2, H = 5.'
domain: {type: cube, side: 12.7}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones: {count: 100, radius: 1.0, generator: random, seed: 0}
mpc: {horizon: 5, solver: fast}
run: {time_limit_s: 60.0}
