"""The ``imitation`` command: one subcommand per process or job."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence

from arbiter.config import ConfigError
from arbiter.options import add_experiment_options, experiment_from_args

logger = logging.getLogger("imitation")


def _simulate(args: argparse.Namespace) -> int:
    from arbiter.simulate import simulate

    config = experiment_from_args(args)
    logger.info(
        "simulating %d run(s) of %d games with %d agents (%s, %s space) into %s",
        config.runs,
        config.games,
        config.agents,
        config.variant,
        config.action_space,
        args.out,
    )
    summary = simulate(config, args.out, stream=sys.stderr)
    sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0 if summary.get("complete", True) else 130


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog="imitation",
        description="Imitation games: a population of robotic agents inventing a shared "
        "repertoire of action categories by imitating each other.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    simulate = commands.add_parser(
        "simulate",
        help="run an experiment in this machine, without Zenoh",
        description="Run an experiment with every agent and the world in local processes "
        "(runs in parallel across cores) and write config.toml, games.csv, "
        "metrics.csv, summary.json and figures/ into --out.",
    )
    add_experiment_options(simulate, default_out="runs/simulate")
    simulate.set_defaults(handler=_simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``imitation`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    try:
        return int(args.handler(args))
    except ConfigError as exc:
        parser.exit(2, f"imitation {args.command}: configuration error: {exc}\n")
    except KeyboardInterrupt:
        logger.warning("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
