"""Agents reached in their host processes one message a host and step.

A world process playing several games in lockstep asks for one step of every game before it
waits for any: :class:`HostedAgent` ports only hold their requests in a :class:`StepOutbox`,
and :meth:`StepOutbox.flush` sends what is held as one query to each host process
(``{prefix}/agent/{lead}/step``), whose reply answers every item in order.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from imitation_games.protocol.agent_steps import SentSteps, StepRequest
from imitation_games.protocol.errors import GameError, error_from_code
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.messages import GameId
from imitation_games.protocol.wire import field, game_id_to_wire
from imitation_games.transport.nearby import Nearby
from imitation_games.transport.rpc import submit

T = TypeVar("T")


class SessionClosed(RuntimeError):
    """This process's own session closed under a step: the process is leaving, and what its
    games would report says nothing of their agents (so it is no port failure: the batch
    ends, and the arbiter, which hears nothing back, voids every game of it)."""


class Held(Generic[T]):
    """A request held in an outbox (implements :class:`protocol.ports.Later`): answered by
    the outbox's flush; ``wait()`` gives its result or raises its error."""

    def __init__(self, read: Callable[[dict[str, Any]], T]) -> None:
        self._read = read
        self._reply: dict[str, Any] | None = None
        self._error: GameError | None = None

    def answer(self, reply: dict[str, Any]) -> None:
        """The host's reply to this item."""
        self._reply = reply

    def fail(self, error: GameError) -> None:
        """The host refused this item, or could not be reached."""
        self._error = error

    def wait(self) -> T:
        """The item's result (once flushed), or its error raised."""
        if self._error is not None:
            raise self._error
        if self._reply is None:
            raise GameError("a step was waited for before it was sent")
        try:
            return self._read(self._reply)
        except GameError as exc:  # a malformed reply fails this item alone
            self._error = exc
            raise


class StepOutbox:
    """Requests to agents, held until :meth:`flush` sends them, one query per host process
    (answered directly by a host of this process, with ``nearby``)."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        *,
        timeout: float,
        via: str | None = None,
        nearby: Nearby | None = None,
    ) -> None:
        self._session = session
        self._nearby = nearby
        self._keys = keys
        self.timeout = timeout
        #: the world process whose arms the agents send their executions to, together
        self.via = via
        self._held: dict[str, list[tuple[dict[str, Any], Held[Any]]]] = {}
        #: messages sent so far (one per host and step)
        self.sent = 0

    def hold(self, host: str, item: dict[str, Any], read: Callable[[dict[str, Any]], T]) -> Held[T]:
        """Hold ``item`` (agent, op, body) for the host process led by ``host``."""
        held: Held[T] = Held(read)
        self._held.setdefault(host, []).append((item, held))
        return held

    def flush(self) -> None:
        """Send every held request, one query per host process, all under way at once, and
        hand each item its answer (or the host's failure, to each of its items)."""
        batches, self._held = self._held, {}
        pending = []
        for host, items in batches.items():
            try:
                query = submit(
                    self._session,
                    self._keys.agent(host, "step"),
                    {"items": [item for item, _ in items], "via": self.via},
                    timeout=self.timeout,
                    nearby=self._nearby,
                )
            except zenoh.ZError as exc:
                raise SessionClosed(f"cannot ask the agents of {host}: {exc}") from exc
            pending.append((items, query))
        self.sent += len(pending)
        for items, reply in pending:
            try:
                results = field(reply.result(), "results", "list")
                if len(results) != len(items):
                    raise GameError(f"{reply.key} answered {len(results)} of {len(items)} requests")
            except (GameError, OSError, TimeoutError) as exc:
                if self._session.is_closed():  # no answer because this process is leaving
                    raise SessionClosed(f"no answer from {reply.key}: the session closed") from exc
                error = exc if isinstance(exc, GameError) else GameError(str(exc))
                for _, held in items:
                    held.fail(error)
                continue
            for (_, held), result in zip(items, results, strict=True):
                if isinstance(result, dict) and isinstance(result.get("ok"), dict):
                    held.answer(result["ok"])
                elif isinstance(result, dict) and isinstance(result.get("error"), dict):
                    held.fail(
                        error_from_code(
                            str(result["error"].get("code")), str(result["error"].get("message"))
                        )
                    )
                else:
                    held.fail(GameError(f"{reply.key} answered a request with neither"))


class HostedAgent(SentSteps):
    """One agent of a host process, as a lockstep driver plays its games: every step is held
    in ``outbox`` and sent with the other agents' of its host (the ``*_later`` steps of
    :class:`protocol.ports.AgentPort`). ``commit`` is a decided game of the agent's that it
    has not been told to keep: it goes with the agent's first request."""

    def __init__(
        self, agent_id: str, host: str, outbox: StepOutbox, *, commit: GameId | None = None
    ) -> None:
        self._id = agent_id
        self.host = host
        self._outbox = outbox
        self._commit = commit

    @property
    def agent_id(self) -> str:
        """The agent's name."""
        return self._id

    @property
    def undelivered(self) -> GameId | None:
        """The commit it was given, if no request has carried it yet (the agent's game
        ended before it was asked anything)."""
        return self._commit

    def send(self, request: StepRequest[T]) -> Held[T]:
        """Hold ``request`` in the outbox, carrying the commit if one is still due."""
        body = request.body
        if self._commit is not None:
            body = {**body, "commit": game_id_to_wire(self._commit)}
            self._commit = None
        item = {"agent": self._id, "op": request.operation, "body": body}
        return self._outbox.hold(self.host, item, request.read)
