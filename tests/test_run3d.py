"""3-D runs end to end: forest3d, a mesh world from a file, Remark 2 with a free output, the
3-D A* against Dijkstra, and the errors that name the field."""

import itertools
import math

import numpy as np
import pytest
import yaml

from safetrack.config import build, load_builtin, load_scenario, parse_scenario
from safetrack.errors import ScenarioError
from safetrack.planner.astar import HEURISTIC_WEIGHT, astar_voxels
from safetrack.simulator import simulate

trimesh = pytest.importorskip("trimesh", reason="the 3d extra (trimesh) is not installed")
pytest.importorskip("embreex", reason="the 3d extra (embreex) is not installed")


def _assert_safe(result):
    s = result.summary()
    assert s["collisions"] == 0 and s["min_true_clearance"] > 0
    assert np.all(result.trajectory["delta_e"] >= 0), "ΔE < 0 at a sample"
    assert s["invariant_violations"] == 0


def test_forest3d_reaches_its_goal_with_delta_e_nonnegative_at_every_sample():
    """The moving governor in R³ (forest3d's default): every chain certified, inside the
    robot's limits, and faster than the paper's governor on the same forest."""
    loop, x0 = build(load_builtin("forest3d"))
    result = simulate(loop, x0)
    assert result.reached_goal
    _assert_safe(result)
    assert result.trajectory["y"].shape[1] == 3
    assert result.summary()["replans"] > 5
    assert len(result.arrays["voxel_occupied"]) > 100
    tr = result.trajectory
    assert np.all(tr["layer_speed_margin"] >= 0) and np.all(tr["layer_input_margin"] >= 0)
    speeds = np.linalg.norm(np.diff(tr["y"], axis=0), axis=1) / loop.config.dt
    assert speeds.max() <= 2.0 * (1 + 1e-6) and speeds.max() > 1.5
    assert result.time_to_goal < 20.0  # pbf: 34.9 s with k_g = 2


def test_forest3d_with_the_papers_governor():
    data = load_builtin("forest3d").model_dump(mode="json", exclude={"base_dir", "source"})
    data["safety"] = {"method": "pbf", "k_g": 2.0}
    loop, x0 = build(parse_scenario(data))
    result = simulate(loop, x0)
    assert result.reached_goal and result.time_to_goal == pytest.approx(34.88, abs=0.01)
    _assert_safe(result)


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_the_moving_governor_in_3d_stops_short_of_a_wall_in_its_path(speed):
    """A given path straight through a box wall 6 m ahead (nothing replans round it): only the
    stopping certificate keeps the robot off it, at its top speed, checked against the true
    geometry at every sub-step; it drives up to the wall rather than standing off."""
    robot = {**_double_integrator(3), "max_speed": speed, "max_acceleration": 4.0}
    scenario = {
        "name": "wall3d",
        "robot": robot,
        "controller": {"K": "lqr", "P": "lyapunov"},
        "safety": {"method": "moving-governor"},
        "sensing": RANGE3D,
        "world": {
            "boxes": [{"center": [6.5, 0.0, 1.5], "size": [1.0, 6.0, 6.0]}],
            "bounds": [-2, -4, -2, 12, 4, 5],
        },
        "start": [0.0, 0.0, 1.5],
        "path": [[0.0, 0.0, 1.5], [12.0, 0.0, 1.5]],
        "simulation": {"dt": 0.01, "t_max": 8.0, "substeps": 4},
    }
    loop, x0 = build(parse_scenario(scenario))
    result = simulate(loop, x0)
    s = result.summary()
    assert s["collisions"] == 0 and s["invariant_violations"] == 0
    assert 0.0 <= s["min_true_clearance"] < 0.5
    assert float(np.max(result.trajectory["layer_speed"])) > 0.9 * speed


#: forest3d's 3-D range sensor (96 × 24 beams at 20 Hz, trusted to 2.5 m).
RANGE3D = {
    "type": "range3d",
    "sensing_range": 10.0,
    "trusted_range": 2.5,
    "n_azimuth": 96,
    "n_elevation": 24,
    "scan_every": 5,
}


def _double_integrator(n: int) -> dict:
    A = np.kron(np.eye(n), [[0, 1], [0, 0]]).tolist()
    B = np.kron(np.eye(n), [[0], [1]]).tolist()
    C = np.kron(np.eye(n), [[1, 0]]).tolist()
    return {"model": "lti", "A": A, "B": B, "C": C, "n_constrained": 3, "footprint_radius": 0.2}


def test_mesh_world_from_a_file(tmp_path):
    trimesh.creation.icosphere(subdivisions=3, radius=1.0).export(tmp_path / "rock.stl")
    scenario = {
        "name": "mesh",
        "robot": _double_integrator(3),
        "controller": {"K": "lqr", "P": "lyapunov"},
        "safety": {"method": "pbf", "k_g": 2.0},
        "sensing": RANGE3D,
        "mapping": {"resolution": 0.25, "inflation": 0.3},
        "planner": {"type": "astar", "replan_period": 1.0},
        "world": {
            "file": "rock.stl",
            "scale": 1.5,
            "offset": [5.0, 0.2, 1.5],
            "bounds": [-2, -4, -1, 11, 4, 4],
        },
        "start": [0.0, 0.0, 1.5],
        "goal": [10.0, 0.0, 1.5],
        "simulation": {"t_max": 60.0},
    }
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scenario))
    loop, x0 = build(load_scenario(tmp_path / "s.yaml"))
    # The rock is the icosphere scaled by 1.5 and moved: 1.5 m from its centre to its surface.
    assert loop.world.signed_distance(np.array([[5.0, 0.2, 1.5 + 3.0]]))[0] == pytest.approx(
        1.5, abs=0.02
    )
    result = simulate(loop, x0)
    assert result.reached_goal
    _assert_safe(result)


def test_remark_2_a_free_output_beside_three_constrained_ones():
    # Four double integrators (x, y, z, yaw); the obstacles constrain only the first three.
    robot = _double_integrator(4)
    scenario = {
        "name": "remark2",
        "robot": robot,
        "controller": {"K": "lqr", "P": "lyapunov"},
        "safety": {"method": "pbf", "k_g": 2.0},
        "sensing": {"type": "exact", "sensing_range": 5.0},
        "world": {
            "spheres": [{"center": [3.0, 0.6, 1.0], "radius": 0.8}],
            "bounds": [-1, -3, -1, 7, 3, 3],
        },
        "start": [0.0, 0.0, 1.0, 0.0],
        "path": [[0.0, 0.0, 1.0, 0.0], [3.0, -1.5, 1.0, 1.0], [6.0, 0.0, 1.0, 2.0]],
        "simulation": {"t_max": 60.0},
    }
    loop, x0 = build(parse_scenario(scenario))
    assert loop.n_constrained == 3
    result = simulate(loop, x0)
    assert result.reached_goal
    _assert_safe(result)
    assert result.trajectory["y"][-1, 3] == pytest.approx(2.0, abs=0.1)  # the yaw followed


def _dijkstra_3d(cost, start, goal):
    from scipy.sparse import lil_matrix
    from scipy.sparse.csgraph import dijkstra

    shape = cost.shape
    index = lambda c: np.ravel_multi_index(c, shape)  # noqa: E731
    graph = lil_matrix((cost.size, cost.size))
    moves = [m for m in itertools.product((-1, 0, 1), repeat=3) if m != (0, 0, 0)]
    for c in itertools.product(*(range(s) for s in shape)):
        for m in moves:
            d = tuple(a + b for a, b in zip(c, m, strict=True))
            if not all(0 <= d[i] < shape[i] for i in range(3)) or not np.isfinite(cost[d]):
                continue
            nonzero = [i for i in range(3) if m[i]]
            ok = True
            for k in range(1, 2 ** len(nonzero) - 1):
                sub = list(m)
                for b, i in enumerate(nonzero):
                    if k >> b & 1:
                        sub[i] = 0
                s = tuple(a + b for a, b in zip(c, sub, strict=True))
                ok &= bool(np.isfinite(cost[s]))
            if ok:
                graph[index(c), index(d)] = math.sqrt(sum(v * v for v in m)) * cost[d]
    return dijkstra(graph.tocsr(), indices=index(start))[index(goal)]


def test_voxel_astar_matches_dijkstra_and_cuts_no_corner():
    rng = np.random.default_rng(4)
    for _ in range(3):
        cost = rng.choice([1.0, 1.0, 2.0, np.inf], size=(6, 5, 4))
        cost[0, 0, 0] = cost[5, 4, 3] = 1.0
        cells = astar_voxels(cost, (0, 0, 0), (5, 4, 3))
        ref = _dijkstra_3d(cost, (0, 0, 0), (5, 4, 3))
        if np.isinf(ref):
            assert len(cells) == 0
            continue
        total = sum(math.dist(a, b) * cost[tuple(b)] for a, b in itertools.pairwise(cells.tolist()))
        assert ref * (1 - 1e-12) <= total <= ref * HEURISTIC_WEIGHT
    # The corner diagonal (1, 1, 1) squeezes past an impassable face neighbour: not taken.
    cost = np.ones((2, 2, 2))
    assert len(astar_voxels(cost, (0, 0, 0), (1, 1, 1))) == 2
    cost[1, 0, 0] = np.inf
    path = astar_voxels(cost, (0, 0, 0), (1, 1, 1))
    assert len(path) == 3 and np.all(np.isfinite(cost[tuple(path.T)]))


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"sensing": {"type": "lidar"}}, "sensing.type: a 2-D lidar cannot sense a 3-D world"),
        (
            {"world": {"spheres": [{"center": [3, 0, 1], "radius": 0.5}], "bounds": [0, 0, 5, 5]}},
            "world.bounds: a 3-D world needs 6 numbers",
        ),
        (
            {"robot": {**_double_integrator(3), "n_constrained": 2}},
            "robot.n_constrained: a 3-D world constrains 3 outputs: must be 3",
        ),
    ],
)
def test_3d_errors_name_the_field(patch, message):
    scenario = load_builtin("forest3d").model_dump(mode="json", exclude_none=True)
    scenario.pop("base_dir", None)
    scenario.pop("source", None)
    scenario.update(patch)
    with pytest.raises(Exception, match=message):
        build(parse_scenario(scenario))


def test_audit_kind_forest3d(tmp_path):
    from safetrack.campaigns.audit import AuditSettings, run_audit

    rows, _ = run_audit(AuditSettings(runs=2, seed=3, kinds=("forest3d",)), tmp_path, jobs=1)
    assert [r["kind"] for r in rows] == ["forest3d", "forest3d"]
    assert all(r["method"] == "moving-governor" and r["outcome"] == "reached" for r in rows)
    assert all(r["collisions"] == 0 and r["min_delta_e"] >= 0 for r in rows)
    assert all(r["invariant_violations"] == 0 for r in rows)


def _pole(radius: float, certified: bool = True) -> dict:
    """A vertical pole on the given path, 3 cm off its line (between the beams), at 2 m/s."""
    return {
        "name": "pole3d",
        "robot": {**_double_integrator(3), "max_speed": 2.0, "max_acceleration": 4.0},
        "controller": {"K": "lqr", "P": "lyapunov"},
        "safety": {"method": "moving-governor", "certified": certified},
        "sensing": RANGE3D,
        "world": {
            "cylinders": [{"center": [6.0, 0.03], "radius": radius, "z": [0.0, 5.0]}],
            "bounds": [-2, -4, -2, 12, 4, 5],
        },
        "start": [0.0, 0.0, 1.5],
        "path": [[0.0, 0.0, 1.5], [12.0, 0.0, 1.5]],
        "simulation": {"dt": 0.01, "t_max": 8.0, "substeps": 4},
    }


def test_a_pole_thinner_than_the_beam_gap_margin_is_refused_and_would_be_hit():
    """The 3-D estimate covers obstacles thicker than its beam-gap margin (0.354 m for forest3d's
    grid trusted to 2.5 m). A 4 cm pole on the path is refused at build time, naming the key;
    run without the certificate, the robot drives into it (checked against the true geometry):
    the refusal closes a real hole. A pole thicker than the margin is passed without contact."""
    with pytest.raises(ScenarioError, match=r"sensing\.trusted_range.*0\.04 m thick.*0\.354 m"):
        build(parse_scenario(_pole(0.02)))
    loop, x0 = build(parse_scenario(_pole(0.02, certified=False)))
    assert simulate(loop, x0).summary()["min_true_clearance"] < 0
    loop, x0 = build(parse_scenario(_pole(0.2)))
    s = simulate(loop, x0).summary()
    assert s["certified"] and s["collisions"] == 0 and s["min_true_clearance"] >= 0
