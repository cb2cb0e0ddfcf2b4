"""``cmp-lab reproduce``: every experiment of the paper, its figures, metrics and a comparison table."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cmp.arm import ArmParams
from cmp.experiments import ReachingResult, ReachingScenario, WallResult, run_reaching, run_wall

PAPER = {
    "converged": "perfect matching (Fig. 1)",
    "to_1cm": "a few iterations (Fig. 3)",
    "readapt": "<= 10 iterations",
    "tp_vs_rnea": "similar shape and amplitude (Fig. 2)",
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
    p.add_argument("--quick", action="store_true", help="3 targets, 12 iterations, bump at 9 (for tests)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")


def scenario_from_args(args: argparse.Namespace) -> ReachingScenario:
    radius, offset, mass = args.radius, args.angle_offset_deg, args.link_mass
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        offset += rng.uniform(0, 360.0 / args.n_targets)
        radius *= rng.uniform(0.9, 1.1)
        mass *= float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    arm = ArmParams(link_mass=mass, gravity=args.gravity)
    return ReachingScenario(radius=radius, n_targets=args.n_targets, angle_offset_deg=offset, arm=arm)


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def metrics(reaching: ReachingResult, wall: WallResult, scenario: ReachingScenario, seconds: float) -> dict:
    """The numbers of metrics.json, SI units."""
    b = reaching.bump_at
    pre = (b - 1) if b else len(reaching.mean_rms)
    rows = [
        {
            "iteration": i + 1,
            "mean_rms_error_m": float(m),
            "std_rms_error_m": float(s),
            "max_error_m": float(x),
            "diverged": [d for d in reaching.diverged[i] if d],
        }
        for i, (m, s, x) in enumerate(
            zip(reaching.mean_rms, reaching.rms_error.std(axis=1), reaching.max_error.max(axis=1))
        )
    ]
    return {
        "iterations": rows,
        "inertia_bump_iteration": b,
        "converged_mean_rms_error_m": float(reaching.mean_rms[pre - 1]),
        "converged_worst_rms_error_m": float(reaching.rms_error[pre - 1].max()),
        "iterations_to_1cm": reaching.iterations_to(0.01),
        "readapt_iterations": reaching.readapt_iterations(),
        "readapt_iterations_to_2x_pre_bump": reaching.readapt_iterations(2.0),
        "tp_vs_rnea_relative_rms": float(np.median(reaching.tp_vs_rnea)),
        "tp_vs_rnea_relative_rms_per_target": [float(x) for x in reaching.tp_vs_rnea],
        "wall": {
            "cmp_impulse_Ns": wall.cmp.impulse,
            "high_gain_impulse_Ns": wall.high_gain.impulse,
            "ratio": wall.ratio,
            "cmp_free_rms_error_m": wall.cmp_free.rms_error,
            "high_gain_free_rms_error_m": wall.high_gain_free.rms_error,
            "cmp_peak_force_N": float(np.linalg.norm(wall.cmp.force, axis=1).max()),
            "high_gain_peak_force_N": float(np.linalg.norm(wall.high_gain.force, axis=1).max()),
            "high_gain_kp": wall.high_gain_gains.kp,
            "high_gain_kd": wall.high_gain_gains.kd,
            "wall_point_m": list(wall.wall.point),
            "wall_normal": list(wall.wall.normal),
        },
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
            },
        },
        "seconds": seconds,
    }


def table(m: dict, inertia: float, mass: float) -> str:
    """The paper's claims beside ours, as aligned plain text."""
    w = m["wall"]
    r, r2 = m["readapt_iterations"], m["readapt_iterations_to_2x_pre_bump"]
    change = f"inertia x{inertia:g}" + (f", mass x{mass:g}" if mass != 1 else "")
    rows = [
        ("claim", "paper", "ours"),
        (
            "tracking after learning (mean / worst RMS)",
            PAPER["converged"],
            f"{m['converged_mean_rms_error_m'] * 1e3:.2f} / {m['converged_worst_rms_error_m'] * 1e3:.2f} mm",
        ),
        ("iterations until mean RMS < 1 cm", PAPER["to_1cm"], str(m["iterations_to_1cm"])),
        (
            f"re-adaptation after {change}",
            PAPER["readapt"],
            ("not back to the pre-bump level within the run" if r is None else f"{r} iterations")
            + ("" if r2 is None else f"; to 2x that level: {r2}"),
        ),
        (
            "learned TP vs ideal (RNEA) torques",
            PAPER["tp_vs_rnea"],
            f"{m['tp_vs_rnea_relative_rms'] * 100:.1f} % relative RMS (median)",
        ),
        (
            "wall impulse, high gain / CMP",
            PAPER["ratio"],
            f"{w['ratio']:.1f} ({w['high_gain_impulse_Ns']:.3g} vs {w['cmp_impulse_Ns']:.3g} N s)",
        ),
        (
            "free-space RMS, CMP vs high gain",
            "similar",
            f"{w['cmp_free_rms_error_m'] * 1e3:.2f} vs {w['high_gain_free_rms_error_m'] * 1e3:.2f} mm",
        ),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["  ".join(c.ljust(wd) for c, wd in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.quick:
        args.n_targets, args.iterations, args.bump_at = min(args.n_targets, 3), min(args.iterations, 12), 9
    scenario = scenario_from_args(args)
    t0 = time.perf_counter()
    with tqdm(total=args.n_targets * args.iterations + 1, desc="learning", unit="exec") as bar:

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        reaching = run_reaching(
            scenario, args.iterations, args.bump_at or None, args.inertia_scale, args.mass_scale, progress=progress
        )
        bar.set_description("wall test")
        wall = run_wall(replace(scenario), target=0, tp_weights=reaching.tp_weights_pre_bump[0])
        bar.update(1)
    seconds = time.perf_counter() - t0
    m = metrics(reaching, wall, scenario, seconds)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "metrics.json").write_text(json.dumps(m, indent=2, default=_finite) + "\n")
    if not args.no_figures:
        from app import figures

        figures.save_all(args.out, scenario, reaching, wall)
    print(table(m, args.inertia_scale, args.mass_scale))
    print(f"\n{seconds:.1f} s; wrote {args.out / 'metrics.json'}" + ("" if args.no_figures else " and fig1-3.png"))
    return 0
