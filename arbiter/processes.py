"""The main functions of the networked commands: router, world, agent and arbiter."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from arbiter.config import ExperimentConfig
from protocol.connection import Connection
from protocol.lifecycle import stop_on_signals

logger = logging.getLogger(__name__)


def run_router(connection: Connection) -> int:
    """Serve as a Zenoh router until SIGINT or SIGTERM."""
    stop = stop_on_signals()
    session = connection.open()
    try:
        logger.info("router listening on %s", ", ".join(connection.listen) or "the default")
        sys.stderr.flush()
        stop.wait()
    finally:
        session.close()
    return 0


def run_world(connection: Connection, *, world_id: str, config: ExperimentConfig) -> int:
    """Serve one world until SIGINT or SIGTERM."""
    from arbiter.population import make_backend
    from world.serve import WorldService
    from world.world import World

    stop = stop_on_signals()
    world = World(make_backend(config, world_id=world_id))
    session = connection.open()
    try:
        service = WorldService(session, connection.keys, world)
        logger.info("world %s (%s) serving under %s", world_id, config.world, connection.prefix)
        try:
            stop.wait()
        finally:
            service.close()
    finally:
        session.close()
    return 0


def run_agents(
    connection: Connection,
    *,
    agent_ids: list[str],
    config: ExperimentConfig,
    memory_dir: Path | None,
    memory_file: Path | None,
    save_interval: float,
    timeout: float,
) -> int:
    """Serve agents until SIGINT or SIGTERM; their memories are saved on the way out."""
    from agents.dtw import warm_up
    from agents.serve import serve_agents

    stop = stop_on_signals()
    warm_up()
    session = connection.open()
    try:
        services = serve_agents(
            session,
            connection.keys,
            agent_ids,
            params=config.game,
            memory_dir=memory_dir,
            memory_file=memory_file,
            save_interval=save_interval,
            timeout=timeout,
        )
        logger.info(
            "%d agent(s) serving under %s: %s",
            len(services),
            connection.prefix,
            ", ".join(agent_ids[:5]) + (" ..." if len(agent_ids) > 5 else ""),
        )
        try:
            stop.wait()
        finally:
            for service in services:
                service.close()
    finally:
        session.close()
    return 0


def run_arbiter(
    connection: Connection,
    *,
    config: ExperimentConfig,
    agent_ids: list[str],
    world_ids: list[str],
    out: Path,
    timeout: float,
    join_timeout: float,
) -> int:
    """Wait for the population, play every run, and write the output folder."""
    from arbiter.distributed import DistributedArbiter
    from arbiter.progress import Progress
    from arbiter.simulate import write_outputs
    from world.seeding import run_seeds

    stop = stop_on_signals()
    began = time.perf_counter()
    session = connection.open()
    results = []
    try:
        arbiter = DistributedArbiter(
            session,
            connection.keys,
            config,
            agent_ids=agent_ids,
            world_ids=world_ids,
            timeout=timeout,
            stop=stop,
        )
        token = session.liveliness().declare_token(connection.keys.alive("arbiter"))
        try:
            logger.info("waiting for %d agent(s) and %d world(s)", len(agent_ids), len(world_ids))
            arbiter.wait_for_population(join_timeout)
            progress = Progress(config.runs * config.games, stream=sys.stderr)
            try:
                for run, seed in enumerate(run_seeds(config.seed, config.runs)):
                    results.append(
                        arbiter.play_run(run, seed, on_game=lambda _r: progress.advance(1))
                    )
            except KeyboardInterrupt:
                logger.warning("interrupted: writing the %d finished run(s)", len(results))
            finally:
                progress.finish()
        finally:
            token.undeclare()
            arbiter.close()
    finally:
        session.close()
    summary = write_outputs(
        out,
        config,
        results,
        wall_seconds=time.perf_counter() - began,
        extra={"worlds": len(world_ids), "voided_games": arbiter.voided, "mode": "distributed"},
    )
    logger.info("final %s", summary["final"])
    return 0 if summary["complete"] else 130


def ids_from_args(args: argparse.Namespace) -> list[str]:
    """Agent ids from ``--id`` (repeatable) and ``--count``."""
    from arbiter.population import agent_ids

    ids: list[str] = list(args.id or [])
    if args.count is not None:
        if len(ids) != 1:
            raise SystemExit("--count N takes exactly one --id BASE (agents BASE-0 ... BASE-N-1)")
        base = ids[0]
        ids = [f"{base}-{suffix.split('-', 1)[1]}" for suffix in agent_ids(args.count)]
    if not ids:
        raise SystemExit("give at least one --id")
    return ids
