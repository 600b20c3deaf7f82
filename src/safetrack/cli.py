"""The ``safetrack`` command line: run scenarios, list the built-in ones."""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safetrack import __version__
from safetrack.errors import SafetrackError

log = logging.getLogger("safetrack")

DEFAULT_SCENARIO = "fig4"
EXIT_BAD_INPUT = 2
#: Runs in one audit or bench campaign (its rows are kept in memory and one CSV).
MAX_RUNS = 1_000_000


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit code 2, like every other bad input."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise SafetrackError(f"{self.prog}: {message}")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="safetrack", description=__doc__)
    parser.add_argument("--version", action="version", version=f"safetrack {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate a scenario and write its outputs")
    run.add_argument("scenario_file", nargs="?", help="scenario YAML (default: built-in)")
    run.add_argument("--scenario", help="name of a built-in scenario (see 'safetrack scenarios')")
    run.add_argument("--out", default="out", help="output folder (default: ./out)")
    run.add_argument("--no-figure", action="store_true", help="skip the figure")
    run.add_argument("--animate", action="store_true", help="also write animation.gif (+ .mp4)")
    run.add_argument("--world", help="run a BARN Gazebo world (.world) under the challenge rules")
    run.add_argument(
        "--footprint", type=float, default=0.2, help="robot radius for --world [m] (default 0.2)"
    )
    run.add_argument(
        "--method",
        help="safety layer in place of the scenario's (see 'safetrack methods'), e.g. cbf-qp",
    )
    run.add_argument(
        "--robot",
        choices=["omni", "diffdrive"],
        help="run an omni-robot scenario (or --world) with this robot instead "
        "(diffdrive: Jackal-like, docs/diffdrive.md)",
    )
    run.add_argument(
        "--realistic",
        action="store_true",
        help="apply the real-robot profile (docs/realistic.md); the scenario's keys are replaced",
    )
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key (YAML value), e.g. --set sensing.n_beams=90",
    )
    run.add_argument(
        "--physics",
        choices=("safetrack", "mujoco"),
        help="who simulates the robot: safetrack's integrator or MuJoCo (extra 'mujoco')",
    )
    run.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="also write the run as MCAP for Foxglove (extra 'record'), or with "
        "--record-format ros2 as a ROS 2 bag (a folder; extra 'ros2')",
    )
    run.add_argument(
        "--record-format",
        choices=("foxglove", "ros2"),
        default="foxglove",
        help="foxglove (default): Foxglove schemas; ros2: a rosbag2 with ROS 2 message types",
    )
    sub.add_parser("scenarios", help="list the built-in scenarios")
    sub.add_parser("methods", help="list the registered safety layers")
    audit = sub.add_parser("audit", help="Monte Carlo safety audit over generated worlds")
    audit.add_argument(
        "--robot", choices=["omni", "diffdrive"], default="omni", help="the robot (default omni)"
    )
    audit.add_argument("--runs", type=int, default=100, help="number of runs (default 100)")
    audit.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    audit.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="worker processes (default: all cores)",
    )
    audit.add_argument("--out", default="audit", help="folder for runs.csv and summary.json")
    audit.add_argument(
        "--method",
        default="moving-governor",
        help="safety layer to audit (default: moving-governor)",
    )
    audit.add_argument(
        "--kinds",
        default="circles,polygons,maze",
        help="world generators, comma-separated (circles, polygons, maze)",
    )
    audit.add_argument(
        "--realistic", action="store_true", help="the real-robot profile (docs/realistic.md)"
    )
    audit.add_argument(
        "--physics",
        choices=("safetrack", "mujoco"),
        help="who simulates the robot (default the scenario's: safetrack)",
    )
    audit.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override the audit scenario, e.g. --set sensing.noise_std=0.05",
    )
    audit.add_argument(
        "--scen",
        help="a MovingAI .scen file: run its start/goal pairs on its maps (instead of --kinds)",
    )
    audit.add_argument(
        "--scen-resolution",
        type=float,
        default=1.0,
        help="metres per cell of the .scen's maps (default 1)",
    )
    _executor_options(audit)
    bench = sub.add_parser("bench", help="compare safety layers: methods × worlds × seeds")
    bench.add_argument(
        "--methods",
        default="moving-governor,pbf,unguarded,cbf-qp",
        help="comma-separated registered layers (default: moving-governor,pbf,unguarded,cbf-qp)",
    )
    bench.add_argument("--runs", type=int, default=30, help="runs per method (default 30)")
    bench.add_argument("--seed", type=int, default=0)
    bench.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    bench.add_argument("--out", default="bench")
    bench.add_argument(
        "--kinds",
        default="circles,polygons,maze",
        help="generated world kinds (with --worlds, 'barn' is added)",
    )
    bench.add_argument("--worlds", help="folder of BARN .world files to include")
    bench.add_argument(
        "--realistic", action="store_true", help="the real-robot profile (docs/realistic.md)"
    )
    bench.add_argument(
        "--physics",
        choices=("safetrack", "mujoco"),
        help="who simulates the robot (default the scenario's: safetrack)",
    )
    bench.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    _executor_options(bench)
    barn = sub.add_parser("barn", help="run every world_N.world of a folder under BARN's rules")
    barn.add_argument("folder", metavar="DIR", help="folder of world_N.world files")
    barn.add_argument(
        "--methods",
        default="moving-governor",
        help="comma-separated registered layers (default: moving-governor)",
    )
    barn.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    barn.add_argument("--out", default="barn", help="output folder (default: ./barn)")
    barn.add_argument("--footprint", type=float, default=0.2, help="robot radius [m] (default 0.2)")
    barn.add_argument(
        "--robot", choices=["omni", "diffdrive"], default="omni", help="the robot (default omni)"
    )
    barn.add_argument(
        "--realistic", action="store_true", help="the real-robot profile (docs/realistic.md)"
    )
    barn.add_argument(
        "--physics",
        choices=("safetrack", "mujoco"),
        help="who simulates the robot (default the scenario's: safetrack)",
    )
    barn.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    replay = sub.add_parser(
        "replay",
        help="run the moving governor's certificate offline along a recorded ROS 2 bag",
    )
    replay.add_argument("bag", metavar="BAG", help="a rosbag2 folder or file (MCAP or sqlite3)")
    replay.add_argument("--out", default="replay", help="output folder (default: ./replay)")
    replay.add_argument("--scan-topic", default="/scan")
    replay.add_argument("--pose-topic", default="/odom", help="nav_msgs/Odometry, or /tf")
    replay.add_argument(
        "--limits", metavar="YAML", help="robot:, safety: and sensing: settings (see docs)"
    )
    replay.add_argument("--max-speed", type=float)
    replay.add_argument("--max-acceleration", type=float)
    replay.add_argument("--deceleration", type=float, help="braking [m/s²] (default ¾ of it)")
    replay.add_argument("--footprint", type=float, help="robot radius [m] (default 0.2)")
    replay.add_argument("--trusted-range", type=float, help="how far a scan is trusted [m]")
    replay.add_argument("--no-figure", action="store_true")
    return parser


def _executor_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="local processes (default) or a Dask distributed cluster",
    )
    parser.add_argument("--address", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")


def _resolve_scenario(args: argparse.Namespace) -> Any:
    from safetrack.config import load_builtin, load_scenario

    chosen = [a for a in (args.scenario_file, args.scenario, args.world) if a]
    if len(chosen) > 1:
        raise SafetrackError("give one of a scenario file, --scenario NAME or --world FILE")
    robot = getattr(args, "robot", None)
    if args.world:
        from safetrack.campaigns.barn import barn_scenario

        return barn_scenario(args.world, args.footprint, robot or "omni")
    if args.scenario_file:
        scenario = load_scenario(args.scenario_file)
    else:
        scenario = load_builtin(args.scenario or DEFAULT_SCENARIO)
    if robot is None or robot == scenario.robot.model:
        return scenario
    from safetrack.config import parse_scenario
    from safetrack.config.variants import robot_variant

    if scenario.robot.model != "omni":
        raise SafetrackError(
            f"--robot: only an omni-robot scenario can be run as {robot} "
            f"(this one is {scenario.robot.model}); edit its robot section"
        )
    data = scenario.plain_data()
    return parse_scenario(
        robot_variant(data, robot), scenario.source or "--robot", scenario.base_dir
    )


def _out_folder(value: str) -> Path:
    """The output folder, checked before anything is computed: it may exist, as a folder."""
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise SafetrackError(f"--out: {out} is an existing file; give a folder (it is created)")
    return out


def _record_file(value: str | None, form: str = "foxglove") -> Path | None:
    """The MCAP file (or, for ROS 2, the bag folder) of --record, checked before anything is
    computed."""
    if value is None:
        return None
    path = Path(value)
    if form == "ros2":
        from safetrack.io.ros2bag import bag_folder, require_rosbags

        folder = bag_folder(path)
        if folder.exists() and not (folder / "metadata.yaml").exists():
            raise SafetrackError(
                f"--record: {folder} exists and is not a ROS 2 bag; give a new folder name"
            )
        require_rosbags()
        return path
    if path.suffix != ".mcap":
        raise SafetrackError(
            f"--record: {value} does not end in .mcap; name the file e.g. run.mcap"
        )
    if path.is_dir():
        raise SafetrackError(f"--record: {value} is a folder; give a file name, e.g. run.mcap")
    from safetrack.io.record import require_foxglove

    require_foxglove()
    return path


def _progress(total_steps: int) -> Any:
    if not sys.stderr.isatty():
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=total_steps, unit="step", leave=False, file=sys.stderr)
    return bar, (lambda k, t: bar.update(1))


def cmd_run(args: argparse.Namespace) -> int:
    from safetrack.config import build
    from safetrack.config.overrides import parse_override
    from safetrack.io.output import write_summary, write_trajectory
    from safetrack.precompile import (
        compile_layer,
        finish_helper,
        locked_cache_saves,
        start_helper,
        stop_helper,
    )
    from safetrack.simulator import Outcome, simulate

    out = _out_folder(args.out)
    form = getattr(args, "record_format", "foxglove")
    if form != "foxglove" and args.record is None:
        raise SafetrackError(
            f"--record-format: {form} needs --record FILE (the bag to write), e.g. --record run"
        )
    record = _record_file(args.record, form)
    scenario = _resolve_scenario(args)
    if args.realistic:
        from safetrack.config import parse_scenario
        from safetrack.config.realistic import with_realistic

        data = scenario.plain_data()
        data = {**with_realistic(data, keep_given=False), "realistic": True}
        scenario = parse_scenario(data, scenario.source or "--realistic", scenario.base_dir)
    overrides = [("physics", args.physics)] if getattr(args, "physics", None) else []
    overrides += [parse_override(o) for o in getattr(args, "set", [])]
    if overrides:
        from safetrack.config import parse_scenario
        from safetrack.config.overrides import apply_overrides

        data = scenario.plain_data()
        scenario = parse_scenario(apply_overrides(data, overrides), "--set", scenario.base_dir)
    helper = start_helper(scenario, args.method)
    with locked_cache_saves() if helper is not None else contextlib.nullcontext():
        try:
            # On a cold cache the layer compiles here, before the start checks, while the
            # helper compiles the checks' kernels (and the rest) on the other core.
            ahead = compile_layer if helper is not None else None
            loop, x0 = build(scenario, method=args.method, before_checks=ahead)
            steps = int(loop.config.t_max / loop.config.dt)
            bar, on_step = _progress(steps)
            try:
                result = simulate(loop, x0, on_step=on_step)
            finally:
                if bar is not None:
                    bar.close()
        except BaseException:
            stop_helper(helper)  # an error or an interrupt waits for nothing
            raise
        if result.outcome == Outcome.INTERRUPTED:
            stop_helper(helper)
        finish_helper(helper)
    summary = {
        "scenario": scenario.name,
        "method": loop.safety.name,
        **result.summary(),
        "design": loop.design.as_dict(),
        "version": __version__,
    }
    if args.world:
        from safetrack.campaigns.barn import barn_verdict

        summary["barn"] = barn_verdict(args.world, summary)
    write_trajectory(out / "trajectory.npz", result)
    write_summary(out / "summary.json", summary)
    canonical = getattr(loop.plant, "diffdrive_states", None)
    if record is not None and canonical is not None:
        # The records read the differential drive's z = [p, ṗ, θ]; a multibody keeps its own.
        import dataclasses

        result = dataclasses.replace(
            result, trajectory={**result.trajectory, "x": canonical(result.trajectory["x"])}
        )
    if record is not None and form == "ros2":
        from safetrack.io.ros2bag import bag_folder, write_rosbag2
        from safetrack.plant.diffdrive import DiffDrivePlant

        diffdrive = isinstance(loop.plant, DiffDrivePlant)
        from safetrack.io.replay import limits_of_loop

        counts = write_rosbag2(
            record,
            result,
            "diffdrive" if diffdrive else "omni",
            loop.plant.body.lookahead if diffdrive else 0.0,
            limits_of_loop(loop),
        )
        folder = bag_folder(record)
        print(f"{'record':>20}: {folder}/ ({sum(counts.values())} messages, ROS 2 bag, MCAP)")
    elif record is not None:
        from safetrack.io.record import write_mcap
        from safetrack.plant.diffdrive import DiffDrivePlant

        heading = "state" if isinstance(loop.plant, DiffDrivePlant) else "auto"
        counts = write_mcap(record, result, loop.world, heading)
        print(f"{'record':>20}: {record} ({sum(counts.values())} messages, MCAP)")
    if not args.no_figure and result.steps:
        from safetrack.io.plotting import figure_for_result

        figure_for_result(
            out / "figure.png", loop, result, scenario.simulation.snapshot_time, scenario.name
        )
    if args.animate and result.steps:
        from safetrack.io.plotting import animate_run

        for written in animate_run(out / "animation", loop, result, scenario.name):
            log.info("wrote %s", written)
    _print_summary(summary, out)
    if result.outcome == Outcome.INTERRUPTED:
        return 130
    if result.outcome == Outcome.ERROR:
        return 1
    return 0


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    keys = [
        "scenario",
        "method",
        "outcome",
        "reached_goal",
        "time_to_goal",
        "min_delta_e",
        "min_true_clearance",
        "collisions",
        "certified",
        "steps",
        "wall_time_s",
    ]
    for key in keys:
        value = summary.get(key)
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:>20}: {text}")
    barn = summary.get("barn")
    if barn:
        print(f"{'BARN outcome':>20}: {barn['outcome']}")
        print(
            f"{'BARN score':>20}: {barn['score']:.4f} (T* = {barn['optimal_time']:.2f} s, "
            f"{barn['reference_path']} reference path)"
        )
        if barn["reference_path"] != "challenge":
            print(
                f"{'':>20}  no path_files/path_N.npy beside the world: L is the straight "
                "start-goal distance"
            )
    if summary.get("incomplete_reason"):
        print(f"{'incomplete':>20}: {summary['incomplete_reason']}")
    print(f"{'outputs':>20}: {out}/")


def cmd_methods(args: argparse.Namespace) -> int:
    from safetrack.safety import layer_class, layer_names

    for name in layer_names():
        doc = (layer_class(name).__doc__ or "").strip().splitlines()
        print(f"{name}: {doc[0] if doc else ''}")
    return 0


def _check_methods(methods: Sequence[str], option: str) -> None:
    from safetrack.safety import layer_names

    unknown = [m for m in methods if m not in layer_names()]
    if unknown or not methods:
        raise SafetrackError(
            f"{option}: unknown method(s) {unknown}; choose from {', '.join(layer_names())}"
        )


def cmd_scenarios(args: argparse.Namespace) -> int:
    from safetrack.config import builtin_scenarios

    for name, description in builtin_scenarios().items():
        marker = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name}{marker}: {description}")
    return 0


def _realistic(args: argparse.Namespace) -> tuple[tuple[str, Any], ...]:
    """The real-robot profile's overrides when ``--realistic`` is given, and ``--physics``
    (before any --set)."""
    physics = getattr(args, "physics", None)
    chosen = () if physics is None else (("physics", physics),)
    if not getattr(args, "realistic", False):
        return chosen
    from safetrack.config.realistic import realistic_overrides

    return (*realistic_overrides(getattr(args, "robot", "omni") or "omni"), *chosen)


def _campaign_settings(args: argparse.Namespace, barn_worlds: tuple[str, ...] = ()) -> Any:
    """The validated AuditSettings of an audit or bench command line."""
    from safetrack.campaigns.audit import AuditSettings
    from safetrack.config.overrides import parse_override
    from safetrack.world.generate import KINDS, KINDS_3D, KINDS_DYNAMIC

    if args.runs < 1:
        raise SafetrackError(f"--runs: must be >= 1 (got {args.runs})")
    if args.runs > MAX_RUNS:
        raise SafetrackError(
            f"--runs: {args.runs:,} runs are over the limit of {MAX_RUNS:,} per campaign "
            "(days of computing); split the campaign by --seed"
        )
    if args.seed < 0:
        raise SafetrackError(
            f"--seed: must be >= 0 (got {args.seed}); seeds are whole numbers >= 0"
        )
    if args.jobs < 1:
        raise SafetrackError(f"--jobs: must be >= 1 (got {args.jobs})")
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    known = KINDS + KINDS_DYNAMIC + KINDS_3D
    unknown = [k for k in kinds if k not in known]
    if unknown or not kinds:
        raise SafetrackError(f"--kinds: unknown kind(s) {unknown}; choose from {', '.join(known)}")
    if getattr(args, "robot", "omni") != "omni" and any(k in KINDS_3D for k in kinds):
        raise SafetrackError(
            f"--robot: {args.robot} is a ground robot; the 3-D kinds fly forest3d's double "
            "integrator (leave --robot out)"
        )
    scen = getattr(args, "scen", None)
    if scen is not None:
        from safetrack.mapping.formats import load_movingai_scenarios

        resolution = args.scen_resolution
        if not (math.isfinite(resolution) and resolution > 0):
            raise SafetrackError(f"--scen-resolution: must be > 0 (got {resolution})")
        load_movingai_scenarios(scen, resolution)  # a bad file fails before any run
        kinds = ("scen",)
    return AuditSettings(
        method=getattr(args, "method", AuditSettings.method),
        runs=args.runs,
        seed=args.seed,
        kinds=kinds + (("barn",) if barn_worlds else ()),
        overrides=_realistic(args) + tuple(parse_override(o) for o in args.set),
        barn_worlds=barn_worlds,
        scen_file=str(Path(scen).resolve()) if scen is not None else None,
        scen_resolution=getattr(args, "scen_resolution", 1.0),
        robot=getattr(args, "robot", "omni"),
    )


def _with_progress(total: int, interrupted: str, campaign: Any) -> Any:
    """Run ``campaign(on_row)`` with a progress bar on a terminal; None after Ctrl-C, which
    keeps the finished rows (the message says where and how to resume)."""
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, unit="run", file=sys.stderr)
    try:
        return campaign((lambda row: bar.update(1)) if bar else None)
    except KeyboardInterrupt:
        print(f"safetrack: {interrupted}; run the same command again to resume", file=sys.stderr)
        return None
    finally:
        if bar is not None:
            bar.close()


def cmd_audit(args: argparse.Namespace) -> int:
    from safetrack.campaigns.audit import format_table, run_audit

    out = _out_folder(args.out)
    settings = _campaign_settings(args)
    done = _with_progress(
        args.runs,
        f"audit interrupted; finished rows are kept in {out}/runs.partial.csv",
        lambda on_row: run_audit(settings, out, args.jobs, on_row, args.executor, args.address),
    )
    if done is None:
        return 130
    _, table = done
    print(format_table(table))
    print(
        f"wall time {table['wall_time_s']:.1f} s with {args.jobs} job(s); "
        f"rows in {out}/runs.csv, table in {out}/summary.json"
    )
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from safetrack.campaigns.bench import bench_figure, format_bench_table, run_bench

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    _check_methods(methods, "--methods")
    barn: tuple[str, ...] = ()
    if args.worlds:
        folder = Path(args.worlds)
        barn = tuple(
            str(p) for p in sorted(folder.glob("*.world"), key=lambda p: (len(p.name), p.name))
        )
        if not barn:
            raise SafetrackError(f"--worlds: no .world files in {folder}")
        _check_worlds_load(barn, "--worlds")
    out = _out_folder(args.out)
    base = _campaign_settings(args, barn)
    done = _with_progress(
        args.runs * len(methods),
        f"bench interrupted; finished rows are kept under {out}/",
        lambda on_row: run_bench(
            methods, base, out, args.jobs, args.executor, args.address, on_row
        ),
    )
    if done is None:
        return 130
    _, table = done
    bench_figure(out / "comparison.png", table)
    print(format_bench_table(table))
    print(f"rows in {out}/bench.csv, table in {out}/summary.json, figure {out}/comparison.png")
    return 0


def _check_worlds_load(worlds: Sequence[str], option: str) -> None:
    """Every world of a campaign loads, before the first run (else: which one, and why)."""
    from safetrack.mapping.formats import load_world_file

    for world in worlds:
        try:
            load_world_file(world)
        except SafetrackError as exc:
            raise SafetrackError(f"{option}: {Path(world).name} does not load: {exc}") from None


def cmd_barn(args: argparse.Namespace) -> int:
    from safetrack.campaigns.audit import run_barn
    from safetrack.campaigns.barn import barn_worlds, format_barn_aggregates
    from safetrack.config.overrides import parse_override

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    _check_methods(methods, "--methods")
    if args.jobs < 1:
        raise SafetrackError(f"--jobs: must be >= 1 (got {args.jobs})")
    worlds = barn_worlds(args.folder)
    _check_worlds_load(worlds, "DIR")
    overrides = (*_realistic(args), *(parse_override(o) for o in args.set))
    out = _out_folder(args.out)
    done = _with_progress(
        len(worlds) * len(methods),
        f"barn campaign interrupted; finished rows are kept under {out}/",
        lambda on_row: run_barn(
            worlds, methods, out, args.jobs, args.footprint, overrides, on_row, args.robot
        ),
    )
    if done is None:
        return 130
    for method, agg in done.items():
        print(format_barn_aggregates(method, agg))
    print(f"every run in {out}/runs.csv, aggregates in {out}/summary.json")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from safetrack.io.replay import bag_limits, limits_from, read_limits, replay

    out = _out_folder(args.out)
    limits = limits_from(
        read_limits(args.limits),
        bag_limits(args.bag),
        max_speed=args.max_speed,
        max_acceleration=args.max_acceleration,
        deceleration=args.deceleration,
        footprint_radius=args.footprint,
        trusted_range=args.trusted_range,
    )
    report = replay(args.bag, out, limits, args.scan_topic, args.pose_topic, not args.no_figure)
    moments = report["uncertified_moments"]
    print(
        f"{report['checked']} poses checked against {report['scans']} scans: "
        f"{len(moments)} uncertified moment(s), {report['uncertified_samples']} samples"
    )
    for m in moments[:10]:
        print(
            f"  {m['start']:.2f}–{m['end']:.2f} s: least slack {m['least_slack']:.3f} m at "
            f"{m['at']:.2f} s ({m['speed']:.2f} m/s, scan {m['scan_index']})"
        )
    print(f"report in {out}/replay.json" + ("" if args.no_figure else f", figure {out}/replay.png"))
    return 0


COMMANDS = {
    "run": cmd_run,
    "scenarios": cmd_scenarios,
    "methods": cmd_methods,
    "audit": cmd_audit,
    "bench": cmd_bench,
    "barn": cmd_barn,
    "replay": cmd_replay,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; bad input exits with code 2 and one line on stderr, never a traceback."""
    try:
        args = _build_parser().parse_args(argv)
        logging.basicConfig(
            level=logging.INFO if args.verbose else logging.WARNING,
            format="%(levelname)s %(name)s: %(message)s",
        )
        return COMMANDS[args.command](args)
    except SafetrackError as exc:
        print(f"safetrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("safetrack: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader (e.g. `| head`) went away; nothing is wrong with the run.
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115
        return 0
    except (OSError, MemoryError, RuntimeError) as exc:
        print(f"safetrack: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
