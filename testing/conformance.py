"""Conformance checks of docs/protocol.md, as library code (the PettingZoo ``api_test`` /
Gymnasium ``check_env`` of this project): :func:`check_agent` and :func:`check_world` drive a
participant on a router through every operation of the contract, with good and bad input,
and return a :class:`~imitation_games.testing.report.Report` of each rule.

A check changes the participant: ``check_agent`` empties the agent's memory (a forced reset)
and plays games of its own with it; ``check_world`` grants, uses and revokes leases. Run it
on a participant of no run under way (its own prefix, or before the arbiter starts).

The check needs the rights of two users of transport/access.py at once: the arbiter's and an
agent's for ``check_world`` (it grants leases and executes, also on the process's arms), the
arbiter's and a world's for ``check_agent`` (it serves a world of its own, ``check-XXXXXXXX``,
for the agent's executions). No user of a secured ``imitation up`` run has both: check on a
router without access control (the ``imitation_router`` fixture, an ``imitation router`` of
your own, ``imitation up --insecure``).
"""

from __future__ import annotations

import logging
import secrets
from pathlib import Path

from imitation_games.app.config import ExperimentConfig
from imitation_games.app.population import make_backend
from imitation_games.core.types import ActionSpace
from imitation_games.protocol.keys import DEFAULT_PREFIX, Keys, check_name
from imitation_games.protocol.messages import Variant
from imitation_games.testing.agent_check import AgentCheck
from imitation_games.testing.probe import CHECK_TIMEOUT, CHECK_WAIT, Wire
from imitation_games.testing.report import Report
from imitation_games.testing.router import client, opened
from imitation_games.testing.world_check import WorldCheck
from imitation_games.world.serve import ArmsService, WorldService
from imitation_games.world.world import World

logger = logging.getLogger(__name__)


def check_agent(
    endpoint: str,
    agent_id: str,
    *,
    prefix: str = DEFAULT_PREFIX,
    timeout: float = CHECK_TIMEOUT,
    space: ActionSpace = "cartesian",
    variant: Variant = "imitator-learns",
    zenoh_config: Path | None = None,
    wait: float = CHECK_WAIT,
) -> Report:
    """Check agent ``agent_id`` on the router at ``endpoint`` under ``prefix``: every
    operation of docs/protocol.md section 3.2, its game steps played in ``space`` and
    ``variant`` on a world the check serves itself. ``zenoh_config``: a Zenoh config file for
    the check's session (credentials). The agent's token is waited for up to ``wait``
    seconds (the ``alive`` rule fails after that)."""
    check_name(agent_id, "agent id")
    keys = Keys(prefix)
    with opened(client(endpoint, prefix, config_file=zenoh_config)) as session:
        world_id = f"check-{secrets.token_hex(4)}"
        world = World(make_backend(ExperimentConfig(), world_id=world_id), seed=0)
        service = WorldService(session, keys, world)
        arms = ArmsService(session, keys, {world_id: world})
        try:
            wire = Wire(session, keys, timeout=timeout)
            check = AgentCheck(wire, agent_id, world, space=space, variant=variant, wait=wait)
            report = check.check()
        finally:
            arms.close()
            service.close()
    logger.debug("%s", report.text().splitlines()[-1])
    return report


def check_world(
    endpoint: str,
    world_id: str,
    *,
    prefix: str = DEFAULT_PREFIX,
    timeout: float = CHECK_TIMEOUT,
    space: ActionSpace = "cartesian",
    zenoh_config: Path | None = None,
    wait: float = CHECK_WAIT,
) -> Report:
    """Check world ``world_id`` on the router at ``endpoint`` under ``prefix``: every
    operation of docs/protocol.md sections 3.3 and 3.4 (leases, executions in ``space``, the
    process's arms, a refused lane). The world's token is waited for up to ``wait`` seconds."""
    check_name(world_id, "world id")
    keys = Keys(prefix)
    with opened(client(endpoint, prefix, config_file=zenoh_config)) as session:
        wire = Wire(session, keys, timeout=timeout)
        report = WorldCheck(wire, world_id, space=space, wait=wait).check()
    logger.debug("%s", report.text().splitlines()[-1])
    return report
