"""Built-in agents and worlds as real Zenoh sessions in this process, each participant with
a session of its own (so closing one session is that participant dying), and optionally the
arbiter that drives them."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from imitation_games.agents.serve import AgentService
from imitation_games.app.config import ExperimentConfig
from imitation_games.app.population import agent_ids, make_backend
from imitation_games.arbiter.distributed import DistributedArbiter
from imitation_games.arbiter.edge import LaneHost
from imitation_games.protocol.keys import Keys
from imitation_games.testing.router import client
from imitation_games.transport.connection import Connection
from imitation_games.world.serve import WorldService
from imitation_games.world.world import World


def small_config(**changes: Any) -> ExperimentConfig:
    """A short experiment for tests: 4 agents, 100 games, windows of 50, 100 baseline games
    (``changes`` replace any of these or the other fields)."""
    values: dict[str, Any] = {"agents": 4, "games": 100, "window": 50, "baseline_games": 100}
    return ExperimentConfig(**{**values, **changes})


class PopulationNames:
    """The names of the participants a population starts, the same whether they are sessions
    in this process (:class:`Population`) or processes (``testing.processes``)."""

    config: ExperimentConfig
    worlds: int
    agents: Sequence[str] | None

    @property
    def agent_ids(self) -> list[str]:
        """The built-in agents this population starts."""
        return list(self.agents) if self.agents is not None else agent_ids(self.config.agents)

    @property
    def world_ids(self) -> list[str]:
        """The worlds this population starts."""
        return [f"world-{i}" for i in range(self.worlds)]


@dataclass
class Population(PopulationNames):
    """The agents and worlds of ``config`` on the router at ``endpoint`` under ``prefix``.

    ``agents`` names the built-in agents to start (default: all of ``config``'s, agent-0 ...);
    the others of a run can be outside agents. ``worlds`` is the number of worlds, each its
    own world process (world-0 ...), playing the batches the arbiter grants it.
    """

    endpoint: str
    prefix: str
    config: ExperimentConfig
    worlds: int = 1
    timeout: float = 5.0
    memory_dir: Path | None = None
    save_interval: float = 1.0
    agents: Sequence[str] | None = None
    agent_services: dict[str, AgentService] = field(default_factory=dict)
    world_services: dict[str, WorldService] = field(default_factory=dict)
    lane_hosts: dict[str, LaneHost] = field(default_factory=dict)
    sessions: dict[str, zenoh.Session] = field(default_factory=dict)
    arbiter: DistributedArbiter | None = None

    @property
    def connection(self) -> Connection:
        """A client connection of this population."""
        return client(self.endpoint, self.prefix)

    @property
    def keys(self) -> Keys:
        """The population's key expressions."""
        return Keys(self.prefix)

    def _session(self, name: str) -> zenoh.Session:
        session = self.connection.open()
        self.sessions[name] = session
        return session

    def start_world(self, world_id: str) -> WorldService:
        """Serve world ``world_id`` on a new session, with its process's lanes."""
        session = self._session(f"world:{world_id}")
        world = World(make_backend(self.config, world_id=world_id), seed=self.config.seed)
        service = self.world_services[world_id] = WorldService(session, self.keys, world)
        self.lane_hosts[world_id] = LaneHost(
            session, self.keys, {world_id: world}, timeout=self.timeout
        )
        return service

    def start_agent(self, agent_id: str) -> AgentService:
        """Serve agent ``agent_id`` on a new session (from its memory file, if it has one)."""
        session = self._session(f"agent:{agent_id}")
        memory_file = (
            self.memory_dir / f"{agent_id}.msgpack" if self.memory_dir is not None else None
        )
        service = self.agent_services[agent_id] = AgentService(
            session,
            self.keys,
            agent_id,
            params=self.config.game,
            memory_file=memory_file,
            save_interval=self.save_interval,
            timeout=self.timeout,
        )
        return service

    def kill(self, name: str) -> None:
        """Close a participant's session (``agent:ID`` or ``world:ID``) without a clean leave:
        its token and queryable vanish with the session, whatever it was doing."""
        self.sessions.pop(name).close()
        kind, ident = name.split(":", 1)
        (self.agent_services if kind == "agent" else self.world_services).pop(ident)
        if kind == "world":
            self.lane_hosts.pop(ident)

    def start_participants(self) -> Population:
        """Start every world and agent (no arbiter)."""
        for world_id in self.world_ids:
            self.start_world(world_id)
        for agent_id in self.agent_ids:
            self.start_agent(agent_id)
        return self

    def start(self, *, others: Sequence[str] = ()) -> DistributedArbiter:
        """Start every world and agent and an arbiter for them and the agents ``others``
        (started elsewhere); wait until all are live (liveliness)."""
        self.start_participants()
        every = sorted({*self.agent_ids, *others})
        self.arbiter = DistributedArbiter(
            self._session("arbiter"),
            self.keys,
            self.config.plan,
            agent_ids=every,
            world_ids=self.world_ids,
            timeout=self.timeout,
            keep_records=True,  # tests compare the games with simulate's
        )
        self.arbiter.wait_for_population(timeout=20)
        return self.arbiter

    def close(self) -> None:
        """Stop the arbiter, leave every participant cleanly, close every session (again:
        nothing)."""
        if self.arbiter is not None:
            self.arbiter.stop.set()
            with contextlib.suppress(Exception):
                self.arbiter.close()
            self.arbiter = None
        services: list[Any] = [*self.agent_services.values(), *self.world_services.values()]
        for service in [*self.lane_hosts.values(), *services]:
            with contextlib.suppress(Exception):
                service.close()
        self.lane_hosts.clear()
        self.agent_services.clear()
        self.world_services.clear()
        for session in reversed(list(self.sessions.values())):
            with contextlib.suppress(Exception):
                session.close()
        self.sessions.clear()


@contextlib.contextmanager
def started_population(
    endpoint: str, prefix: str, config: ExperimentConfig, **options: Any
) -> Iterator[Population]:
    """A started :class:`Population` with its arbiter, closed on the way out."""
    pop = Population(endpoint, prefix, config, **options)
    try:
        pop.start()
        yield pop
    finally:
        pop.close()
