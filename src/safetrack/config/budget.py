"""Sizes that cannot fit, refused up front: an estimate of the memory and work a scenario
implies, checked against limits before anything is allocated (a run that would need terabytes
is refused with the estimate, not attempted)."""

from __future__ import annotations

import math

from safetrack.config.schema import (
    AstarPlannerConfig,
    LidarSensingConfig,
    Range3DSensingConfig,
    Scenario,
)
from safetrack.errors import ScenarioError, check_nonnegative

#: The limits: generous for a workstation, far below what would hang or crash one.
MAX_STEPS = 50_000_000
MAX_INTEGRATOR_STEPS = 1_000_000_000
MAX_BEAMS = 1_000_000
MAX_BEAM_CASTS = 200_000_000_000
MAX_MAP_BYTES = 1e9
MAX_INFLATION_CELLS = 10_000_000
#: Bytes per occupancy cell: state, inflated and lethal masks, A* costs and bookkeeping.
MAP_BYTES_PER_CELL = 40


def _size(n_bytes: float) -> str:
    if not math.isfinite(n_bytes):
        return "over 1e308 B"
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.1f} {unit}"
    return f"{n_bytes:.0f} B"


def _check_box(key: str, bounds: tuple[float, ...] | None) -> None:
    """``bounds`` (lows, then highs) encloses a region: each high above its low."""
    if bounds is None:
        return
    dims = len(bounds) // 2
    axes = "xyz"[:dims]
    for i, axis in enumerate(axes):
        if not bounds[dims + i] > bounds[i]:
            lows = ", ".join(f"{a}min" for a in axes)
            highs = ", ".join(f"{a}max" for a in axes)
            order = [f"{a}min < {a}max" for a in axes]
            rule = f"{', '.join(order[:-1])} and {order[-1]}"
            raise ScenarioError(
                key,
                f"{axis}max must be > {axis}min",
                list(bounds),
                f"[{lows}, {highs}] with {rule}",
            )


def check_ranges(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` naming the key for a mapping or world value that no grid or
    region can be made of: a cell size <= 0, an inflation < 0, empty bounds."""
    mapping = scenario.mapping
    res = mapping.resolution
    if not (math.isfinite(res) and res > 0):
        raise ScenarioError(
            "mapping.resolution",
            "must be a finite number > 0",
            res,
            "give the cell size in metres, e.g. 0.5",
        )
    check_nonnegative(
        "mapping.inflation",
        mapping.inflation,
        fix="give the radius in metres, e.g. 0.5 (0 for none)",
        error=ScenarioError,
    )
    _check_box("mapping.bounds", mapping.bounds)
    _check_box("world.bounds", scenario.world.bounds)


def check_budget(scenario: Scenario, map_bounds: tuple[float, ...] | None) -> None:
    """Raise :class:`ScenarioError` naming the key when the run would need more than the
    limits above, or when a mapping value is out of range (:func:`check_ranges`, first);
    ``map_bounds`` is the planner's grid (None without one)."""
    check_ranges(scenario)
    sim = scenario.simulation
    if not (sim.dt > 0 and sim.t_max > 0 and sim.substeps >= 1):
        return  # out of range: SimulationConfig says so, naming the key
    steps = sim.t_max / sim.dt
    if steps > MAX_STEPS:
        raise ScenarioError(
            "simulation.dt",
            f"a run of {steps:.3g} control periods (t_max / dt) is over the limit of "
            f"{MAX_STEPS:.0e}",
            sim.dt,
            "raise dt or lower t_max",
        )
    if steps * sim.substeps > MAX_INTEGRATOR_STEPS:
        raise ScenarioError(
            "simulation.substeps",
            f"{steps * sim.substeps:.3g} integrator steps are over the limit of "
            f"{MAX_INTEGRATOR_STEPS:.0e}",
            sim.substeps,
            "lower substeps (4 is plenty at dt = 0.01 s)",
        )
    sensing = scenario.sensing
    if isinstance(sensing, Range3DSensingConfig):
        beams = sensing.n_azimuth * sensing.n_elevation + 2
        if beams > MAX_BEAMS:
            raise ScenarioError(
                "sensing.n_azimuth",
                f"{beams:,} beams per scan are over the limit of {MAX_BEAMS:,}",
                sensing.n_azimuth,
                "e.g. 64 × 16",
            )
        if steps * beams / max(sensing.scan_every, 1) > MAX_BEAM_CASTS:
            raise ScenarioError(
                "sensing.n_azimuth",
                f"the run would cast {steps * beams / sensing.scan_every:.3g} beams, over the "
                f"limit of {MAX_BEAM_CASTS:.0e} (hours of ray casting)",
                sensing.n_azimuth,
                "lower the beams or t_max, or raise scan_every",
            )
    sensing = scenario.sensing
    if isinstance(sensing, LidarSensingConfig):
        if sensing.n_beams > MAX_BEAMS:
            raise ScenarioError(
                "sensing.n_beams",
                f"is over the limit of {MAX_BEAMS:,} beams per scan",
                sensing.n_beams,
                "e.g. 360 or 1440",
            )
        if steps * sensing.n_beams > MAX_BEAM_CASTS:
            raise ScenarioError(
                "sensing.n_beams",
                f"the run would cast {steps * sensing.n_beams:.3g} beams, over the limit of "
                f"{MAX_BEAM_CASTS:.0e} (hours of ray casting)",
                sensing.n_beams,
                "lower n_beams or t_max, or raise dt",
            )
    if map_bounds is not None and isinstance(scenario.planner, AstarPlannerConfig):
        res = scenario.mapping.resolution
        dims = len(map_bounds) // 2
        spans = [map_bounds[i + dims] - map_bounds[i] for i in range(dims)]
        # Floats: a tiny cell size counts more cells than an int converts back from.
        counts = [span / res for span in spans]
        cells = math.prod(float(math.ceil(c)) if math.isfinite(c) else math.inf for c in counts)
        need = cells * MAP_BYTES_PER_CELL
        if need > MAX_MAP_BYTES:
            raise ScenarioError(
                "mapping.resolution",
                f"mapping would need {_size(need)} ({cells:.3g} cells of {res:g} m over "
                f"{' × '.join(f'{span:.4g}' for span in spans)} m), over the limit of "
                f"{_size(MAX_MAP_BYTES)}",
                res,
                "lower the resolution (larger cells) or the bounds (mapping.bounds, goal)",
            )
        side = 2 * (scenario.mapping.inflation + res) / res + 1
        disc = side**dims if side < 1e100 else math.inf  # no OverflowError from the power
        if disc > MAX_INFLATION_CELLS:
            raise ScenarioError(
                "mapping.inflation",
                f"an inflation disc of {disc:.3g} cells is over the limit of "
                f"{MAX_INFLATION_CELLS:.0e}",
                scenario.mapping.inflation,
                "lower the inflation or the resolution",
            )
