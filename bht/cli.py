"""`bht`: one console script with subcommands. Errors print one line and exit non-zero."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from bht.cliutil import Command, OneLineParser, report_errors

# each command's module is imported when the parser is built or the command is chosen, and the
# experiment's only when it runs: `bht --help` and a mistyped argument answer at once, without
# loading MuJoCo, Pinocchio, Zenoh or Rerun first.


def _commands() -> dict[str, tuple[str, Callable[[argparse.ArgumentParser], Command]]]:
    from bht import certs, tune

    table: dict[str, tuple[str, Callable[[argparse.ArgumentParser], Command]]] = {
        "tune": ("assess or design the impedance models (Sec. 3.2-3.3)", tune.add_arguments),
        "certs": ("write a dev CA, identity certificates, secure configs", certs.add_arguments),
    }
    from bht import demo, stations

    table["console"] = (
        "run the surgeon console station (1 kHz, Zenoh)",
        stations.add_arguments_for("console"),
    )
    table["slave"] = ("run the slave station (1 kHz, Zenoh)", stations.add_arguments_for("slave"))
    table["demo"] = (
        "run console + slave as two processes, write metrics and a recording",
        demo.add_demo_arguments,
    )
    table["viewer"] = ("start the Rerun viewer on loopback", demo.add_viewer_arguments)
    table["metrics"] = (
        "the paper's metrics of a live pair run by hand (both stations with --out DIR)",
        demo.add_metrics_arguments,
    )
    table["router"] = ("run a Zenoh router session (multi-host)", demo.add_router_arguments)
    from bht import operator
    from bht.bench import cli as bench

    table["bench"] = (
        "measure step cost, DOF growth, transport, loop, recording, lockstep",
        bench.add_arguments,
    )

    table["operator"] = (
        "send engage / clutch / reset to a running station",
        operator.add_arguments,
    )
    try:
        from bht import experiment

        table["experiment"] = (
            "run a paper experiment in lockstep simulation",
            experiment.add_arguments,
        )
        from bht import sweep

        table["sweep"] = (
            "run a grid of overrides and seeds on parallel processes into one table",
            sweep.add_arguments,
        )
    except ImportError:  # pragma: no cover - during bring-up of the simulation package
        pass
    return table


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="bht", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name, (helptext, add) in _commands().items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        p.set_defaults(func=add(p))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return report_errors(f"bht {args.command}", lambda: args.func(args))
    except KeyboardInterrupt:
        print(f"bht {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
