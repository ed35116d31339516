"""``imitation agent``: serve one or more agents, each with its own category memory."""

from __future__ import annotations

import argparse
from pathlib import Path

from imitation_games.app.commands import Commands
from imitation_games.app.config import ConfigError, ExperimentConfig, check_names
from imitation_games.app.options import (
    add_config_options,
    add_connection_options,
    add_memory_options,
    add_rule_options,
    add_timeout_option,
    at_least,
    connection_from_args,
    experiment_from_args,
)


def add(commands: Commands, common: list[argparse.ArgumentParser]) -> None:
    """Add the ``agent`` parser."""
    parser = commands.add_parser(
        "agent",
        parents=common,
        help="serve one or more agents",
        description="Serve agents, each with its own keys, liveliness token and category memory.",
    )
    group = parser.add_argument_group("agents")
    group.add_argument(
        "--id",
        action="append",
        metavar="ID",
        help="an agent's name, repeatable; with --count, the first of the names",
    )
    group.add_argument(
        "--count",
        type=at_least(1),
        metavar="N",
        help="serve N agents in this process, named as the arbiter names a population, "
        "starting at --id (e.g. --id agent-25 --count 25 of a population of 100 serves "
        "agent-25 ... agent-49; default: only the agents --id names)",
    )
    group.add_argument(
        "--population",
        type=at_least(2),
        metavar="P",
        help="the whole population's size, which sets how the names are zero-padded "
        "(default: the experiment's --agents, from --config)",
    )
    group.add_argument(
        "--memory",
        type=Path,
        metavar="FILE",
        help="the agent's memory file: loaded if present, saved atomically (default: none, "
        "the memory lives only in the process)",
    )
    add_memory_options(group)
    add_timeout_option(group, what="the world's answer")
    add_config_options(parser, presets=False)
    add_rule_options(parser)
    add_connection_options(parser)
    parser.set_defaults(handler=run)


def agent_ids_from_args(args: argparse.Namespace, *, population: int) -> list[str]:
    """Agent ids from ``--id`` (repeatable) and ``--count``: with ``--count N``, the N names
    of a population of ``population`` agents starting at the one ``--id`` gives."""
    from imitation_games.app.population import agent_ids

    ids: list[str] = list(args.id or [])
    check_names(ids, "--id")
    if args.count is None:
        if not ids:
            raise ConfigError("give at least one --id")
        return ids
    if len(ids) != 1:
        raise ConfigError("--count N takes exactly one --id: the first agent's name")
    if args.count < 1:
        raise ConfigError(f"--count must be at least 1, got {args.count}")
    names = agent_ids(max(population, args.count))
    if ids[0] not in names:
        raise ConfigError(
            f"--id {ids[0]} is not an agent of a population of {population} "
            f"({names[0]} ... {names[-1]}); give --population or --config with its size"
        )
    first = names.index(ids[0])
    chosen = names[first : first + args.count]
    if len(chosen) < args.count:
        raise ConfigError(
            f"--id {ids[0]} --count {args.count} runs past the last agent ({names[-1]}) "
            f"of a population of {population}"
        )
    return chosen


def run(args: argparse.Namespace) -> int:
    """Serve the agents until stopped."""
    from imitation_games.app.processes import run_agents

    config = experiment_from_args(args)
    population = args.population if args.population is not None else config.agents
    ids = agent_ids_from_args(args, population=population)
    check_memory_files(ids, config=config, memory_dir=args.memory_dir, memory_file=args.memory)
    return run_agents(
        connection_from_args(args),
        agent_ids=ids,
        config=config,
        memory_dir=args.memory_dir,
        memory_file=args.memory,
        save_interval=args.save_interval,
        timeout=args.timeout,
    )


def check_memory_files(
    agent_ids: list[str],
    *,
    config: ExperimentConfig,
    memory_dir: Path | None,
    memory_file: Path | None,
) -> None:
    """Before anything starts: the memory folder or file can be written, and every memory
    file already there is a valid memory of its agent with the actions of ``config`` (its
    action space and via points; a bad file is refused and left as it is). ConfigError in
    one line otherwise."""
    from imitation_games.agents.persistence import MemoryFileError, load_memory
    from imitation_games.agents.serve import memory_path
    from imitation_games.app.folders import check_writable
    from imitation_games.core.types import action_shape

    if memory_file is not None and len(agent_ids) != 1:
        raise ConfigError("--memory names one file; use --memory-dir for several agents")
    if memory_dir is not None:
        if memory_dir.exists() and not memory_dir.is_dir():
            raise ConfigError(f"--memory-dir {memory_dir} is a file, not a folder")
        try:
            memory_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create --memory-dir {memory_dir}: {exc.strerror}") from None
        check_writable(memory_dir)
    if memory_file is not None:
        if memory_file.is_dir():
            raise ConfigError(f"--memory {memory_file} is a folder, not a file")
        if not memory_file.parent.is_dir():
            raise ConfigError(
                f"--memory {memory_file}: its folder {memory_file.parent} does not exist"
            )
        check_writable(memory_file.parent)
    for agent_id in agent_ids:
        path = memory_path(memory_dir, memory_file, agent_id, len(agent_ids))
        if path is not None and path.exists():
            try:
                load_memory(
                    path,
                    agent_id=agent_id,
                    action_shape=action_shape(config.action_space, targets=config.game.via_points),
                )
            except MemoryFileError as exc:
                raise ConfigError(str(exc)) from None
