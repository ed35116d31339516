"""``imitation world``: serve one or more worlds (arm and stereo head), and with ``--agent``
agents beside them in the same process."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from imitation_games.app.commands import Commands
from imitation_games.app.config import ConfigError, check_names
from imitation_games.app.options import (
    add_config_options,
    add_connection_options,
    add_memory_options,
    add_rule_options,
    add_timeout_option,
    add_world_options,
    connection_from_args,
    experiment_from_args,
)


def add(commands: Commands, common: list[argparse.ArgumentParser]) -> None:
    """Add the ``world`` parser."""
    parser = commands.add_parser(
        "world",
        parents=common,
        help="serve a world (arm and stereo head)",
        description="Serve one world: execute and observe for the holder of a valid lease, "
        "and the world's info.",
    )
    parser.add_argument(
        "--id",
        required=True,
        action="append",
        help="a world's name, e.g. world-0; repeatable: one process serving several worlds "
        "(arms), whose batches of games it plays in lockstep",
    )
    add_timeout_option(parser, what="an agent host's answer to one step")
    hosted = parser.add_argument_group(
        "agents in the arm's process",
        "Serve agents in this process too: the steps of the games these arms play with them, "
        "and their executions on these arms, are calls inside the process rather than round "
        "trips through the router (docs/architecture.md). They are agents as `imitation agent` "
        "serves them, under their own keys and tokens, reached over Zenoh by the rest.",
    )
    hosted.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="ID",
        help="an agent to serve in this process, repeatable (default: none)",
    )
    add_memory_options(hosted)
    hosted.add_argument(
        "--agents-zenoh-config",
        type=Path,
        metavar="FILE",
        help="the agents' own Zenoh config file (a secured run gives agents and worlds users "
        "of their own): they get a session of their own with it (default: the world's session)",
    )
    add_config_options(parser, presets=False)
    add_rule_options(parser)
    add_world_options(parser)
    add_connection_options(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Serve the world until stopped."""
    from imitation_games.app.commands.agent import check_memory_files
    from imitation_games.app.processes import HostedAgents, run_world

    check_names(args.id, "--id", unique="a world")
    config = experiment_from_args(args)
    connection = connection_from_args(args)
    hosted = None
    if args.agent:
        if config.world == "hardware":
            raise ConfigError("agents are hosted beside simulated arms only (--agent)")
        check_names(args.agent, "--agent", unique="an agent")
        check_memory_files(args.agent, config=config, memory_dir=args.memory_dir, memory_file=None)
        agents_connection = connection
        if args.agents_zenoh_config is not None:
            agents_connection = dataclasses.replace(
                connection, config_file=args.agents_zenoh_config
            )
        hosted = HostedAgents(
            agent_ids=list(args.agent),
            connection=agents_connection,
            memory_dir=args.memory_dir,
            save_interval=args.save_interval,
        )
    elif args.memory_dir is not None or args.agents_zenoh_config is not None:
        raise ConfigError("--memory-dir and --agents-zenoh-config go with --agent")
    return run_world(
        connection, world_ids=list(args.id), config=config, timeout=args.timeout, agents=hosted
    )
