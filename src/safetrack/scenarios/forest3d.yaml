name: forest3d
description: "A quadrotor-like double integrator in R³ (2 m/s, 4 m/s²) through a forest of trees and floating boxes, sensed by a 3-D range sensor, mapped into voxels and replanned by 3-D A* (the moving governor; K by LQR, P from Q; the paper's governor with --method pbf)"
robot:
  model: lti
  # x = [x, ẋ, y, ẏ, z, ż], u = acceleration, y = position: all three outputs constrained
  A: [[0, 1, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]]
  B: [[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1]]
  C: [[1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 1, 0]]
  n_constrained: 3
  footprint_radius: 0.2
  # A quadrotor's translational limits: top speed and the thrust left over hovering.
  max_speed: 2.0
  max_acceleration: 4.0
controller:
  K: lqr
  lqr:
    state_weight: [[4, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 4, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 4, 0], [0, 0, 0, 0, 0, 1]]
    input_weight: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
  P: lyapunov
  Q: [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]
safety: {method: moving-governor}   # --method pbf: the paper's governor (k_g = 2 before)
sensing:
  type: range3d
  sensing_range: 12.0
  n_azimuth: 96
  n_elevation: 24
  trusted_range: 2.5   # gap margin 2R·sin θ = 0.35 m for this grid: every obstacle here is thicker
  scan_every: 5        # a scan every 0.05 s (20 Hz)
mapping: {resolution: 0.25, inflation: 0.3}
planner: {type: astar, replan_period: 1.0}
world:
  cylinders:   # trees: trunks 0.6-0.84 m thick, 5 m tall
    - {center: [2.5, -3.32], radius: 0.4, z: [0.0, 5.0]}
    - {center: [3.1, -1.29], radius: 0.35, z: [0.0, 5.0]}
    - {center: [2.97, 0.99], radius: 0.39, z: [0.0, 5.0]}
    - {center: [5.14, -3.13], radius: 0.36, z: [0.0, 5.0]}
    - {center: [5.52, -0.7], radius: 0.39, z: [0.0, 5.0]}
    - {center: [6.15, 1.14], radius: 0.38, z: [0.0, 5.0]}
    - {center: [8.44, -3.25], radius: 0.3, z: [0.0, 5.0]}
    - {center: [8.77, -1.04], radius: 0.34, z: [0.0, 5.0]}
    - {center: [8.67, 1.5], radius: 0.36, z: [0.0, 5.0]}
    - {center: [11.13, -3.56], radius: 0.38, z: [0.0, 5.0]}
    - {center: [10.65, -1.29], radius: 0.38, z: [0.0, 5.0]}
    - {center: [11.32, 1.05], radius: 0.38, z: [0.0, 5.0]}
    - {center: [13.16, -2.71], radius: 0.39, z: [0.0, 5.0]}
    - {center: [13.06, -0.4], radius: 0.38, z: [0.0, 5.0]}
    - {center: [13.62, 1.78], radius: 0.35, z: [0.0, 5.0]}
    - {center: [16.31, -2.55], radius: 0.31, z: [0.0, 5.0]}
    - {center: [16.42, -0.93], radius: 0.36, z: [0.0, 5.0]}
    - {center: [15.58, 1.64], radius: 0.34, z: [0.0, 5.0]}
  boxes:       # floating crates, some turned about z
    - {center: [15.32, -1.12, 2.67], size: [0.94, 1.07, 0.82], rpy_deg: [0, 0, 10.8]}
    - {center: [13.71, 1.26, 2.68], size: [1.25, 0.82, 1.21], rpy_deg: [0, 0, 10.1]}
    - {center: [16.54, 0.62, 2.73], size: [1.28, 1.17, 1.17], rpy_deg: [0, 0, 3.2]}
    - {center: [8.8, -2.08, 2.23], size: [0.83, 1.22, 0.78], rpy_deg: [0, 0, 17.8]}
    - {center: [10.41, 1.75, 3.16], size: [1.12, 0.83, 1.03], rpy_deg: [0, 0, 42.4]}
    - {center: [10.0, 0.0, -0.5], size: [30.0, 12.0, 1.0]}   # the ground
  bounds: [-2, -5, 0, 22, 5, 5]
start: [0.0, 0.0, 1.5]
goal: [20.0, 0.0, 1.5]
simulation:
  dt: 0.01
  t_max: 120.0
  substeps: 4
  snapshot_time: 8.0
