"""``imitation check agent|world ID``: the conformance check of docs/protocol.md from the
command line.

The command line is the app layer's; it cannot import this layer above it, so the package's
entry point (``imitation_games.__main__``) adds this command to app's.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from imitation_games.app.commands import Commands
from imitation_games.app.options import endpoint, key_prefix, seconds, seconds_or_zero
from imitation_games.core.types import ACTION_SPACES
from imitation_games.protocol.keys import DEFAULT_PREFIX, check_name
from imitation_games.protocol.messages import VARIANTS
from imitation_games.testing.probe import CHECK_TIMEOUT, CHECK_WAIT
from imitation_games.transport.connection import DEFAULT_ENDPOINT

if TYPE_CHECKING:
    from imitation_games.testing.report import Report

DESCRIPTION = """\
Drive one participant on a running router through every operation of the wire contract
(docs/protocol.md) with good and bad input: malformed payloads, unknown operations and
games, refused starts, stale, expired and forged leases, abort after a staged game, a
repeated commit, a commit carried by the next request, the host's step message, the
world's leases, executions and arms. Print each rule passed or FAILED with what the
participant answered; exit 0 only if every rule passed (1 if one failed).

The check changes what it checks: an agent's memory is emptied (a forced reset) and
games are played with it on a world the check serves itself (check-XXXXXXXX); a world's
leases are granted, used and revoked. Check a participant of no run under way (its own
prefix, or before the arbiter starts). The check acts as two users at once (the
arbiter and a world for an agent check, the arbiter and an agent for a world check),
which no user of a secured 'imitation up' run is: point it at a router without access
control (your own 'imitation router', a test's imitation_router fixture, 'imitation up
--insecure'), or give --zenoh-config a user of your lab's rules allowed both.

Examples:
  imitation check agent my-agent --connect tcp/127.0.0.1:7447 --prefix lab1
  imitation check world world-0 --connect tcp/127.0.0.1:7447 --json
"""


def add(commands: Commands, common: list[argparse.ArgumentParser]) -> None:
    """Add the ``check`` parser."""
    parser = commands.add_parser(
        "check",
        parents=common,
        help="check that an agent or world keeps the wire contract (docs/protocol.md)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("kind", choices=("agent", "world"), help="what ID is")
    parser.add_argument("id", metavar="ID", help="the agent's or world's name")
    parser.add_argument(
        "-e",
        "--connect",
        type=endpoint,
        default=DEFAULT_ENDPOINT,
        metavar="ENDPOINT",
        help=f"the router the participant is on (default {DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--prefix",
        type=key_prefix,
        default=DEFAULT_PREFIX,
        help=f"key prefix of the experiment (default {DEFAULT_PREFIX!r})",
    )
    parser.add_argument(
        "--space",
        choices=ACTION_SPACES,
        default="cartesian",
        help="the action space of the check's games and executions (default cartesian)",
    )
    parser.add_argument(
        "--variant",
        choices=VARIANTS,
        default="imitator-learns",
        help="the game variant of an agent check's games (default imitator-learns)",
    )
    parser.add_argument(
        "--timeout",
        type=seconds,
        default=CHECK_TIMEOUT,
        metavar="S",
        help=f"seconds to wait for any one answer (default {CHECK_TIMEOUT:g})",
    )
    parser.add_argument(
        "--wait",
        type=seconds_or_zero,
        default=CHECK_WAIT,
        metavar="S",
        help=f"seconds to wait for the participant's liveliness token first (default "
        f"{CHECK_WAIT:g})",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh JSON5 config file for the check's session (credentials, TLS)",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the report as one JSON object instead"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Check the participant and print the report; 0 if every rule passed."""
    from pathlib import Path

    from imitation_games.testing.conformance import check_agent, check_world

    name = check_name(args.id, f"{args.kind} id")
    config = Path(args.zenoh_config) if args.zenoh_config else None
    # The same connection and options either way; only the agent's game has a variant.
    check: Callable[..., Report] = (
        functools.partial(check_agent, variant=args.variant)
        if args.kind == "agent"
        else check_world
    )
    report = check(
        args.connect,
        name,
        prefix=args.prefix,
        timeout=args.timeout,
        space=args.space,
        zenoh_config=config,
        wait=args.wait,
    )
    sys.stdout.write((report.dumps() if args.json else report.text()) + "\n")
    return 0 if report.passed else 1
