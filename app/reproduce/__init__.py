"""``cmp-lab reproduce``: every experiment of the paper, its figures (:mod:`.figures`), metrics
(:mod:`.metrics`) and a comparison table (:mod:`.table`)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.reproduce.generalisation import fig4, generalisation_metrics
from app.reproduce.learning_options import add_learning_arguments, with_learning
from app.reproduce.metrics import _finite, metrics
from app.reproduce.pipeline import Pipeline, Run
from app.reproduce.table import table
from cmp.errors import ParameterError
from cmp.experiments import LAWS, ReachingResult, ReachingScenario
from cmp.generalisation_experiment import STARTS, GeneralisationResult, database_from_reaching, run_generalisation
from cmp.robots import ROBOTS, RobotParams
from cmp.stability import SampledLoop


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default ./reproduction)")
    p.add_argument(
        "--robot",
        default="planar3",
        help=f"the robot: {', '.join(ROBOTS)} (default planar3, the paper's), or a path to a .urdf file",
    )
    p.add_argument("--ee-frame", default=None, help="the end-effector frame (a URDF robot's; the presets have theirs)")
    p.add_argument("--package-dir", default=None, help="where a URDF's package:// paths resolve")
    p.add_argument(
        "--armature",
        type=float,
        default=None,
        help="reflected rotor inertia of every joint of a URDF robot [kg m^2] (default 0.1, see README)",
    )
    p.add_argument(
        "--gravity-compensation",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the controller adds the nominal model's g(q) (default: on for the 3-D robots)",
    )
    p.add_argument("--payload-kg", type=float, default=0.0, help="a payload at the hand from the bump on [kg] (0)")
    p.add_argument("--iterations", type=int, default=40, help="learning iterations in all (default 40)")
    p.add_argument("--bump-at", type=int, default=26, help="iteration at which the dynamics change (default 26)")
    p.add_argument("--inertia-scale", type=float, default=5.0, help="rotational inertia factor at the bump (5)")
    p.add_argument("--mass-scale", type=float, default=1.0, help="mass factor at the bump (1; try 5)")
    p.add_argument("--radius", type=float, default=None, help="target circle radius [m] (the robot's: 1 planar)")
    p.add_argument("--n-targets", type=int, default=8, help="number of targets (8)")
    p.add_argument("--angle-offset-deg", type=float, default=0.0, help="angle of the first target [deg] (0)")
    p.add_argument("--link-mass", type=float, default=1.0, help="mass of each link [kg] (1)")
    p.add_argument(
        "--gravity",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="gravity (in the plane for the planar arm; default: off planar, on for the 3-D robots)",
    )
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
        help="learning law: cmp-lab (ours, the default: the torque each step lacked, by the robot's model), "
        "eq10 (ours with Eq. 10's error instead) or paper (Eqs. 8-10 as printed: no posture, no lead, "
        "fixed gain, no Q-filter, lambda 0.995)",
    )
    p.add_argument("--compare-laws", action="store_true", help="run every law and print them side by side")
    p.add_argument("--quick", action="store_true", help="3 targets, 12 iterations, bump at 9 (for tests)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="processes to compute in (default 2: the reaching run in two halves, the figures beside "
        "the wall tests; 1: all in this one, in order; the numbers are the same)",
    )
    p.add_argument(
        "--generalisation",
        action="store_true",
        help="also the generalisation experiment: a database of the learned CMPs, held-out targets, fig4.png "
        "(README, Generalisation; about 2.5 s more)",
    )
    add_learning_arguments(p)


def scenario_from_args(args: argparse.Namespace, law: str | None = None) -> ReachingScenario:
    robot = RobotParams(args.robot, ee_frame=args.ee_frame, package_dir=args.package_dir, armature=args.armature)
    base = ReachingScenario.on(robot)
    radius = base.radius if args.radius is None else args.radius
    offset, scale = args.angle_offset_deg, 1.0
    if args.seed is not None:
        rng = np.random.default_rng(args.seed)
        offset += rng.uniform(0, 360.0 / args.n_targets)
        radius *= rng.uniform(0.9, 1.1)
        scale = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    arm = base.arm
    if robot.is_planar:
        arm = replace(arm, link_mass=args.link_mass * scale)
    elif scale != 1.0:  # a URDF's links keep their own masses: the seed scales them all
        arm = replace(arm, mass_scale=scale)
    if args.gravity is not None:
        arm = replace(arm, gravity=args.gravity)
    compensation = arm.gravity_compensation if args.gravity_compensation is None else args.gravity_compensation
    arm = replace(arm, gravity_compensation=arm.gravity and compensation)
    return replace(
        base,
        radius=radius,
        n_targets=args.n_targets,
        angle_offset_deg=offset,
        arm=arm,
        cmp=with_learning(LAWS[law or args.law], args),
    )


def _warn_if_unstable(scenario: ReachingScenario) -> None:
    """One line on stderr when the sampled loop of Eq. (8) is unstable at the start posture
    (:mod:`cmp.stability`): the run will diverge, and says so in its numbers."""
    arm = scenario.make_robot()
    sim = scenario.cmp.sim
    radius = SampledLoop(arm, scenario.initial_configuration(arm)[None], sim.dt, sim.substeps).radius(
        scenario.cmp.gains
    )
    if radius >= 1.0:
        print(
            f"cmp-lab reproduce: warning: the control loop is unstable at the start (spectral radius {radius:.3g} "
            f"at {sim.dt:g} s): expect divergences; a URDF's light joints may need --armature",
            file=sys.stderr,
        )


GENERALISATION_ITERATIONS = 10
"""Learning iterations at every held-out target of the generalisation experiment (the first try is 1)."""


def _generalisation_executions(args: argparse.Namespace) -> int:
    return 0 if not args.generalisation else GENERALISATION_ITERATIONS * len(STARTS) * 2 * args.n_targets


def _generalise(scenario: ReachingScenario, reaching: ReachingResult, bar) -> tuple[dict, GeneralisationResult | None]:
    """The generalisation block (README, *Generalisation*), or why there is none."""
    bar.set_description("generalisation")
    start = bar.n

    def progress(done: int, total: int) -> None:
        bar.update(start + done - bar.n)

    try:
        g = run_generalisation(
            scenario, database_from_reaching(scenario, reaching), GENERALISATION_ITERATIONS, progress=progress
        )
    except ParameterError as exc:  # too few stored CMPs, or held-out targets too far from them
        return {"error": str(exc)}, None
    return generalisation_metrics(g), g


def _one_law(
    args: argparse.Namespace, law: str, bar, pipeline: Pipeline, figures: Path | None
) -> tuple[dict, Callable[[], None]]:
    """One law's experiments and metrics; the figures into ``figures`` (None: none). Returns the
    metrics and a function that waits until the figures are written."""
    scenario = scenario_from_args(args, law)
    _warn_if_unstable(scenario)
    t0 = time.perf_counter()
    bump = None if args.no_bump else (args.bump_at or None)
    run = Run(args.iterations, bump, args.inertia_scale, args.mass_scale, args.payload_kg)
    outcome, drawn = pipeline.run(scenario, run, bar.update, figures)
    bar.update(2)  # the wall tests
    seconds = time.perf_counter() - t0  # the paper's experiments, without the generalisation
    m = metrics(outcome.reaching, outcome.wall, scenario, seconds, law, outcome.wall_1khz)
    if args.generalisation and law == args.law:  # the main law's CMPs: the others are for comparison
        t1 = time.perf_counter()
        m["generalisation"], g = _generalise(scenario, outcome.reaching, bar)
        m["generalisation"]["seconds"] = time.perf_counter() - t1
        if figures is not None and g is not None:
            drawn = pipeline.also(drawn, fig4, g, figures / "fig4.png")
        bar.set_description("learning")
    return m, drawn


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    if args.quick:
        args.n_targets, args.iterations, args.bump_at = min(args.n_targets, 3), min(args.iterations, 12), 9
    if args.workers < 1:
        raise ParameterError(f"--workers must be at least 1, got {args.workers}")
    laws = sorted(LAWS, key=lambda law: law != args.law) if args.compare_laws else [args.law]
    columns: dict[str, dict] = {}
    args.out.mkdir(parents=True, exist_ok=True)
    pipeline = Pipeline(args.workers, not args.no_figures)  # forks its worker now, before any physics
    try:
        total = len(laws) * (args.n_targets * args.iterations + 2) + _generalisation_executions(args)
        with tqdm(total=total, desc="learning", unit="exec") as bar:
            waits = []
            for law in laws:
                figures = args.out if law == args.law and not args.no_figures else None
                m, drawn = _one_law(args, law, bar, pipeline, figures)
                waits.append(drawn)
                columns[law] = m
                name = "metrics.json" if law == args.law else f"metrics_{law}.json"
                (args.out / name).write_text(json.dumps(m, indent=2, default=_finite) + "\n")
            for drawn in waits:
                drawn()
    finally:
        pipeline.close()
    print(table(columns, args.inertia_scale, args.mass_scale, args.payload_kg))
    seconds = columns[args.law]["seconds"]
    generalised = "error" not in columns[args.law].get("generalisation", {"error": "not run"})
    print(
        f"\n{seconds:.1f} s ({args.law} law); wrote {args.out / 'metrics.json'}"
        + ("" if args.no_figures else f" and fig1-{4 if generalised else 3}.png")
    )
    return 0
