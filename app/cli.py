"""The ``cmp-lab`` command: ``cmp-lab`` starts the lab, ``cmp-lab reproduce`` the paper's experiments,
``cmp-lab sweep`` many of them over a grid of their parameters."""

from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cmp-lab", description=__doc__)
    sub = parser.add_subparsers(dest="command")
    from app import reproduce

    reproduce.add_arguments(sub.add_parser("reproduce", help="reproduce the paper's experiments and figures"))
    from app import sweep

    sweep.add_arguments(
        sub.add_parser("sweep", help="run reproduce experiments over a grid of parameters, locally or on Ray")
    )
    from app import server

    server.add_arguments(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    from cmp.errors import CMPError

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "reproduce":
        from app import reproduce

        try:
            return reproduce.run(args)
        except CMPError as exc:
            parser.exit(2, f"cmp-lab reproduce: {exc}\n")
    if args.command == "sweep":
        from app import sweep
        from app.sweep.grid import SweepError

        try:
            return sweep.run(args)
        except (SweepError, CMPError) as exc:
            parser.exit(2, f"cmp-lab sweep: {exc}\n")
    from app import server

    return server.run(args)


if __name__ == "__main__":
    sys.exit(main())
