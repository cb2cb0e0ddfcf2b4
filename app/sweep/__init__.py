"""``cmp-lab sweep``: many ``reproduce`` experiments over a grid (or random draws) of their
parameters, on this machine's cores or on a Ray cluster, into ``OUT/results.csv`` and a summary
figure. The parts: :mod:`.grid` (parameters, runs), :mod:`.plan` (checked before any run),
:mod:`.experiment` (one run -> one row), :mod:`.backends` (process pool, Ray), :mod:`.results`
(journal and table, resumable), :mod:`.summary` (the figure), :mod:`.hook` (``--database``).

This package's ``__init__`` imports nothing heavy: a spawned worker imports
:mod:`app.sweep.threads` before numpy (see there).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output folder: results.csv, runs.jsonl, summary.png")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUES",
        help="a parameter of cmp-lab reproduce and its values: kp=60,100,150 (a list), link_mass=0.5:3:6 "
        "(6 values from 0.5 to 3), kp=10:1000:5:log; one value fixes it (iterations=25). Repeatable",
    )
    p.add_argument("--config", type=Path, default=None, help="a TOML file: [params] name = [values] or 'lo:hi:n'")
    p.add_argument("--random", type=int, default=None, metavar="N", help="N random draws instead of the grid")
    p.add_argument("--seed", type=int, default=None, help="seed of the random draws (0)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local processes (default) or Ray")
    p.add_argument(
        "--workers", type=int, default=None, help="processes (local) or CPUs of a local Ray (default: cores)"
    )
    p.add_argument(
        "--address",
        default=None,
        help="a Ray cluster to join: auto or host:port (the head's GCS port, 6379 by default)",
    )
    p.add_argument("--database", type=Path, default=None, help="also store each run's learned CMPs in this database")


def run(args: argparse.Namespace, experiment=None) -> int:
    """The sweep of ``args``; ``experiment`` replaces the reproduce run (tests). Raises
    :class:`app.sweep.grid.SweepError` for bad input, before any run starts."""
    from tqdm import tqdm

    from app.sweep.backends import ray_session, run_local, run_ray
    from app.sweep.database import DatabaseSink
    from app.sweep.experiment import reproduce
    from app.sweep.grid import SweepError
    from app.sweep.hook import open_database
    from app.sweep.plan import plan
    from app.sweep.results import JOURNAL, TABLE, Results
    from app.sweep.summary import save
    from app.sweep.version import code_version

    workers = args.workers or os.cpu_count() or 1
    if args.workers is not None and args.workers < 1:
        raise SweepError(f"--workers takes a number >= 1, got {args.workers}")
    if args.address and args.backend != "ray":
        raise SweepError("--address is for --backend ray")
    p = plan(args)
    with contextlib.ExitStack() as stack:
        # an unreachable cluster or a bad database fails here, before any run
        ray = stack.enter_context(ray_session(args.address, args.workers)) if args.backend == "ray" else None
        sink = None
        if args.database:
            try:
                from app.sweep.database import DatabaseSink

                sink = open_database(args.database, DatabaseSink)
            except (OSError, ValueError) as exc:  # not SQLite, a newer schema (DatabaseError), unwritable
                raise SweepError(f"--database {args.database}: {exc}") from None
            stack.callback(sink.close)
        results = Results(args.out, [s.run_id for s in p.specs], code=code_version())
        stack.callback(results.close)
        todo = [s for s in p.specs if not results.done(s.run_id)]
        stale = sum(results.stale(s.run_id) for s in p.specs)
        where = (
            f"Ray ({args.address or 'local'}, {ray.cluster_resources().get('CPU', 0):g} CPUs)"
            if ray
            else f"{workers} processes"
        )
        print(
            f"cmp-lab sweep: {len(p.specs)} runs, {len(p.specs) - len(todo)} already in {args.out / TABLE}"
            + (f" ({stale} more by other code, run again)" if stale else "")
            + f"; running {len(todo)} on {where}",
            file=sys.stderr,
        )
        failed = 0
        bar = stack.enter_context(tqdm(total=len(todo), desc="sweep", unit="run", dynamic_ncols=True, disable=not todo))

        def on_done(row, learned) -> None:
            nonlocal failed
            results.add(row)
            if sink is not None and learned is not None:
                sink.add(learned)
            failed += row["status"] != "ok"
            bar.set_postfix(failed=failed, refresh=False)
            bar.update()

        interrupted = False
        try:
            run_one, with_cmps = experiment or reproduce, sink is not None
            if ray is not None:
                run_ray(todo, on_done, run_one, with_cmps)
            else:
                run_local(todo, on_done, workers, run_one, with_cmps)
        except KeyboardInterrupt:
            interrupted = True
    rows = [results.rows[s.run_id] for s in p.specs if s.run_id in results.rows]
    if interrupted:
        print(
            f"cmp-lab sweep: interrupted; {args.out / TABLE} holds {len(rows)} of the {len(p.specs)} runs "
            "(the same command runs the rest)",
            file=sys.stderr,
        )
        return 130
    figure = save(rows, p.swept, args.out / "summary.png")
    statuses = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "error", "crashed")}
    print(
        f"{len(rows)} runs in {args.out / TABLE} ({', '.join(f'{n} {s}' for s, n in statuses.items() if n)})"
        + (f"; figure {figure}" if figure else "")
        + f"; journal {args.out / JOURNAL}"
    )
    return 0
