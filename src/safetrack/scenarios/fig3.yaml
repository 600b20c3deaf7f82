name: fig3
description: "Fig. 3 of the paper: omnidirectional robot, known circular obstacles, a given reference path"
robot:
  model: omni
safety:                # the paper's governor and its §6 constants
  method: pbf
  l: 1.001
  k_g: 1.0
sensing: {type: exact, sensing_range: 25.0}
world:
  circles:
    - {center: [5.0, 1.5], radius: 1.5}
    - {center: [10.0, -2.0], radius: 2.0}
    - {center: [14.0, 3.0], radius: 1.8}
    - {center: [20.0, 0.0], radius: 2.5}
    - {center: [26.0, 4.0], radius: 2.0}
    - {center: [24.0, -4.0], radius: 1.5}
    - {center: [2.0, -3.5], radius: 1.2}
    - {center: [17.0, 6.5], radius: 1.5}
  bounds: [-2.0, -7.0, 32.0, 9.0]
start: [0.0, 0.0, 0.0]
path:
  - [0.0, 0.0, 0.0]
  - [5.0, -1.5, 0.0]
  - [10.0, 1.5, 0.0]
  - [16.0, 0.0, 0.0]
  - [17.5, 3.8, 0.0]
  - [22.0, 3.2, 0.0]
  - [24.5, 0.5, 0.0]
  - [30.0, 0.0, 0.0]
simulation:
  dt: 0.01
  t_max: 120.0
  substeps: 4
  snapshot_time: 15.0
