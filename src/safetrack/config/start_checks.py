"""The start conditions of Theorem 2, eq. (17), checked before a run: the start and the goal
are collision-free, the path starts at the start (r(0) = y(t0)), and ΔE(x0, g0) > 0."""

from __future__ import annotations

from typing import Any

import numpy as np

from safetrack.errors import ScenarioError
from safetrack.governor.barrier import (
    constrained_coordinates,
    lyapunov_value,
    parameterized_barrier,
)
from safetrack.regulator.design import RegulatorDesign
from safetrack.sensor.distance import DistanceSensor
from safetrack.world import Obstacles


def check_free(world: Obstacles, point: np.ndarray, footprint: float, m1: int, field: str) -> None:
    """``point`` (start or goal) is in free space with the footprint."""
    if world.is_empty:
        return
    clearance = float(world.clearance(constrained_coordinates(point, m1), footprint))
    if clearance <= 0:
        where = "is in collision" if field == "start" else "is inside an obstacle"
        raise ScenarioError(
            field,
            f"{where} (clearance {clearance:.3g} m)",
            np.asarray(point).tolist(),
            f"move the {field} into free space",
        )


def check_movers_clear(world: Any, start: np.ndarray, radius: float) -> None:
    """No mover overlaps the robot (a disc of ``radius`` at ``start``) at t = 0."""
    inside = world.starts_clear_of(start, radius)
    if inside:
        raise ScenarioError(
            f"{world.name}: {inside[0]}",
            f"starts inside the robot at t = 0 ({len(inside)} mover(s) do)",
            np.asarray(start).tolist(),
            "move the robot's start or the mover's first keyframe",
        )


def check_path_start(path: np.ndarray, start: np.ndarray) -> None:
    """Problem 1: r(0) = y(t0)."""
    if np.linalg.norm(path[0] - start) > 1e-9:
        raise ScenarioError(
            "path",
            f"must start at the start {start.tolist()} (Problem 1: r(0) = y(t0))",
            path[0].tolist(),
            "make the first waypoint equal to start",
        )


def check_initial_state(x0: np.ndarray, start: np.ndarray, design: RegulatorDesign) -> None:
    """x0 has the right size and output C·x0 = start (eq. 17: g0 = y(t0))."""
    system = design.system
    if x0.shape != (system.n_states,):
        raise ScenarioError(
            "initial_state", f"must have {system.n_states} entries", x0.tolist(), ""
        )
    if np.linalg.norm(system.C @ x0 - start) > 1e-9:
        raise ScenarioError(
            "initial_state",
            f"has output Cx0 = {(system.C @ x0).tolist()}, not the start",
            None,
            "make C·initial_state equal start (eq. 17: g0 = y(t0))",
        )


def check_initial_margin(
    sensor: DistanceSensor,
    design: RegulatorDesign,
    x0: np.ndarray,
    start: np.ndarray,
    m1: int,
    heading: float = 0.0,
) -> float:
    """ΔE(x0, g0) > 0 with g0 = start, measured as the run will measure it (the first scan,
    turned by the robot's ``heading``); returns ΔE."""
    position = constrained_coordinates(start, m1)
    observation = _first_scan(sensor, position, heading)
    d0 = sensor.distance(observation, position)
    shortfall = getattr(sensor, "shortfall", None)
    if not d0 > 0 and shortfall is not None:
        key, reason, fix = shortfall(observation, position)
        raise ScenarioError(
            key,
            f"no certified motion at the start: the distance estimate there is {d0:.3g} m, "
            f"because {reason}",
            None,
            fix,
        )
    V0 = lyapunov_value(x0, start, design.X, design.P)
    de0 = float(parameterized_barrier(d0, V0, design.lipschitz))
    if not de0 > 0:
        raise ScenarioError(
            "initial_state",
            f"ΔE(x0, g0) = {de0:.3g} must be > 0 (eq. 17)",
            None,
            "start slower or further from obstacles",
        )
    return de0


def _first_scan(sensor: DistanceSensor, position: np.ndarray, heading: float) -> Any:
    if heading != 0.0 and not getattr(getattr(sensor, "lidar", None), "full_circle", True):
        return sensor.sense(position, 0, None, 0.0, heading)  # type: ignore[call-arg]
    return sensor.sense(position, 0)


def check_body_margin(
    sensor: DistanceSensor, centres: np.ndarray, start: np.ndarray, heading: float = 0.0
) -> None:
    """Every disc of a differential drive's body starts with a certified clearance > 0, measured
    by the first scan from the start (its rear discs' chains start there)."""
    position = np.asarray(start, dtype=float)[:2]
    observation = _first_scan(sensor, position, heading)
    d = sensor.distances(observation, np.asarray(centres, dtype=float))
    if not np.all(d > 0):
        k = int(np.argmin(d))
        raise ScenarioError(
            "start",
            f"body disc {k} starts with a certified clearance of {float(d[k]):.3g} m; it must "
            "be > 0 (the lidar's margins included)",
            np.asarray(centres[k]).round(3).tolist(),
            "start the robot further from obstacles",
        )


def check_certified_sensing(sensor: DistanceSensor, world: object, certified: bool) -> bool:
    """Whether the run is certified: a lidar set up without the margins its estimate's lemma
    needs (docs/lidar_estimate.md) is refused unless ``safety.certified: false``, and so is a
    known world that breaks the estimate's world assumption. Returns ``certified``."""
    from safetrack.sensor.lidar import LidarDistanceSensor
    from safetrack.sensor.range3d import RangeSensor3D
    from safetrack.world.assumption import world_violation

    opt_out = "or set safety.certified: false to run without the certificate"
    if certified and isinstance(sensor, RangeSensor3D):
        _check_thickness_3d(sensor, world, opt_out)
    if not certified or not isinstance(sensor, LidarDistanceSensor):
        return certified
    if not sensor.gap_margin:
        raise ScenarioError(
            "sensing.gap_margin",
            "must be true for a certified run: without it obstacles between beams are not covered",
            False,
            f"set sensing.gap_margin: true, {opt_out}",
        )
    if sensor.lidar.noise_std > 0 and not sensor.noise_k > 0:
        raise ScenarioError(
            "sensing.noise_k",
            "must be > 0 when sensing.noise_std > 0: the estimate subtracts the worst range "
            "error noise_k·noise_std",
            sensor.noise_k,
            f"set e.g. sensing.noise_k: 3, {opt_out}",
        )
    corner, width = sensor.world_assumption
    found = world_violation(world, corner, width)
    if found is not None:
        fix = (
            "lower sensing.min_corner_deg to the world's least corner"
            if found.key.endswith("corner_deg")
            else "give sensing.min_obstacle_width no larger than the world's thinnest obstacle "
            "(the scan is then trusted less far)"
        )
        raise ScenarioError(
            found.key,
            f"the world breaks the lidar estimate's assumption: {found.problem}",
            round(found.value, 6),
            f"{fix}, {opt_out}",
        )
    return True


def _check_thickness_3d(sensor: object, world: object, opt_out: str) -> None:
    """The 3-D estimate covers obstacles that hold a ball of the grid's gap margin m = 2R·sin θ
    round each of their points (:func:`~safetrack.sensor.range3d.grid_gap_margin`): a known
    world with a thinner primitive is refused (a 4 cm pole between the beams was driven
    into)."""
    from safetrack.sensor.range3d import grid_gap_margin

    thinnest = getattr(world, "thinnest_primitive", lambda: None)()
    if thinnest is None:
        return
    kind, index, thickness = thinnest
    gap = grid_gap_margin(sensor.params, sensor.trusted)  # type: ignore[attr-defined]
    if thickness < gap:
        raise ScenarioError(
            "sensing.trusted_range",
            f"the world breaks the 3-D range estimate's assumption: world.{kind}[{index}] is "
            f"{thickness:.3g} m thick, thinner than the beam-gap margin {gap:.3g} m the scan "
            "needs (obstacles between beams would go unseen)",
            round(sensor.trusted, 6),  # type: ignore[attr-defined]
            f"trust the scan less far or use more beams (the margin is 2R·sin θ), {opt_out}",
        )


def check_true_gain(plant: object) -> None:
    """A simulated robot whose true input gain (from ``robot.mismatch.mass``) lies outside the
    range the certificate assumes (``robot.input_gain``) is refused: the run would test a
    certificate against a robot it does not claim to cover."""
    gain = getattr(plant, "true_input_gain", 1.0)
    low, high = getattr(plant, "input_gain", (1.0, 1.0))
    if not low * (1 - 1e-12) <= gain <= high * (1 + 1e-12):
        raise ScenarioError(
            "robot.input_gain",
            f"the simulated robot's true input gain {gain:.4g} (robot.mismatch.mass) lies "
            "outside the range the certificate assumes",
            [low, high],
            f"widen it to include {gain:.4g}, or set safety.certified: false",
        )


def check_tube_at_start(
    sensor: DistanceSensor, start: np.ndarray, m1: int, heading: float, radius: float
) -> None:
    """The first scan certifies more than the error tube's radius at the start, else no motion
    is ever certified: say so by name (the model-mismatch and pose bounds), not as a negative
    chain slack at t = 0."""
    if radius <= 0.0:
        return
    position = constrained_coordinates(start, m1)
    distance = float(sensor.distance(_first_scan(sensor, position, heading), position))
    if not distance > radius:
        raise ScenarioError(
            "robot.disturbance",
            f"no certified motion at the start: the certified distance there, {distance:.3g} m, "
            f"is within the error tube's {radius:.3g} m (robot.disturbance, robot.input_gain, "
            "localization.position_error, robot.control_delay, robot.actuator_time_constant)",
            None,
            "narrow those bounds, stiffen the regulator (controller.K), or state more free "
            "space round the start (sensing.start_clearance)",
        )
