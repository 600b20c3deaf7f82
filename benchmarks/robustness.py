"""Robustness study: the audit under imperfect sensing and actuation.

``--method pbf`` (the paper's governor): each perturbation with and without the margin that
restores safety; writes docs/robustness_results.md. ``--method moving-governor``: each
real-robot term alone and all together, the layer told each bound and nothing else (only
derived margins), checked against the true geometry; writes docs/robustness_moving.md.

Run: python benchmarks/robustness.py --runs 60 --jobs 2 [--method moving-governor]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from safetrack.campaigns.audit import AuditSettings, run_audit
from safetrack.config.realistic import TERMS, realistic_overrides
from safetrack.plant import PAPER_GAIN, PAPER_LYAPUNOV, omni_lti_system
from safetrack.regulator.design import design_output_regulator, saturation_distance_cap

NO_GAP = (("sensing.gap_margin", False), ("safety.certified", False))
#: The study is of the paper's governor on the robot it was written for (no speed or
#: acceleration limit), as when docs/robustness_results.md was measured.
PAPER = (("robot.max_speed", None), ("robot.max_acceleration", None))
#: name -> (perturbation overrides, margin overrides that restore safety)
STUDIES: dict[str, tuple[tuple[tuple[str, object], ...], tuple[tuple[str, object], ...]]] = {
    "nominal (360 beams)": ((), ()),
    "range noise σ = 5 cm": ((("sensing.noise_std", 0.05),), (("sensing.noise_k", 5.0),)),
    "dropouts 20 %": ((("sensing.dropout", 0.2),), ()),
    "36 beams": ((("sensing.n_beams", 36), ("sensing.trusted_range", 2.5)), ()),
    "mass, inertia +20 %": ((("robot.mismatch.mass", 0.2), ("robot.mismatch.inertia", 0.2)), ()),
    "mass, inertia −20 %": ((("robot.mismatch.mass", -0.2), ("robot.mismatch.inertia", -0.2)), ()),
    "input saturation 1 m/s²": (
        (("robot.input_limit", 1.0),),
        (("safety.saturation_aware", True),),
    ),
    "one-step control delay": (
        (("simulation.control_delay_steps", 1),),
        (("sensing.margin", 0.05),),
    ),
}


#: The moving governor's study: perturbations beyond the profile's, then the profile's terms.
MOVING_STUDIES: dict[str, tuple[tuple[str, object], ...]] = {
    "nominal (360 beams)": (),
    "range noise σ = 5 cm (3σ margin)": (("sensing.noise_std", 0.05), ("sensing.noise_k", 3.0)),
    "dropouts 20 %": (("sensing.dropout", 0.2),),
    "36 beams": (("sensing.n_beams", 36), ("sensing.trusted_range", 2.5)),
    **TERMS,
    "all together (--realistic)": realistic_overrides("omni"),
    "actuator lag τ = 30 ms (not in --realistic)": (("robot.actuator_time_constant", 0.03),),
}


def moving_governor_study(args: argparse.Namespace) -> list[str]:
    """The moving governor under each term alone and all together (certified runs only)."""
    lines = [
        f"Audit of {args.runs} runs per row (seed {args.seed}, circles / polygons / mazes; "
        "the moving governor, omni robot at 2 m/s and 4 m/s², 360-beam lidar unless stated, "
        "footprint 0.2 m); the layer is told each bound and subtracts only the derived margins. "
        "Produced by `python benchmarks/robustness.py --method moving-governor`.",
        "",
        "| perturbation | certified runs | reached | timeouts | map-blocked | runs with "
        "collision | min true clearance [m] | min invariant | invariant violations |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for number, (name, overrides) in enumerate(MOVING_STUDIES.items()):
        if args.only and not any(part in name for part in args.only.split(",")):
            continue
        settings = AuditSettings(
            runs=args.runs, seed=args.seed, method="moving-governor", overrides=overrides
        )
        slug = f"mg{number:02d}-" + "".join(c if c.isalnum() else "-" for c in name)
        rows, t = run_audit(settings, Path(args.out) / slug, args.jobs)
        certified = sum(str(r.get("certified")) == "True" for r in rows)
        lines.append(
            f"| {name} | {certified}/{t['runs']} | {t['reached_goal']}/{t['runs']} | "
            f"{t['timeouts']} | {t['map_blocked']} | {t['runs_with_collision']} | "
            f"{t['min_true_clearance']:.4f} | {t['min_invariant']:.3g} | "
            f"{t['invariant_violations']} |"
        )
        print(lines[-1], flush=True)
    return lines


def lyapunov_margin_under_gain_error(gamma: float) -> float:
    """min eigenvalue of Q(γ) = -(A+γBK)ᵀP - P(A+γBK): > 0 means P still certifies (8)."""
    d = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    A_cl = d.system.A + gamma * d.system.B @ d.K
    Q = -(A_cl.T @ d.P + d.P @ A_cl)
    return float(np.min(np.linalg.eigvalsh(0.5 * (Q + Q.T))))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=90)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default="robustness-runs")
    ap.add_argument("--doc", default=None)
    ap.add_argument(
        "--only",
        default="",
        help="the moving governor's rows naming one of these (comma-separated; printed only)",
    )
    ap.add_argument("--method", choices=("pbf", "moving-governor"), default="pbf")
    args = ap.parse_args()
    if args.method == "moving-governor":
        doc = Path(args.doc or "docs/robustness_moving.md")
        lines = moving_governor_study(args)
        if args.only and not args.doc:
            return  # some rows only: printed, the document left as it is
        doc.parent.mkdir(parents=True, exist_ok=True)
        doc.write_text("\n".join(lines) + "\n")
        return
    args.doc = args.doc or "docs/robustness_results.md"
    lines = [
        f"Audit of {args.runs} runs per row (seed {args.seed}, circles / polygons / mazes), "
        "360-beam lidar unless stated, footprint 0.2 m; produced by `python "
        "benchmarks/robustness.py`.",
        "",
        "| perturbation | safety margin | reached | timeouts | map-blocked | runs with "
        "collision | min true clearance [m] | min ΔE |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for number, (name, (perturbation, margin)) in enumerate(STUDIES.items()):
        variants = [("none", perturbation + NO_GAP)]
        restore = perturbation + margin
        variants.append(
            (
                "beam-gap"
                + (" + " + ", ".join(k.split(".")[-1] for k, _ in margin) if margin else ""),
                restore,
            )
        )
        for label, overrides in variants:
            settings = AuditSettings(
                runs=args.runs, seed=args.seed, method="pbf", overrides=PAPER + overrides
            )
            slug = f"{number:02d}-" + "".join(c if c.isalnum() else "-" for c in f"{name}-{label}")
            _, t = run_audit(settings, Path(args.out) / slug, args.jobs)
            lines.append(
                f"| {name} | {label} | {t['reached_goal']}/{t['runs']} | {t['timeouts']} | "
                f"{t['map_blocked']} | {t['runs_with_collision']} | "
                f"{t['min_true_clearance']:.4f} | {t['min_delta_e']:.3g} |"
            )
            print(lines[-1], flush=True)
    lines += [
        "",
        "Lyapunov decrease of P (eq. 25) when the true gain is γ·K (model mismatch: "
        "γ = believed mass / true mass):",
        "",
    ]
    for gamma in (1 / 1.2, 1 / 0.8):
        lines.append(f"* γ = {gamma:.3f}: λmin(Q) = {lyapunov_margin_under_gain_error(gamma):.4f}")
    d = design_output_regulator(omni_lti_system(), K=PAPER_GAIN, P=PAPER_LYAPUNOV)
    lines.append(
        f"* saturation distance cap for 1 m/s²: L·√V_max = {saturation_distance_cap(d, 1.0):.4f} m"
    )
    Path(args.doc).parent.mkdir(parents=True, exist_ok=True)
    Path(args.doc).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
