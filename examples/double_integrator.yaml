# Your own LTI system: a planar double integrator with drag, K by LQR, P from Q = I.
name: double-integrator
description: "planar double integrator with drag, LQR gain, non-convex polygon obstacle"
robot:
  model: lti
  A: [[0, 1, 0, 0], [0, -0.5, 0, 0], [0, 0, 0, 1], [0, 0, 0, -0.5]]
  B: [[0, 0], [1, 0], [0, 0], [0, 1]]
  C: [[1, 0, 0, 0], [0, 0, 1, 0]]
controller:
  K: lqr
  lqr:
    state_weight: [[4, 0, 0, 0], [0, 1, 0, 0], [0, 0, 4, 0], [0, 0, 0, 1]]
    input_weight: [[1, 0], [0, 1]]
  P: lyapunov          # solved from Q below
  Q: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
safety: {method: pbf, l: 1.001, k_g: 1.0}
sensing: {type: exact, sensing_range: 10.0}
world:
  circles:
    - {center: [6.0, -1.5], radius: 1.0}
  polygons:
    # an L-shaped (non-convex) wall
    - [[2, 1], [4, 1], [4, 5], [3, 5], [3, 2], [2, 2]]
  bounds: [-1, -4, 10, 7]
start: [0.0, 0.0]
path: [[0, 0], [5, 0], [8, 3], [8, 6]]
simulation: {dt: 0.01, t_max: 90.0}
