name: fig4
description: "Fig. 4 of the paper: unknown world of non-convex obstacles, lidar, occupancy grid, A* replanning (moving governor; --method pbf for the paper's)"
robot:
  model: omni
  max_speed: 2.0          # m/s
  max_acceleration: 4.0   # m/s², about 0.4 g
# The moving governor (docs/moving_governor.md); `safetrack run --method pbf` runs the paper's
# governor (l = 1.001, k_g = 1 are its defaults) on the same robot.
safety: {method: moving-governor}
sensing:
  type: lidar
  sensing_range: 25.0
  n_beams: 360
  fov_deg: 360
  gap_margin: true      # covers what can hide between beams (docs/how_it_works.md: sensing an unknown world)
  trusted_range: 8.0
  # The world assumption of the certified estimate (docs/lidar_estimate.md), checked against
  # the world at the start: the zig-zag's 45° tips and its 1.06 m width are the least here.
  min_corner_deg: 45
  min_obstacle_width: 1.0
mapping: {resolution: 0.5, inflation: 0.5}
planner: {type: astar, replan_period: 1.0}
world:
  polygons:
    # a U-shaped trap opening towards the start
    - [[8, 6], [16, 6], [16, 14], [8, 14], [8, 12.5], [14.5, 12.5], [14.5, 7.5], [8, 7.5]]
    # an L-shaped wall
    - [[20, 0], [22, 0], [22, 16], [28, 16], [28, 18], [20, 18]]
    # a zig-zag wall
    - [[26, 22], [30, 26], [34, 22], [38, 26], [38, 27.5], [34, 23.5], [30, 27.5], [26, 23.5]]
    # a comb
    - [[30, 4], [40, 4], [40, 14], [38.5, 14], [38.5, 6], [36, 6], [36, 12], [34.5, 12], [34.5, 6], [32, 6], [32, 12], [30, 12]]
    # a hooked block
    - [[4, 18], [12, 18], [12, 26], [10, 26], [10, 20], [4, 20]]
  circles:
    - {center: [5.0, 10.0], radius: 1.2}
    - {center: [17.5, 22.0], radius: 1.5}
    - {center: [25.0, 8.0], radius: 1.4}
    - {center: [27.0, 12.0], radius: 1.0}
    - {center: [42.0, 18.0], radius: 1.5}
  bounds: [-2.0, -2.0, 46.0, 32.0]
start: [2.0, 2.0, 0.0]
goal: [42.0, 28.0, 0.0]
simulation:
  dt: 0.01
  t_max: 300.0
  substeps: 4
  snapshot_time: 12.0
