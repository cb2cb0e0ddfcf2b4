"""The learning law on the paper's scenario and on settings nobody tuned for, as one table.

    python -m benchmarks.settings                  # 40 iterations, inertia x5 at 26
    python -m benchmarks.settings --long 3000      # long runs without a change of dynamics
    python -m benchmarks.settings --law paper      # the paper's literal law (or eq10: ours with Eq. 10's error)

Each setting is a ``cmp-lab reproduce`` command line, parsed by that command's own parser, so
the numbers are the ones ``cmp-lab reproduce SETTING`` prints (its metrics.json keys). The
settings are issue 9's; add your own with ``--setting "--radius 0.7 --link-mass 2"``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor

SETTINGS = [
    "",
    "--radius 0.5 --n-targets 6 --angle-offset-deg 13",
    "--radius 0.9 --n-targets 16",
    "--link-mass 2 --inertia-scale 3",
    "--link-mass 0.3",
    "--seed 7",
    "--gravity",
]


def _measure(setting: str, law: str, long: int | None) -> dict:
    import numpy as np

    from app import reproduce
    from cmp.experiments import run_reaching
    from cmp.wall_test import run_wall

    parser = argparse.ArgumentParser()
    reproduce.add_arguments(parser)
    extra = ["--iterations", str(long), "--no-bump"] if long else []
    args = parser.parse_args(shlex.split(setting) + ["--law", law, *extra])
    scenario = reproduce.scenario_from_args(args)
    t0 = time.perf_counter()
    bump = None if args.no_bump else args.bump_at
    r = run_reaching(scenario, args.iterations, bump, args.inertia_scale, args.mass_scale)
    wall = run_wall(scenario, target=0, tp_weights=r.tp_weights_pre_bump[0]) if not long else None
    seconds = time.perf_counter() - t0
    out = {
        "setting": setting or "(paper)",
        "mean_25_mm": float(r.mean_rms[24]) * 1e3,
        "worst_25_mm": float(r.worst_rms[24]) * 1e3,
        "to_1cm": r.iterations_to(0.01),
        "readapt": r.readapt_iterations(),
        "posture_rad": float(np.nanmax(r.posture)),
        "tp_vs_id": float(np.nanmedian(r.tp_vs_id)),
        "diverged": int(sum(d is not None for row in r.diverged for d in row)),
        "seconds": seconds,
    }
    if wall is not None:
        out |= {"wall_ratio": wall.ratio, "high_gain_rms_mm": wall.high_gain_free.rms_error * 1e3}
    if long:
        after = r.mean_rms[25:]
        out |= {
            "long_max_mm": float(after.max()) * 1e3,
            "long_ratio": float(after.max() / r.mean_rms[24]),
            "long_at": int(np.argmax(after)) + 26,
            "last_mm": float(r.mean_rms[-1]) * 1e3,
        }
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    from cmp.experiments import LAWS

    p.add_argument("--law", default="cmp-lab", choices=sorted(LAWS))
    p.add_argument("--long", type=int, default=None, help="long runs of this many iterations, no bump")
    p.add_argument("--setting", action="append", help="a reproduce command line (repeatable); default issue 9's")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", action="store_true", help="print JSON lines instead of a table")
    args = p.parse_args()
    settings = args.setting or SETTINGS
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(_measure, settings, [args.law] * len(settings), [args.long] * len(settings)))
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    cols = ["setting", "mean_25_mm", "worst_25_mm", "to_1cm", "readapt", "posture_rad", "tp_vs_id", "diverged"]
    cols += ["long_max_mm", "long_ratio", "long_at", "last_mm"] if args.long else ["wall_ratio", "high_gain_rms_mm"]
    cols.append("seconds")

    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    table = [cols] + [[fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(cols))]
    for row in table:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
