"""Comparison campaigns: methods × worlds × seeds in the same harness (same robot, lidar, maps
and planner; only the safety layer differs)."""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from safetrack.campaigns.audit import (
    CSV_FIELDS,
    TIMING_FIELDS,
    AuditSettings,
    check_settings,
    read_rows,
    run_audit,
    write_rows,
)
from safetrack.io.output import write_summary


def run_bench(
    methods: Sequence[str],
    base: AuditSettings,
    out: Path,
    jobs: int = 1,
    executor: str = "local",
    address: str | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Any]]]:
    """One audit per method into out/<method>/, then the comparison table and bench.csv.
    Every method's settings are checked before the first run (:func:`check_settings`)."""
    all_rows: list[dict[str, Any]] = []
    table: dict[str, dict[str, Any]] = {}
    # (each layer's steps timed alone: the comparison's step-time columns)
    campaigns = [dataclasses.replace(base, method=m, time_layers=True) for m in methods]
    for settings in campaigns:
        check_settings(settings)
    for method, settings in zip(methods, campaigns, strict=True):
        rows, _ = run_audit(settings, out / method, jobs, on_row, executor, address)
        timings = read_rows(out / method / "timings.csv")
        for r in rows:
            r = dict(r)
            r["method"] = method
            r.update(timings.get(int(r["index"]), {}))
            all_rows.append(r)
        table[method] = method_summary([r for r in all_rows if r["method"] == method])
    write_rows(out / "bench.csv", all_rows, [*CSV_FIELDS, *TIMING_FIELDS[1:]])
    write_summary(out / "summary.json", table)
    return all_rows, table


def _num(value: Any) -> float | None:
    if value in (None, ""):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def method_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per method: success / collision / timeout rates, time to goal, path length, least true
    clearance, and the safety layer's compute time per control step (median, p99)."""
    n = len(rows)

    def rate(outcome: str) -> float:
        return sum(r["outcome"] == outcome for r in rows) / n if n else math.nan

    def med(key: str, only_reached: bool = False) -> float | None:
        vals = [
            v
            for r in rows
            if (not only_reached or r["outcome"] == "reached")
            if (v := _num(r.get(key))) is not None
        ]
        return statistics.median(vals) if vals else None

    clear = [v for r in rows if (v := _num(r.get("min_true_clearance"))) is not None]
    p99 = [v for r in rows if (v := _num(r.get("step_time_p99_us"))) is not None]
    return {
        "runs": n,
        "success": rate("reached"),
        "collision": rate("collision"),
        # Runs with a contact while the robot moved (docs/moving_obstacles.md).
        "at_fault": sum((_num(r.get("at_fault_collisions")) or 0) > 0 for r in rows) / n
        if n
        else math.nan,
        "timeout": rate("timeout") + rate("map-blocked"),
        "median_time_to_goal_s": med("time_to_goal", True),
        "median_path_length_m": med("path_length", True),
        "min_true_clearance_m": min(clear) if clear else None,
        "step_time_median_us": med("step_time_median_us"),
        "step_time_p99_us": statistics.median(p99) if p99 else None,
    }


def format_bench_table(table: dict[str, dict[str, Any]]) -> str:
    head = (
        "method",
        "runs",
        "success",
        "collision",
        "at fault",
        "timeout",
        "t_goal [s]",
        "path [m]",
        "min clear [m]",
        "step med [µs]",
        "step p99 [µs]",
    )
    lines = [" | ".join(head), " | ".join("---" for _ in head)]
    for method, t in table.items():
        lines.append(
            " | ".join(
                [
                    method,
                    str(t["runs"]),
                    f"{t['success']:.1%}",
                    f"{t['collision']:.1%}",
                    f"{t.get('at_fault', 0.0):.1%}",
                    f"{t['timeout']:.1%}",
                    _f(t["median_time_to_goal_s"], ".1f"),
                    _f(t["median_path_length_m"], ".1f"),
                    _f(t["min_true_clearance_m"], ".3f"),
                    _f(t["step_time_median_us"], ".1f"),
                    _f(t["step_time_p99_us"], ".1f"),
                ]
            )
        )
    return "\n".join(lines)


def _f(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def bench_figure(path: Path, table: dict[str, dict[str, Any]]) -> None:
    """Success against median time to goal, and step-time bars (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    for method, t in table.items():
        if t["median_time_to_goal_s"] is not None:
            label = f"{method} ({t['collision']:.0%} collisions)"
            ax0.scatter(t["median_time_to_goal_s"], t["success"], s=60, label=label)
    ax0.legend(fontsize=8, loc="lower right")
    ax0.set_xlabel("median time to goal [s]")
    ax0.set_ylabel("success rate")
    ax0.set_ylim(0, 1.05)
    ax0.set_title("success vs time to goal")
    names = list(table)
    med = [table[m]["step_time_median_us"] or 0 for m in names]
    p99 = [table[m]["step_time_p99_us"] or 0 for m in names]
    x = range(len(names))
    ax1.bar([i - 0.2 for i in x], med, width=0.4, label="median")
    ax1.bar([i + 0.2 for i in x], p99, width=0.4, label="p99")
    ax1.set_xticks(list(x), names)
    ax1.set_yscale("log")
    ax1.set_ylabel("safety-layer compute per step [µs]")
    ax1.legend()
    ax1.set_title("control-step compute time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["bench_figure", "format_bench_table", "method_summary", "run_bench"]
