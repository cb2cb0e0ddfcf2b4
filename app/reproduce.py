"""``cmp-lab reproduce``: every experiment of the paper, its figures, metrics and a comparison table."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cmp.arm import ArmParams
from cmp.experiments import (
    HIGH_GAIN_1KHZ,
    LAWS,
    ReachingResult,
    ReachingScenario,
    WallResult,
    run_reaching,
    run_wall,
)

PAPER = {
    "converged": "perfect matching (Fig. 1)",
    "to_1cm": "a few iterations (Fig. 3)",
    "readapt": "<= 10 iterations",
    "tp_vs_id": "similar shape and amplitude (Fig. 2)",
    "posture": "not reported",
    "ratio": "~9.4 (0.33 vs 0.035 N s)",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default ./reproduction)")
    p.add_argument("--iterations", type=int, default=40, help="learning iterations in all (default 40)")
    p.add_argument("--bump-at", type=int, default=26, help="iteration at which the dynamics change (default 26)")
    p.add_argument("--inertia-scale", type=float, default=5.0, help="rotational inertia factor at the bump (5)")
    p.add_argument("--mass-scale", type=float, default=1.0, help="mass factor at the bump (1; try 5)")
    p.add_argument("--radius", type=float, default=1.0, help="target circle radius [m] (1)")
    p.add_argument("--n-targets", type=int, default=8, help="number of targets (8)")
    p.add_argument("--angle-offset-deg", type=float, default=0.0, help="angle of the first target [deg] (0)")
    p.add_argument("--link-mass", type=float, default=1.0, help="mass of each link [kg] (1)")
    p.add_argument("--gravity", action=argparse.BooleanOptionalAction, default=False, help="gravity in the plane")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="perturb the scenario at random (angle offset, radius +-10%%, link mass x0.5-2)",
    )
    p.add_argument("--no-bump", action="store_true", help="no change of dynamics (for long runs)")
    p.add_argument(
        "--law",
        choices=sorted(LAWS),
        default="cmp-lab",
        help="learning law: cmp-lab (ours, the default) or paper (Eqs. 8-10 as printed: no posture, no lead, "
        "fixed gain, no Q-filter, lambda 0.995)",
    )
    p.add_argument("--compare-laws", action="store_true", help="run both laws and print them side by side")
    p.add_argument("--quick", action="store_true", help="3 targets, 12 iterations, bump at 9 (for tests)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")


def scenario_from_args(args: argparse.Namespace, law: str | None = None) -> ReachingScenario:
    radius, offset, mass = args.radius, args.angle_offset_deg, args.link_mass
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        offset += rng.uniform(0, 360.0 / args.n_targets)
        radius *= rng.uniform(0.9, 1.1)
        mass *= float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    arm = ArmParams(link_mass=mass, gravity=args.gravity)
    cmp_params = LAWS[law or args.law]
    return ReachingScenario(radius=radius, n_targets=args.n_targets, angle_offset_deg=offset, arm=arm, cmp=cmp_params)


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _median(x) -> float | None:
    x = np.asarray(x, float)
    return float(np.nanmedian(x)) if np.any(np.isfinite(x)) else None


def _wall_metrics(wall: WallResult) -> dict:
    g = wall.high_gain_gains
    return {
        "control_period_s": wall.control_period,
        "cmp_impulse_Ns": wall.cmp.impulse,
        "high_gain_impulse_Ns": wall.high_gain.impulse,
        "ratio": wall.ratio,
        "cmp_free_rms_error_m": wall.cmp_free.rms_error,
        "high_gain_free_rms_error_m": wall.high_gain_free.rms_error,
        "accuracy_matched": wall.accuracy_matched,
        "gain_margin": wall.gain_margin,
        "cmp_peak_force_N": float(np.linalg.norm(wall.cmp.force, axis=1).max()),
        "high_gain_peak_force_N": float(np.linalg.norm(wall.high_gain.force, axis=1).max()),
        "high_gain_kp": g.kp,
        "high_gain_kd": g.kd,
        "high_gain_kn": g.kn,
        "high_gain_kq": g.kq,
        "wall_point_m": list(wall.wall.point),
        "wall_normal": list(wall.wall.normal),
    }


def metrics(
    reaching: ReachingResult,
    wall: WallResult,
    scenario: ReachingScenario,
    seconds: float,
    law: str = "cmp-lab",
    wall_1khz: WallResult | None = None,
) -> dict:
    """The numbers of metrics.json, SI units (each defined in the README, *What the numbers mean*)."""
    b = reaching.bump_at
    pre = (b - 1) if b else len(reaching.mean_rms)
    rows = [
        {
            "iteration": i + 1,
            "mean_rms_error_m": float(m),
            "std_rms_error_m": float(s),
            "worst_rms_error_m": float(w),
            "max_error_m": float(x),
            "diverged": [d for d in reaching.diverged[i] if d],
        }
        for i, (m, s, w, x) in enumerate(
            zip(
                reaching.mean_rms,
                reaching.rms_error.std(axis=1),
                reaching.worst_rms,
                reaching.max_error.max(axis=1),
            )
        )
    ]
    out = {
        "law": law,
        "iterations": rows,
        "inertia_bump_iteration": b,
        "converged_mean_rms_error_m": float(reaching.mean_rms[pre - 1]),
        "converged_worst_rms_error_m": float(reaching.rms_error[pre - 1].max()),
        "iterations_to_1cm": reaching.iterations_to(0.01),
        "readapt_iterations": reaching.readapt_iterations(),
        "readapt_iterations_to_2x_pre_bump": reaching.readapt_iterations(2.0),
        "tp_vs_id_relative_rms": _median(reaching.tp_vs_id),
        "tp_vs_id_relative_rms_per_target": [_finite(x) for x in reaching.tp_vs_id],
        "feedback_share": _median(reaching.feedback),
        "feedback_share_per_target": [_finite(x) for x in reaching.feedback],
        "posture_return_rad": _finite(float(np.nanmax(reaching.posture)))
        if np.any(np.isfinite(reaching.posture))
        else None,
        "posture_return_rad_per_target": [_finite(x) for x in reaching.posture],
        "tp_vs_rnea_relative_rms": _median(reaching.tp_vs_rnea),
        "tp_vs_rnea_relative_rms_per_target": [_finite(x) for x in reaching.tp_vs_rnea],
        "wall": _wall_metrics(wall),
        "scenario": {
            "y0_m": list(scenario.y0),
            "radius_m": scenario.radius,
            "n_targets": scenario.n_targets,
            "angle_offset_deg": scenario.angle_offset_deg,
            "period_s": scenario.period,
            "link_mass_kg": scenario.arm.link_mass,
            "gravity": scenario.arm.gravity,
            "gains": vars(scenario.cmp.gains)
            | {
                "alpha_t": scenario.cmp.tp.alpha_t,
                "beta_t": scenario.cmp.tp.beta_t,
                "lead_s": scenario.cmp.tp.lead,
                "lambda": scenario.cmp.tp.regression.lam,
                "n_kernels": scenario.cmp.tp.basis.n,
                "learning_bandwidth_hz": scenario.cmp.tp.learning_bandwidth,
                "adaptive_gain": scenario.cmp.tp.adaptive_gain,
                "learn_null_space": scenario.cmp.tp.learn_null_space,
                "posture_rate": None if scenario.cmp.posture is None else scenario.cmp.posture.rate,
            },
        },
        "seconds": seconds,
    }
    if wall_1khz is not None:
        out["wall_1khz"] = _wall_metrics(wall_1khz)
    if b is None and len(reaching.mean_rms) > 25:
        after = reaching.mean_rms[25:]
        out["long_run"] = {
            "mean_at_25_m": float(reaching.mean_rms[24]),
            "max_mean_after_25_m": float(after.max()),
            "iteration_of_max": int(np.argmax(after)) + 26,
            "ratio_to_iteration_25": float(after.max() / reaching.mean_rms[24]),
        }
    return out


def _cells(m: dict) -> list[str]:
    """One column of the table: our numbers for one law."""
    w, w1 = m["wall"], m.get("wall_1khz")
    r, r2 = m["readapt_iterations"], m["readapt_iterations_to_2x_pre_bump"]
    mm = 1e3

    def pct(x):
        return "n/a" if x is None else f"{x * 100:.1f} %"

    wall = f"{w['ratio']:.1f} ({w['high_gain_impulse_Ns']:.3g} vs {w['cmp_impulse_Ns']:.3g} N s)"
    if not w["accuracy_matched"]:
        wall += f"; high gain tracks at {w['high_gain_free_rms_error_m'] * mm:.1f} mm"
    cells = [
        f"{m['converged_mean_rms_error_m'] * mm:.2f} / {m['converged_worst_rms_error_m'] * mm:.2f} mm",
        str(m["iterations_to_1cm"]),
        ("no change" if m["inertia_bump_iteration"] is None else "not back within the run" if r is None else f"{r}")
        + ("" if r2 is None else f" (to 2x: {r2})"),
        pct(m["tp_vs_id_relative_rms"]),
        pct(m["feedback_share"]),
        "n/a" if m["posture_return_rad"] is None else f"{m['posture_return_rad']:.3f} rad",
        wall,
        f"{w['cmp_free_rms_error_m'] * mm:.2f} vs {w['high_gain_free_rms_error_m'] * mm:.2f} mm",
    ]
    if w1 is not None:
        cells.append(f"{w1['ratio']:.0f} (Kp {w1['high_gain_kp']:.3g}, {w1['high_gain_free_rms_error_m'] * mm:.2f} mm)")
    if "long_run" in m:
        lr = m["long_run"]
        peak = f"max {lr['max_mean_after_25_m'] * mm:.2f} mm at {lr['iteration_of_max']}"
        cells.append(f"{lr['ratio_to_iteration_25']:.2f} ({peak})")
    return cells


def table(columns: dict[str, dict], inertia: float, mass: float) -> str:
    """The paper's claims beside ours (one column per law), as aligned plain text."""
    first = next(iter(columns.values()))
    change = f"inertia x{inertia:g}" + (f", mass x{mass:g}" if mass != 1 else "")
    w = first["wall"]
    labels = [
        "tracking after learning (mean / worst RMS)",
        "iterations until mean RMS < 1 cm",
        f"re-adaptation after {change}, iterations",
        "TP vs inverse dynamics of the desired motion",
        "feedback share of the applied torque",
        "posture return |q(T) - q(0)|, worst target",
        f"wall impulse high gain / CMP, both at {w['control_period_s'] * 1e3:g} ms control",
        "free-space RMS, CMP vs high gain",
    ]
    paper = [
        PAPER["converged"],
        PAPER["to_1cm"],
        PAPER["readapt"],
        PAPER["tp_vs_id"],
        "",
        PAPER["posture"],
        PAPER["ratio"],
        "similar",
    ]
    if "wall_1khz" in first:
        labels.append("wall ratio, high gain at 1 kHz, accuracy-matched")
        paper.append("")
    if "long_run" in first:
        labels.append("long run: max mean after it. 25 / mean at 25")
        paper.append("")
    cols = {law: _cells(m) for law, m in columns.items()}
    rows = [("claim", "paper", *(f"ours ({law} law)" for law in cols))]
    rows += [(lab, pap, *(c[i] for c in cols.values())) for i, (lab, pap) in enumerate(zip(labels, paper))]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(wd) for c, wd in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines)


def _one_law(args: argparse.Namespace, law: str, bar) -> tuple[dict, ReachingScenario, ReachingResult, WallResult]:
    scenario = scenario_from_args(args, law)
    t0 = time.perf_counter()
    start = bar.n

    def progress(done: int, total: int) -> None:
        bar.update(start + done - bar.n)

    bump = None if args.no_bump else (args.bump_at or None)
    reaching = run_reaching(scenario, args.iterations, bump, args.inertia_scale, args.mass_scale, progress=progress)
    bar.set_description("wall test")
    weights = reaching.tp_weights_pre_bump[0]
    wall = run_wall(replace(scenario), target=0, tp_weights=weights)
    wall_1khz = run_wall(replace(scenario), target=0, tp_weights=weights, baseline_sim=HIGH_GAIN_1KHZ)
    bar.update(2)
    bar.set_description("learning")
    seconds = time.perf_counter() - t0
    return metrics(reaching, wall, scenario, seconds, law, wall_1khz), scenario, reaching, wall


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.quick:
        args.n_targets, args.iterations, args.bump_at = min(args.n_targets, 3), min(args.iterations, 12), 9
    laws = sorted(LAWS, key=lambda law: law != args.law) if args.compare_laws else [args.law]
    columns: dict[str, dict] = {}
    args.out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(laws) * (args.n_targets * args.iterations + 2), desc="learning", unit="exec") as bar:
        for law in laws:
            m, scenario, reaching, wall = _one_law(args, law, bar)
            columns[law] = m
            if law == args.law:
                (args.out / "metrics.json").write_text(json.dumps(m, indent=2, default=_finite) + "\n")
                if not args.no_figures:
                    from app import figures

                    figures.save_all(args.out, scenario, reaching, wall)
            else:
                (args.out / f"metrics_{law}.json").write_text(json.dumps(m, indent=2, default=_finite) + "\n")
    print(table(columns, args.inertia_scale, args.mass_scale))
    seconds = columns[args.law]["seconds"]
    print(
        f"\n{seconds:.1f} s ({args.law} law); wrote {args.out / 'metrics.json'}"
        + ("" if args.no_figures else " and fig1-3.png")
    )
    return 0
