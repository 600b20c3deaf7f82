"""Files at the edge: run outputs (summary.json, trajectory.npz), figures, MCAP and ROS 2
records, bag replay and the YAML reader."""
