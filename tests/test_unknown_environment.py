"""The paper's real setting (§6, Fig. 4): lidar, occupancy grid, A* replanning."""

import json

import numpy as np
import pytest
from conftest import SHARED, requires_shared

from safetrack.campaigns.barn import barn_scenario, barn_verdict
from safetrack.cli import main
from safetrack.config import build, load_builtin, parse_scenario
from safetrack.simulator import simulate


@pytest.fixture(scope="module")
def fig4_run():
    loop, x0 = build(load_builtin("fig4"))
    return loop, simulate(loop, x0)


def test_fig4_reaches_goal_without_collision(fig4_run):
    _, result = fig4_run
    tr = result.trajectory
    assert result.reached_goal
    assert np.all(tr["delta_e"] >= 0)
    assert np.all(tr["true_clearance"] >= 0)
    assert result.extras["replans"] > 10  # the map grew and the path was replanned
    assert result.arrays["map_state"].max() == 1


def test_fig4_starts_with_unknown_map(fig4_run):
    _, result = fig4_run
    first_plan_end = result.arrays["plan_starts"][1]
    first = result.arrays["plan_points"][:first_plan_end]
    # The first plan, made before anything was sensed far away, is nearly a straight line.
    assert len(first) <= 6


def test_safety_does_not_depend_on_the_planner():
    """A fixed reference straight through an obstacle that no map has seen: no collision."""
    scenario = parse_scenario(
        {
            "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True},
            "world": {"polygons": [[[6, -3], [7, -3], [7, 3], [6, 3]]]},
            "start": [0, 0, 0],
            "path": [[0, 0, 0], [12, 0, 0]],
            "simulation": {"t_max": 30.0},
        }
    )
    result = simulate(*build(scenario))
    tr = result.trajectory
    assert not result.reached_goal
    assert np.all(tr["true_clearance"] >= 0)
    assert np.all(tr["delta_e"] >= 0)
    assert tr["y"][-1, 0] < 6.0  # it stopped in front of the wall


@requires_shared
def test_barn_world_0_run():
    world = SHARED / "data/barn/world_0.world"
    loop, x0 = build(barn_scenario(world))
    result = simulate(loop, x0)
    summary = result.summary()
    verdict = barn_verdict(world, summary)
    assert verdict["outcome"] == "reached"
    assert summary["collisions"] == 0
    assert 0 < verdict["score"] <= 0.5
    assert summary["time_to_goal"] < 100


@requires_shared
def test_cli_world_option(tmp_path, capsys):
    world = SHARED / "data/barn/world_1.world"
    assert main(["run", "--world", str(world), "--out", str(tmp_path), "--no-figure"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["barn"]["outcome"] == "reached"
    assert "BARN outcome" in capsys.readouterr().out


@requires_shared
def test_cli_world_without_path_file_says_so(tmp_path, capsys):
    copy = tmp_path / "my_world.world"
    copy.write_text((SHARED / "data/barn/world_2.world").read_text())
    assert main(["run", "--world", str(copy), "--out", str(tmp_path / "o"), "--no-figure"]) == 0
    out = capsys.readouterr().out
    assert "straight start-goal distance" in out
    summary = json.loads((tmp_path / "o/summary.json").read_text())
    assert summary["barn"]["reference_path"] == "straight-line"


def test_map_file_in_scenario(tmp_path):
    (tmp_path / "grid.map").write_text(
        "type octile\nheight 6\nwidth 10\nmap\n"
        "..........\n..........\n....@@....\n....@@....\n..........\n..........\n"
    )
    (tmp_path / "s.yaml").write_text(
        "world: {file: grid.map, resolution: 1.0}\n"
        "sensing: {type: lidar, gap_margin: true}\nplanner: {type: astar}\n"
        "start: [1.5, 2.5, 0]\ngoal: [8.5, 2.5, 0]\nsimulation: {t_max: 40}\n"
    )
    from safetrack.config import load_scenario

    result = simulate(*build(load_scenario(tmp_path / "s.yaml")))
    assert result.reached_goal
    assert np.all(result.trajectory["true_clearance"] >= 0)


def _walled_in_goal(**planner):
    return parse_scenario(
        {
            "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True},
            # A closed room round the goal: four walls 1.5 m thick, overlapping at the corners.
            "world": {
                "polygons": [
                    [[5, -4], [13, -4], [13, -2.5], [5, -2.5]],
                    [[5, 2.5], [13, 2.5], [13, 4], [5, 4]],
                    [[5, -4], [6.5, -4], [6.5, 4], [5, 4]],
                    [[11.5, -4], [13, -4], [13, 4], [11.5, 4]],
                ]
            },
            "start": [0, 0, 0],
            "goal": [9, 0, 0],
            "planner": {"type": "astar", **planner},
            "safety": {"method": "moving-governor"},
            "robot": {"max_speed": 2.0, "max_acceleration": 4.0},
            "simulation": {"t_max": 40.0},
        }
    )


def test_a_run_whose_goal_is_walled_in_ends_map_blocked_once_the_robot_rests():
    result = simulate(*build(_walled_in_goal()))
    tr = result.trajectory
    assert result.outcome == "map-blocked"
    assert tr["t"][-1] < 15.0  # not the 40 s limit
    assert np.all(tr["true_clearance"] >= 0)
    # The last sample is the robot at rest (or 5 s after the goal was lost).
    speed = np.linalg.norm(np.diff(tr["y"][-3:, :2], axis=0), axis=1) / np.diff(tr["t"][-3:])
    assert speed[-1] < 0.05
    held = simulate(*build(_walled_in_goal(end_when_unreachable=False)))
    assert held.outcome == "map-blocked"
    assert held.trajectory["t"][-1] == pytest.approx(40.0)
    n = len(tr["t"])
    np.testing.assert_array_equal(held.trajectory["x"][:n], tr["x"])  # the same run up to there
