# Six drones at the face centres of [0,5]^3 swapping with the opposite face (the paper's 6DronesHorizon4 set-up, moved inward so every safety ball lies inside the cube, with the controller's 3.75 mm continuous-time airspace margin and some to spare: 1 cm).
name: cube5_faces_n6
description: Six drones at the face centres of [0,5]^3 swapping with the opposite
  face (the paper's 6DronesHorizon4 set-up, moved inward so every safety ball lies
  inside the cube, 1 cm from its faces).
domain: {type: cube, side: 5.0}
v_max: 2.5
u_max: 3.0
dt: 0.1
drones:
- radius: 1.0
  start: [1.01, 2.5, 2.5]
  goal: [3.99, 2.5, 2.5]
- radius: 1.0
  start: [3.99, 2.5, 2.5]
  goal: [1.01, 2.5, 2.5]
- radius: 1.0
  start: [2.5, 1.01, 2.5]
  goal: [2.5, 3.99, 2.5]
- radius: 1.0
  start: [2.5, 3.99, 2.5]
  goal: [2.5, 1.01, 2.5]
- radius: 1.0
  start: [2.5, 2.5, 1.01]
  goal: [2.5, 2.5, 3.99]
- radius: 1.0
  start: [2.5, 2.5, 3.99]
  goal: [2.5, 2.5, 1.01]
mpc: {horizon: 5, q_position: 6.0, q_velocity: 1.0, r_input: 1.0, solver: fast, terminal: none}
run: {time_limit_s: 60.0, goal_tolerance_m: 0.1}
