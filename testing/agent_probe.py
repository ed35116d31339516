"""The agent check's side of a game: the world it serves, the leases and starts it makes, and
what it reads of the agent (its status, whether it holds a game, what it keeps)."""

from __future__ import annotations

from typing import Any

import numpy as np

from imitation_games.arbiter.game import new_lease
from imitation_games.core.seeding import keyed_rng
from imitation_games.core.types import ActionSpace
from imitation_games.protocol.messages import GameId, GameStart, Lease, Role, Variant
from imitation_games.protocol.wire import start_to_wire
from imitation_games.testing.probe import LEASE_SECONDS, ParticipantCheck, Wire
from imitation_games.testing.report import Report
from imitation_games.world.world import World

#: the other agent the check's games name (nobody serves it: the check plays its part)
PEER = "check-peer"
#: an agent name no host serves
NOBODY = "check-nobody"


class AgentProbe(ParticipantCheck):
    """What the check of agent ``agent_id`` does around its rules; the world ``world`` is
    served by the check's session under ``world.info().world_id``."""

    def __init__(
        self,
        wire: Wire,
        agent_id: str,
        world: World,
        *,
        space: ActionSpace,
        variant: Variant,
        wait: float = 0.0,
    ) -> None:
        self.wire = wire
        self.wait = wait
        self.agent = agent_id
        self.world = world
        self.world_id = world.info().world_id
        self.space = space
        self.variant = variant
        self.report = Report("agent", agent_id)
        self.run = 0
        self._games = 0
        self._rng = keyed_rng(0, 99, 0, 0)

    def key(self, operation: str) -> str:
        """The key expression of the agent's ``operation``."""
        return self.wire.keys.agent(self.agent, operation)

    def end_leases(self) -> None:
        """End the leases on the check's own world."""
        self.world.revoke()

    def game(self) -> GameId:
        """A new game of the check's run."""
        self._games += 1
        return GameId(self.run, self._games)

    def lease(
        self, game: GameId, agents: tuple[str, ...], *, duration: float = LEASE_SECONDS
    ) -> Lease:
        """A lease of ``game`` on the check's world, granted there."""
        lease = new_lease(world_id=self.world_id, game=game, agents=agents, duration=duration)
        self.world.grant(lease)
        return lease

    def start(self, lease: Lease, role: Role, *, game: GameId | None = None) -> dict[str, Any]:
        """A game start as a body."""
        start = GameStart(game or lease.game, 1234, role, self.variant, self.space, lease)
        return start_to_wire(start)

    def status(self) -> dict[str, Any]:
        """The agent's status body (empty if it did not answer one)."""
        answer = self.op("status", {})
        return answer.body if answer.ok else {}

    def idle(self, size: int | None = None) -> tuple[bool, str]:
        """Whether the agent holds no game (and ``size`` categories, if given)."""
        status = self.status()
        ok = status.get("busy") is False and (size is None or status.get("size") == size)
        return ok, f"status busy={status.get('busy')!r} size={status.get('size')!r}"

    def repertoire(self) -> tuple[Any, ...] | None:
        """What the agent keeps, comparable with ``==``: each category's id, action, usage
        and success as its ``categories`` answers, and its last committed game."""
        answer = self.op("categories", {"agents": [self.agent]})
        kept = (answer.body.get("categories") or {}).get(self.agent) if answer.ok else None
        if not isinstance(kept, list):
            return None
        rows = tuple(
            (
                c.get("id"),
                np.asarray(c.get("action")).tobytes(),
                c.get("usage"),
                c.get("success"),
            )
            for c in kept
            if isinstance(c, dict)
        )
        return (rows, repr(self.status().get("last")))
