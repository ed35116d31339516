"""The rig of the bad-input tests (tests/test_zenoh_bad_*.py): a live population that has
played some games, a raw client session, the state a bad request must leave as it was, and the
builders of good and bad requests.

Each bad request must get an error reply (decoded with ``decode_reply``, which raises the
remote GameError subclass) whose code and message name the problem; the service must keep
serving; and the state must be unchanged: each agent's memory, run, repertoire, size and busy
flag, and the world's executions count and current lease.
"""

from __future__ import annotations

import secrets
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from imitation_games.app.config import resolve
from imitation_games.core.seeding import run_seeds
from imitation_games.protocol.codec import _ext_hook, decode_reply, encode
from imitation_games.protocol.errors import GameError
from imitation_games.protocol.messages import GameId, GameStart, Lease, Role
from imitation_games.protocol.wire import game_id_to_wire, lease_to_wire, start_to_wire
from imitation_games.testing.population import started_population
from imitation_games.testing.router import client, zenoh_router
from imitation_games.transport.rpc import call
from tests.zenoh_fixtures import AGENT_OPERATIONS, WORLD_OPERATIONS, memory_snapshot

PREFIX = "bad-input"
__all__ = ["AGENT_OPERATIONS", "WORLD_OPERATIONS"]  # re-exported for the tests

AGENT = "agent-0"
PARTNER = "agent-1"
WORLD = "world-0"


@dataclass
class Rig:
    """A live population that has played some games, and a raw client session."""

    pop: Any
    session: zenoh.Session
    seed: int

    def key(self, kind: str, operation: str) -> str:
        keys = self.pop.keys
        return keys.agent(AGENT, operation) if kind == "agent" else keys.world(WORLD, operation)

    def state(self) -> tuple[Any, ...]:
        """Everything a bad request must leave as it was."""
        agents = []
        for agent_id, service in sorted(self.pop.agent_services.items()):
            agent = service.agent
            staged = agent._game  # the game under way, if any: compared by identity
            agents.append((agent_id, memory_snapshot(agent), agent.busy, id(staged)))
        world = self.pop.world_services[WORLD].world
        leases = [(lease.token, expires) for lease, expires in world.leases.in_force()]
        return (tuple(agents), world.executions, leases)

    def wire_state(self) -> tuple[Any, ...]:
        """The agent's state as its own queryables report it (so it also keeps serving)."""
        base = self.pop.keys
        status = call(self.session, base.agent(AGENT, "status"), {}, timeout=5)
        size = call(self.session, base.agent(AGENT, "size"), {}, timeout=5)["size"]
        actions = call(self.session, base.agent(AGENT, "repertoire"), {}, timeout=5)["actions"]
        info = call(self.session, base.world(WORLD, "info"), {}, timeout=5)
        return (status, size, actions.shape, actions.tobytes(), info["world"])

    def lease(
        self, *, game: int = 1000, agents: tuple[str, ...] = (AGENT, PARTNER), duration: float = 30
    ) -> Lease:
        """A well-formed lease of WORLD with a fresh token (granted only if the test does)."""
        return Lease(secrets.token_hex(16), WORLD, GameId(0, game), agents, duration)

    def grant(self, lease: Lease) -> None:
        call(self.session, self.key("world", "grant"), {"lease": lease_to_wire(lease)}, timeout=5)

    def release(self, lease: Lease) -> None:
        call(self.session, self.key("world", "release"), {"token": lease.token}, timeout=5)

    def start(
        self, granted: Lease, as_role: Role = Role.INITIATOR, **changes: Any
    ) -> dict[str, Any]:
        """A game start for AGENT as a wire body, with ``changes`` applied to the body."""
        start = GameStart(granted.game, self.seed, as_role, "imitator-learns", "cartesian", granted)
        body = start_to_wire(start)
        body.update(changes)
        return body

    def action(self) -> np.ndarray:
        """A reachable cartesian action inside the workspace."""
        ws = self.pop.world_services[WORLD].world.info().workspace
        low, high = np.asarray(ws.low), np.asarray(ws.high)
        return np.stack([low + (high - low) * 0.3, low + (high - low) * 0.7])


# a smooth (T, 3) series, the shape of an observation
OBSERVATION = np.linspace([0.1, 0.0, 0.5], [0.2, 0.1, 0.6], 25)


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    config = resolve(overrides={"agents": 2, "games": 60, "seed": 4, "baseline_games": 0})
    seed = run_seeds(config.seed, 1)[0]
    # module-scoped (the rig's games are played once for every bad-input test), so the router
    # is the installed builder's rather than the function-scoped imitation_router fixture
    with zenoh_router() as endpoint, started_population(endpoint, PREFIX, config) as pop:
        assert pop.arbiter is not None
        pop.arbiter.play_run(0, seed)  # memories with categories, usage and successes
        assert all(s.agent.size() > 0 for s in pop.agent_services.values())
        session = client(endpoint, PREFIX).open()
        try:
            yield Rig(pop, session, seed)
        finally:
            session.close()


def raw_get(session: zenoh.Session, key: str, payload: bytes | None) -> list[zenoh.Reply]:
    """A query with exactly these payload bytes (or none); every reply."""
    if payload is None:
        return list(session.get(key, timeout=5))
    return list(session.get(key, payload=payload, timeout=5))


def expect_error(
    rig: Rig, key: str, payload: bytes | None, code: str, words: tuple[str, ...]
) -> GameError:
    """Send ``payload`` to ``key``: one error reply with ``code`` naming ``words``; the state
    (in the objects and as the wire reports it) is unchanged."""
    before, wire_before = rig.state(), rig.wire_state()
    replies = raw_get(rig.session, key, payload)
    assert len(replies) == 1, f"{key}: {len(replies)} replies"
    reply = replies[0]
    assert reply.err is not None, f"{key} accepted a bad request"
    with pytest.raises(GameError) as caught:
        decode_reply(reply.err.payload.to_bytes())
    error = caught.value
    assert error.code == code, f"{key}: {error.code} {error}"
    message = str(error).lower()
    for word in words:
        assert word.lower() in message, f"{key}: {word!r} not in {str(error)!r}"
    assert rig.state() == before, f"{key}: the state changed"
    assert rig.wire_state() == wire_before, f"{key}: the reported state changed"
    return error


def packed(message: Any) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def array_ext(dtype: str, shape: list[int], raw: bytes) -> msgpack.ExtType:
    return msgpack.ExtType(1, msgpack.packb([dtype, shape, raw], use_bin_type=True))


@dataclass(frozen=True)
class Case:
    """A bad request to one operation: how to build its payload, and the error it must get."""

    kind: str
    operation: str
    build: Callable[[Rig], bytes | None]
    code: str
    words: tuple[str, ...]


def without(body: dict[str, Any], name: str) -> dict[str, Any]:
    return {k: v for k, v in body.items() if k != name}


def nan_observation() -> np.ndarray:
    bad = OBSERVATION.copy()
    bad[3, 1] = np.nan
    return bad


def start_body(rig: Rig, as_role: Role = Role.INITIATOR, **changes: Any) -> dict[str, Any]:
    return rig.start(rig.lease(), as_role, **changes)


def imitate_payload(rig: Rig, observation: Any) -> bytes:
    return encode({"start": start_body(rig, Role.IMITATOR), "observation": observation})


GAME = game_id_to_wire(GameId(0, 1000))


def execute_payload(rig: Rig, granted: Lease | None = None, **changes: Any) -> bytes:
    body: dict[str, Any] = {
        "action": rig.action(),
        "space": "cartesian",
        "lease": (granted or rig.lease()).token,
        "performer": AGENT,
    }
    body.update(changes)
    return encode({k: v for k, v in body.items() if v is not MISSING})


MISSING = object()


def grant_payload(rig: Rig, **changes: Any) -> bytes:
    body = lease_to_wire(rig.lease())
    body.update(changes)
    return encode({"lease": body})


def decoded_body(payload: bytes) -> dict[str, Any]:
    """The body of an encoded request, decoded as a service decodes it."""
    return msgpack.unpackb(payload, ext_hook=_ext_hook, raw=False)["body"]
