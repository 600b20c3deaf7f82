site_name: safetrack
site_description: Provably safe output tracking and navigation with locally sensed constraints
docs_dir: docs
strict: true
exclude_docs: |
  hooks.py
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
            heading_level: 3
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
nav:
  - Getting started: index.md
  - Command line and outputs: usage.md
  - Scenarios:
      - Writing a scenario: scenarios.md
      - Scenario reference: reference/scenario.md
  - Library: library.md
  - How it works: how_it_works.md
  - Safety arguments:
      - The moving governor: moving_governor.md
      - The differential drive: diffdrive.md
      - The lidar estimate: lidar_estimate.md
      - Moving obstacles: moving_obstacles.md
      - The real-robot profile: realistic.md
      - Robustness: robustness.md
      - Robustness (moving governor): robustness_moving.md
      - Robustness results: robustness_results.md
  - Evidence:
      - Other robots and 3-D worlds: robots.md
      - A real robot's terms: real_robot.md
      - Moving obstacles, measured: dynamic_worlds.md
      - ROS 2 and MuJoCo: ros2_mujoco.md
      - "Campaigns: audit, bench, BARN": campaigns.md
      - Design choices and benchmarks: design.md
  - API reference: reference/api.md
