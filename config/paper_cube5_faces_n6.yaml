# Six drones at the face centres of [0,5]^3 swapping with the opposite face (the paper's 6DronesHorizon4 set-up, moved inward so every safety ball lies inside the cube).
name: cube5_faces_n6
description: Six drones at the face centres of [0,5]^3 swapping with the opposite
  face (the paper's 6DronesHorizon4 set-up, moved inward so every safety ball lies
  inside the cube).
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones:
- radius: 1.0
  start: [1.0, 2.5, 2.5]
  goal: [4.0, 2.5, 2.5]
- radius: 1.0
  start: [4.0, 2.5, 2.5]
  goal: [1.0, 2.5, 2.5]
- radius: 1.0
  start: [2.5, 1.0, 2.5]
  goal: [2.5, 4.0, 2.5]
- radius: 1.0
  start: [2.5, 4.0, 2.5]
  goal: [2.5, 1.0, 2.5]
- radius: 1.0
  start: [2.5, 2.5, 1.0]
  goal: [2.5, 2.5, 4.0]
- radius: 1.0
  start: [2.5, 2.5, 4.0]
  goal: [2.5, 2.5, 1.0]
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
