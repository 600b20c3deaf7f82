"""Monte Carlo safety audit: many generated worlds, every run checked against the true geometry.

Each run is a pure function of (seed, index, settings), so the CSV does not depend on how many
processes ran it, and an interrupted audit resumes from the rows it finished.
"""

from __future__ import annotations

import copy
import csv
import functools
import json
import logging
import math
import os
import statistics
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safetrack.config.overrides import apply_overrides
from safetrack.config.variants import robot_variant
from safetrack.errors import SafetrackError, ScenarioError
from safetrack.governor import Status
from safetrack.io.output import write_summary
from safetrack.mapping.formats import is_dynabarn_world
from safetrack.safety import DEFAULT_LAYER
from safetrack.safety.registry import layer_class, make_layer
from safetrack.simulator import Outcome
from safetrack.world.generate import GOAL, KINDS, KINDS_3D, START, generate

log = logging.getLogger(__name__)

#: The scenario every audit run starts from; ``--set key=value`` changes any of it. The robot
#: has the BARN protocol's limits (2 m/s, the Jackal's top speed; 4 m/s², about 0.4 g).
AUDIT_TEMPLATE: dict[str, Any] = {
    "name": "audit",
    "robot": {
        "model": "omni",
        "footprint_radius": 0.2,
        "max_speed": 2.0,
        "max_acceleration": 4.0,
    },
    "safety": {"method": DEFAULT_LAYER},
    "sensing": {
        "type": "lidar",
        "sensing_range": 25.0,
        "n_beams": 360,
        "gap_margin": True,
        "trusted_range": 8.0,
        # What the generators guarantee (corners >= 45°, width >= 0.3 m): checked per world.
        "min_corner_deg": 45.0,
        "min_obstacle_width": 0.3,
    },
    "mapping": {"resolution": 0.5, "inflation": 0.5},
    "planner": {"type": "astar", "replan_period": 1.0},
    "start": [START[0], START[1], 0.0],
    "goal": [GOAL[0], GOAL[1], 0.0],
    "simulation": {"dt": 0.01, "t_max": 60.0},
}

CSV_FIELDS = [
    "index",
    "kind",
    "world",
    "outcome",
    "reached_goal",
    "time_to_goal",
    "min_true_clearance",
    "min_delta_e",
    "min_invariant",
    "invariant_violations",
    "certified",
    "collisions",
    "at_fault_collisions",
    "mujoco_contacts",
    "steps",
    "replans",
    "blocked_plans",
    "blocked_fraction",
    "path_length",
    "method",
    "run_time",
    "barn_score",
    "error",
]
#: Measured compute times: not reproducible, so kept out of runs.csv (timings.csv instead).
TIMING_FIELDS = ["index", "step_time_median_us", "step_time_p99_us"]


@dataclass(frozen=True)
class AuditSettings:
    """What an audit runs: how many runs, the seed, the world kinds, and scenario overrides."""

    runs: int = 100
    seed: int = 0
    kinds: tuple[str, ...] = KINDS
    overrides: tuple[tuple[str, Any], ...] = ()
    template: dict[str, Any] = field(default_factory=lambda: copy.deepcopy(AUDIT_TEMPLATE))
    #: The safety layer by its registered name (:func:`safetrack.safety.layer_names`).
    method: str = DEFAULT_LAYER
    #: BARN world files, used by the kind "barn" in turn, and the robot radius there [m].
    barn_worlds: tuple[str, ...] = ()
    barn_footprint: float = 0.2
    #: A MovingAI ``.scen`` file: the kind "scen" runs its start/goal pairs in turn on their
    #: maps (``scen_resolution`` metres per cell).
    scen_file: str | None = None
    scen_resolution: float = 1.0
    #: The robot (:data:`ROBOTS`).
    robot: str = "omni"
    #: Step every period in Python, so that each layer step is timed alone (the bench's
    #: comparison); else a compiled loop may run them (the same rows, no step times).
    time_layers: bool = False

    @property
    def scenario_overrides(self) -> tuple[tuple[str, Any], ...]:
        """The overrides applied to the template: the method first, so that ``--set safety.…``
        parameters are the chosen layer's (an unknown one is an error, never ignored)."""
        return (("safety.method", self.method), *self.overrides)

    def identity(self) -> dict[str, Any]:
        """Everything that decides the rows (not how many of them)."""
        ident: dict[str, Any] = {
            "seed": self.seed,
            "kinds": list(self.kinds),
            "overrides": [list(o) for o in self.overrides],
        }
        ident["method"] = self.method
        if self.robot != "omni":
            ident["robot"] = self.robot
        if self.barn_worlds:
            ident["barn_worlds"] = [Path(w).name for w in self.barn_worlds]
            ident["barn_footprint"] = self.barn_footprint
        if self.scen_file:
            ident["scen_file"] = Path(self.scen_file).name
            ident["scen_resolution"] = self.scen_resolution
        return ident


def audit_scenario(settings: AuditSettings) -> Any:
    """The validated scenario of the audit's runs (raises on bad overrides)."""
    from safetrack.config import parse_scenario

    template = robot_variant(settings.template, settings.robot)
    return parse_scenario(apply_overrides(template, settings.scenario_overrides), "--set")


def _kind_scenario(
    kind: str, slot: int, settings: AuditSettings, row: dict[str, Any] | None = None
) -> Any:
    """The scenario of run ``slot`` of ``kind``, --set applied; a file world's name goes into
    ``row`` first (so that a row names it when its scenario fails)."""
    from safetrack.campaigns.barn import barn_scenario
    from safetrack.config import parse_scenario

    row = {} if row is None else row
    if kind == "barn":
        world_file = settings.barn_worlds[slot % len(settings.barn_worlds)]
        row["world"] = Path(world_file).name
        template = barn_scenario(world_file, settings.barn_footprint, settings.robot).model_dump(
            exclude={"base_dir"}
        )
        overrides = settings.scenario_overrides
        if is_dynabarn_world(world_file) and not getattr(
            layer_class(settings.method, "--method"), "handles_movers", False
        ):
            # The challenge compares every layer; one without an argument for movers runs
            # uncertified, and its rows say so ("certified": false).
            overrides = (overrides[0], ("safety.certified", False), *overrides[1:])
        return parse_scenario(apply_overrides(template, overrides), "--set")
    if kind == "scen":
        pairs = _scen_pairs(settings.scen_file or "", settings.scen_resolution)
        map_file, start, goal = pairs[slot % len(pairs)]
        row["world"] = f"{map_file.name} {start} -> {goal}"
        template = copy.deepcopy(settings.template)
        template["world"] = {"file": str(map_file), "resolution": settings.scen_resolution}
        template["start"] = [start[0], start[1], 0.0]
        template["goal"] = [goal[0], goal[1], 0.0]
        template.get("mapping", {}).pop("bounds", None)
        template = robot_variant(template, settings.robot)
        return parse_scenario(apply_overrides(template, settings.scenario_overrides), "--set")
    if kind in KINDS_3D:
        from safetrack.config import load_builtin

        template = load_builtin("forest3d").plain_data()
        # 3-D runs fly forest3d's robot with its own layer (the moving governor) unless
        # --method chose one.
        overrides = settings.overrides
        if settings.method != DEFAULT_LAYER:
            overrides = (("safety.method", settings.method), *overrides)
        return parse_scenario(apply_overrides(template, overrides), "--set")
    return audit_scenario(settings)


def _empty_world(scenario: Any, dims: int) -> Any:
    """A world without obstacles just around the scenario's start and goal: the most lenient
    one, so that what fails on it fails on every world."""
    from safetrack.world import World
    from safetrack.world.three_d import World3D

    points = [p[:dims] for p in (scenario.start, scenario.goal) if p and len(p) >= dims]
    bounds = None
    if points:
        bounds = (*np.min(points, axis=0).tolist(), *np.max(points, axis=0).tolist())
    return World3D(bounds=bounds) if dims == 3 else World(bounds=bounds)


def check_settings(settings: AuditSettings) -> None:
    """Raise :class:`SafetrackError` when the settings are bad whatever the world: an unknown
    layer, bad --set overrides, or a scenario (per kind that runs) that does not build on an
    empty world (a size over budget, a value out of range). Failures that depend on the world
    (a blocked start, a map that does not load) stay rows of the campaign."""
    from safetrack.config import build

    layer_class(settings.method, "--method")
    scenario = audit_scenario(settings)
    make_layer(scenario.safety.method, scenario.safety.params)
    checked: set[str] = set()
    for kind in settings.kinds[: settings.runs]:
        group = kind if kind in ("barn", "scen", *KINDS_3D) else "2d"
        if group in checked:
            continue
        checked.add(group)
        slot = 0
        if kind == "scen":
            # The pair with the smallest start-goal box (the smallest map estimate).
            pairs = _scen_pairs(settings.scen_file or "", settings.scen_resolution)
            slot = int(np.argmin([np.prod(np.abs(np.subtract(s, g)) + 1) for _, s, g in pairs]))
        scenario = _kind_scenario(kind, slot, settings)
        build(scenario, _empty_world(scenario, 3 if kind in KINDS_3D else 2))


def audit_run(index: int, settings: AuditSettings) -> dict[str, Any]:
    """One run: generate world ``index`` from (seed, index), simulate, check, explain."""
    from safetrack.campaigns.barn import barn_verdict
    from safetrack.config import build
    from safetrack.simulator import simulate

    rng = np.random.default_rng([settings.seed, index])
    kind = settings.kinds[index % len(settings.kinds)]
    slot = index // len(settings.kinds)
    world = None
    base = {"index": index, "kind": kind, "method": settings.method}
    try:
        if kind not in ("barn", "scen"):
            generated = generate(kind, rng)
            base["world"], world = generated.description, generated.world
        scenario = _kind_scenario(kind, slot, settings, base)
        if kind in KINDS_3D:
            base["method"] = scenario.safety.method
        loop, x0 = build(scenario, world)
    except SafetrackError as exc:
        # The world cannot be built or violates eq. (17) for these settings: say so in the row.
        return {
            **base,
            "outcome": Outcome.INVALID_START.value,
            "reached_goal": False,
            "collisions": 0,
            "steps": 0,
            "error": str(exc),
        }
    result = simulate(loop, x0, compiled_periods=not settings.time_layers)
    summary = result.summary()
    status = result.trajectory["status"]
    blocked_fraction = float(np.mean(status == Status.BLOCKED)) if len(status) else 0.0
    if kind == "barn":
        world_file = settings.barn_worlds[slot % len(settings.barn_worlds)]
        base["barn_score"] = barn_verdict(world_file, summary)["score"]
    times = result.trajectory["t"]
    return {
        **base,
        "outcome": result.outcome.value,
        "reached_goal": result.reached_goal,
        "time_to_goal": result.time_to_goal,
        "min_true_clearance": summary["min_true_clearance"],
        "min_delta_e": summary["min_delta_e"],
        "min_invariant": summary.get("min_invariant"),
        "invariant_violations": summary.get("invariant_violations", 0),
        "certified": summary.get("certified", False),
        "collisions": summary["collisions"],
        "at_fault_collisions": summary.get("at_fault_collisions", 0),
        "mujoco_contacts": summary.get("mujoco_contacts"),
        "steps": summary["steps"],
        "replans": summary.get("replans", 0),
        "blocked_plans": summary.get("blocked_plans", 0),
        "blocked_fraction": round(blocked_fraction, 6),
        "path_length": summary["path_length"],
        "run_time": float(times[-1]) if len(times) else 0.0,
        "error": result.incomplete_reason,
        "step_time_median_us": summary.get("step_time_median_us"),
        "step_time_p99_us": summary.get("step_time_p99_us"),
    }


@functools.lru_cache(maxsize=4)
def _scen_pairs(path: str, resolution: float) -> list[Any]:
    """The .scen file's pairs, read once per process."""
    from safetrack.mapping.formats import load_movingai_scenarios

    return load_movingai_scenarios(path, resolution)


def _csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def read_rows(path: Path) -> dict[int, dict[str, str]]:
    if not path.exists():
        return {}
    with path.open(newline="") as fh:
        return {int(r["index"]): r for r in csv.DictReader(fh)}


def write_rows(
    path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str] | None = None
) -> None:
    fields = list(fields or CSV_FIELDS)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in fields})
    os.replace(tmp, path)


def _dask_rows(
    pending: Sequence[int], settings: AuditSettings, address: str | None
) -> Iterable[dict[str, Any]]:
    """Runs on a Dask distributed cluster (``address`` of its scheduler), as they finish."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ScenarioError(
            "--executor",
            "dask needs the 'distributed' package",
            None,
            "pip install 'safetrack[distributed]'",
        ) from exc
    if not address:
        raise ScenarioError(
            "--address",
            "is required with --executor dask",
            None,
            "give the scheduler, e.g. tcp://127.0.0.1:8786",
        )
    with Client(address) as client:
        futures = [client.submit(audit_run, i, settings, pure=False) for i in pending]
        for fut in dask_completed(futures):
            yield fut.result()


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The audit table: counts by outcome, the least clearance and ΔE, median time to goal."""

    def num(r: dict[str, Any], key: str) -> float | None:
        v = r.get(key)
        return None if v in (None, "") else float(v)

    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    times = [t for r in rows if (t := num(r, "time_to_goal")) is not None]
    clear = [c for r in rows if (c := num(r, "min_true_clearance")) is not None]
    dmin = [d for r in rows if (d := num(r, "min_delta_e")) is not None]
    imin = [d for r in rows if (d := num(r, "min_invariant")) is not None]
    by_kind: dict[str, dict[str, int]] = {}
    for r in rows:
        k = by_kind.setdefault(r["kind"], {"runs": 0, "reached": 0})
        k["runs"] += 1
        k["reached"] += r["outcome"] == "reached"
    n = len(rows)
    return {
        "runs": n,
        "reached_goal": outcomes.get("reached", 0),
        "reached_fraction": outcomes.get("reached", 0) / n if n else None,
        "timeouts": outcomes.get("timeout", 0),
        "map_blocked": outcomes.get("map-blocked", 0),
        "collisions": sum(int(float(r["collisions"])) for r in rows),
        "runs_with_collision": outcomes.get("collision", 0),
        "at_fault_collisions": sum(int(num(r, "at_fault_collisions") or 0) for r in rows),
        # (None unless a run was simulated by MuJoCo)
        "mujoco_contacts": (
            sum(int(num(r, "mujoco_contacts") or 0) for r in rows)
            if any(num(r, "mujoco_contacts") is not None for r in rows)
            else None
        ),
        "errors": outcomes.get("error", 0),
        "invalid_start": outcomes.get("invalid-start", 0),
        "min_true_clearance": min(clear) if clear else None,
        "min_delta_e": min(dmin) if dmin else None,
        "min_invariant": min(imin) if imin else None,
        "invariant_violations": int(sum(num(r, "invariant_violations") or 0 for r in rows)),
        "median_time_to_goal": statistics.median(times) if times else None,
        "by_kind": by_kind,
    }


def format_table(table: dict[str, Any]) -> str:
    rows = [
        ("runs", table["runs"]),
        ("reached goal", f"{table['reached_goal']} ({(table['reached_fraction'] or 0):.1%})"),
        ("timeouts", table["timeouts"]),
        ("map-blocked", table["map_blocked"]),
        ("collisions", table["collisions"]),
        ("at-fault collisions (robot moving)", table.get("at_fault_collisions", 0)),
        *(
            [("contacts in MuJoCo's list (steps)", table["mujoco_contacts"])]
            if table.get("mujoco_contacts") is not None
            else []
        ),
        ("errors", table["errors"]),
        ("invalid start (eq. 17)", table["invalid_start"]),
        ("min true clearance [m]", _fmt(table["min_true_clearance"])),
        ("min ΔE", _fmt(table["min_delta_e"])),
        ("min invariant (layer's)", _fmt(table["min_invariant"])),
        ("invariant violations (samples)", table["invariant_violations"]),
        ("median time to goal [s]", _fmt(table["median_time_to_goal"])),
    ]
    for kind, k in table["by_kind"].items():
        rows.append((f"  {kind}: reached/runs", f"{k['reached']}/{k['runs']}"))
    width = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{width}}  {b}" for a, b in rows)


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4g}"


def run_audit(
    settings: AuditSettings,
    out: Path,
    jobs: int = 1,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    executor: str = "local",
    address: str | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run (or resume) the audit into ``out``: runs.csv, summary.json, audit.json.

    Rows are appended to runs.partial.csv as they finish; an interrupt keeps them, and the same
    command resumes. Raises :class:`ScenarioError` if ``out`` holds a different audit.
    """
    # Fail fast on settings that are bad on every world, before any process starts.
    check_settings(settings)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "audit.json"
    identity = settings.identity()
    if meta_path.exists():
        previous = json.loads(meta_path.read_text())
        if previous.get("identity") != identity:
            raise ScenarioError(
                "--out",
                f"{out} holds an audit with other settings ({previous.get('identity')})",
                None,
                "use another --out folder or delete it",
            )
    write_summary(meta_path, {"identity": identity, "runs": settings.runs})
    partial = out / "runs.partial.csv"
    done = {i: r for i, r in read_rows(partial).items() if i < settings.runs}
    if not done:
        done = {i: r for i, r in read_rows(out / "runs.csv").items() if i < settings.runs}
    pending = [i for i in range(settings.runs) if i not in done]
    rows: dict[int, dict[str, Any]] = dict(done)
    started = time.perf_counter()
    with partial.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
        if fh.tell() == 0:
            writer.writeheader()

        def record(row: dict[str, Any]) -> None:
            rows[row["index"]] = row
            writer.writerow({k: _csv_value(row.get(k)) for k in CSV_FIELDS})
            fh.flush()
            if on_row is not None:
                on_row(row)

        if executor == "dask":
            for row in _dask_rows(pending, settings, address):
                record(row)
        elif jobs <= 1:
            for i in pending:
                record(audit_run(i, settings))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(audit_run, i, settings) for i in pending]
                try:
                    for fut in as_completed(futures):
                        record(fut.result())
                except BaseException:
                    for f in futures:
                        f.cancel()
                    pool.shutdown(wait=False, cancel_futures=True)
                    raise
    ordered = [rows[i] for i in sorted(rows)]
    write_rows(out / "runs.csv", ordered)
    timings = [r for r in ordered if "step_time_median_us" in r]
    if timings:
        write_rows(out / "timings.csv", timings, TIMING_FIELDS)
    partial.unlink(missing_ok=True)
    table = summarize(ordered)
    table["wall_time_s"] = time.perf_counter() - started
    table["settings"] = identity
    write_summary(out / "summary.json", table)
    return ordered, table


def run_barn(
    worlds: tuple[str, ...],
    methods: list[str],
    out: Path,
    jobs: int = 1,
    footprint: float = 0.2,
    overrides: tuple[tuple[str, Any], ...] = (),
    on_row: Any = None,
    robot: str = "omni",
) -> dict[str, dict[str, float | int]]:
    """Every world under the challenge's rules, for each method, into out/<method>/ (an audit
    of kind "barn": resumable, nothing lost on an interrupt); out/runs.csv holds every run and
    out/summary.json the aggregates per method. Every method's settings are checked before the
    first run (:func:`check_settings`)."""
    from safetrack.campaigns.barn import barn_aggregates, check_footprint

    check_footprint(footprint)
    table: dict[str, dict[str, float | int]] = {}
    every: list[dict[str, Any]] = []
    campaigns = [
        AuditSettings(
            runs=len(worlds),
            kinds=("barn",),
            method=method,
            barn_worlds=worlds,
            barn_footprint=footprint,
            overrides=overrides,
            robot=robot,
        )
        for method in methods
    ]
    for settings in campaigns:
        check_settings(settings)
    for method, settings in zip(methods, campaigns, strict=True):
        rows, _ = run_audit(settings, out / method, jobs, on_row)
        table[method] = barn_aggregates(rows)
        every.extend(rows)
    write_rows(out / "runs.csv", every)
    write_summary(out / "summary.json", table)
    return table
