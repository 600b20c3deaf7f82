"""Baselines in the same harness, the bench campaign, and the distributed backend."""

import dataclasses
import math

import numpy as np
import pytest

from safetrack.campaigns.audit import AuditSettings, run_audit
from safetrack.campaigns.bench import method_summary, run_bench
from safetrack.config import build, parse_scenario
from safetrack.safety import CbfQpFilter, UnguardedTracking, carrot_point
from safetrack.safety.cbf_qp import CbfQpRun
from safetrack.sensor.lidar import LidarParams, scan
from safetrack.simulator import simulate
from safetrack.world import World

WALL_AHEAD = {
    # The reference runs straight through a wall the map has not seen.
    "sensing": {"type": "lidar", "n_beams": 360, "gap_margin": True},
    "world": {"polygons": [[[5, -3], [6, -3], [6, 3], [5, 3]]]},
    "start": [0, 0, 0],
    "path": [[0, 0, 0], [10, 0, 0]],
    "simulation": {"t_max": 15.0},
}


def test_carrot_point_is_lookahead_along_path():
    path = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]])
    np.testing.assert_allclose(carrot_point(path, np.array([1.0, 0.3]), 1.0, 2), [2.0, 0.0])
    np.testing.assert_allclose(carrot_point(path, np.array([3.5, 0.0]), 1.0, 2), [4.0, 0.5])
    np.testing.assert_allclose(carrot_point(path, np.array([4.0, 3.9]), 5.0, 2), [4.0, 4.0])
    np.testing.assert_array_equal(carrot_point(path[:1], np.array([3.0, 3.0]), 1.0, 2), [0, 0])


def test_unguarded_tracking_drives_into_the_unseen_wall_and_the_governor_does_not():
    loop, x0 = build(parse_scenario(WALL_AHEAD))
    unguarded = simulate(dataclasses.replace(loop, safety=UnguardedTracking()), x0)
    governed = simulate(loop, x0)
    assert np.min(unguarded.trajectory["true_clearance"]) < 0
    assert np.min(governed.trajectory["true_clearance"]) >= 0
    assert np.all(np.isnan(unguarded.trajectory["delta_e"]))


def test_cbf_qp_keeps_clear_of_the_wall_and_rows_are_hocbf():
    loop, x0 = build(parse_scenario(WALL_AHEAD))
    result = simulate(dataclasses.replace(loop, safety=CbfQpFilter()), x0)
    assert np.min(result.trajectory["true_clearance"]) >= 0
    assert result.summary()["step_time_median_us"] > 0
    # One hand-checked HOCBF row: robot at the origin moving +x at 1 m/s, hit at (2, 0).
    w = World.from_shapes(polygons=[[(2, -1), (3, -1), (3, 1), (2, 1)]])
    s = scan(w, np.zeros(2), LidarParams(n_beams=4))
    run = CbfQpRun(CbfQpFilter(alpha1=1.0, alpha2=1.0, extra_radius=0.5), loop.layer_context())
    x = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])  # p = (0, 0), v = (1, 0) by the plant's maps
    u = run.filter(np.array([5.0, 0.0, 0.0]), x, s)
    # Row: 2(p - pᵢ)·u >= -2|v|² - 2(α₁+α₂)(p - pᵢ)·v - α₁α₂h with p - pᵢ = (-2, 0), h = 4 - r².
    r2 = run.radius**2
    bound = (-2 * 1.0 - 2 * 2 * (-2.0) - (4 - r2)) / -4.0
    assert u[0] == pytest.approx(bound, abs=1e-4)
    assert math.isclose(u[1], 0.0, abs_tol=1e-4)


def test_bench_compares_methods_on_the_same_worlds(tmp_path):
    # Seed 4: the unguarded layer hits an obstacle in one of its three worlds (seed 2 hit none,
    # so the at-fault count below was tested vacuously; seed 1's hit came from an escape plan
    # smoothed straight through a wall, which the planner no longer makes).
    base = AuditSettings(runs=3, seed=4, overrides=(("simulation.t_max", 25.0),))
    rows, table = run_bench(["pbf", "unguarded"], base, tmp_path, jobs=1)
    assert {r["method"] for r in rows} == {"pbf", "unguarded"}
    worlds = {m: [r["world"] for r in rows if r["method"] == m] for m in ("pbf", "unguarded")}
    assert worlds["pbf"] == worlds["unguarded"]  # same worlds, different safety layer
    assert table["pbf"]["collision"] == 0.0 and table["pbf"]["at_fault"] == 0.0
    # A run that hit a wall moving counts as at fault.
    hit = [r for r in rows if r["method"] == "unguarded" and r["outcome"] == "collision"]
    assert hit, "the unguarded layer hit nothing: the at-fault count would be tested vacuously"
    assert table["unguarded"]["at_fault"] == len(hit) / 3
    assert (tmp_path / "bench.csv").exists() and (tmp_path / "summary.json").exists()
    summary = method_summary([r for r in rows if r["method"] == "pbf"])
    assert summary["runs"] == 3 and summary["step_time_median_us"] > 0


def test_dask_cluster_reproduces_local_campaign(tmp_path):
    distributed = pytest.importorskip("distributed")
    settings = AuditSettings(runs=3, seed=5, overrides=(("simulation.t_max", 10.0),))
    run_audit(settings, tmp_path / "local", jobs=1)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_audit(settings, tmp_path / "dask", executor="dask", address=cluster.scheduler_address)
    assert (tmp_path / "dask/runs.csv").read_text() == (tmp_path / "local/runs.csv").read_text()


def test_nmpc_baseline_plans_around_a_sensed_obstacle():
    pytest.importorskip("casadi")
    from safetrack.safety.nmpc import NmpcController

    scenario = parse_scenario(
        {
            "sensing": {"type": "lidar", "n_beams": 180, "gap_margin": True},
            "planner": {"type": "astar"},
            "world": {"circles": [{"center": [4.0, 0.3], "radius": 0.8}]},
            "start": [0, 0, 0],
            "goal": [8, 0, 0],
            "simulation": {"t_max": 20.0},
        }
    )
    loop, x0 = build(scenario)
    result = simulate(dataclasses.replace(loop, safety=NmpcController()), x0)
    assert result.reached_goal
    assert np.min(result.trajectory["true_clearance"]) >= 0
    assert result.extras["nmpc_solve_median_us"] > 0
    assert result.extras["nmpc_failures"] == 0
