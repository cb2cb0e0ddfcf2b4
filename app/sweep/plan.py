"""A sweep's plan: its runs from the command line and the TOML file, each checked before any starts.

Checking a run builds its scenario as ``cmp-lab reproduce`` would (:func:`app.reproduce.scenario_from_args`),
so that a value out of range is the :mod:`cmp` dataclasses' own :class:`~cmp.errors.ParameterError`
(the one source of every range), and the change of dynamics at the bump is checked by
:class:`cmp.arm.ArmParams` the same way.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

from app.reproduce import scenario_from_args
from app.sweep.grid import Axis, RunSpec, SweepError, axes_from, load_config, reproduce_parser, runs
from cmp.errors import CMPError


@dataclass(frozen=True)
class Plan:
    axes: list[Axis]
    specs: list[RunSpec]

    @property
    def swept(self) -> list[str]:
        """The parameters that take more than one value (the figure's axes)."""
        return [a.option.name for a in self.axes if len({dict(s.params)[a.option.name] for s in self.specs}) > 1]


def plan(args: argparse.Namespace) -> Plan:
    """The runs of ``cmp-lab sweep`` arguments, checked; :class:`SweepError` for bad input."""
    config = load_config(args.config) if args.config else {}
    n_random = args.random if args.random is not None else config.get("random", 0)
    seed = args.seed if args.seed is not None else config.get("seed", 0)
    if not isinstance(n_random, int) or isinstance(n_random, bool) or n_random < 0:
        raise SweepError(f"random takes a number of runs >= 0, got {n_random!r}")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise SweepError(f"seed takes an integer, got {seed!r}")
    axes = axes_from(args.param, config)
    if not axes:
        raise SweepError("nothing to sweep: give --param name=values or a --config file with [params]")
    specs = runs(axes, n_random, seed)
    check(specs)
    return Plan(axes, specs)


def check(specs: list[RunSpec]) -> None:
    """Every run's scenario builds, or :class:`SweepError` naming the first that does not."""
    parser = reproduce_parser()
    for spec in specs:
        try:
            args = parser.parse_args(spec.argv)
            scenario = scenario_from_args(args)
            arm = scenario.arm
            bump = None if args.no_bump else (args.bump_at or None)
            if args.iterations < 1:  # as run_reaching checks it, before it starts
                raise SweepError("iterations must be at least 1")
            if bump is not None:
                if bump < 2:
                    raise SweepError(f"bump_at must be >= 2 or 0 (no change), got {bump}")
                replace(  # the arm after the change of dynamics, checked by ArmParams
                    arm,
                    inertia_scale=arm.inertia_scale * args.inertia_scale,
                    mass_scale=arm.mass_scale * args.mass_scale,
                    payload_kg=arm.payload_kg + args.payload_kg,
                )
        except (CMPError, SweepError) as exc:
            where = ", ".join(f"{k}={v}" for k, v in spec.params)
            raise SweepError(f"{exc} (run {where})") from None
        except (OSError, RuntimeError, ValueError) as exc:  # a robot file that does not load
            raise SweepError(f"{type(exc).__name__}: {exc} (run {spec.command})") from None
