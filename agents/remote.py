"""An agent in another process, reached through Zenoh queries: the same port as :class:`Agent`."""

from __future__ import annotations

import threading
from typing import Any, TypeVar

import numpy as np
import zenoh

from imitation_games.core.types import FloatArray
from imitation_games.protocol import agent_steps as steps
from imitation_games.protocol.agent_steps import SentSteps, StepRequest
from imitation_games.protocol.errors import BadRequest
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.messages import GameId, GameStart, Performance
from imitation_games.protocol.timeouts import STEP_TIMEOUT
from imitation_games.protocol.wire import field, game_id_to_wire
from imitation_games.transport.rpc import RemoteStep, Sent, submit

T = TypeVar("T")


class RemoteAgent(SentSteps):
    """The arbiter's proxy of one agent process (implements :class:`protocol.ports.AgentPort`)."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, agent_id: str, *, timeout: float = STEP_TIMEOUT
    ) -> None:
        self._session = session
        self._keys = keys
        self._id = agent_id
        self.timeout = timeout
        # A decided game's commit waiting to go with the next request; the lock makes
        # exactly one request carry it, sent before any later one.
        self._lock = threading.Lock()
        self._commit_due: GameId | None = None

    @property
    def agent_id(self) -> str:
        """The agent's name."""
        return self._id

    def _call(self, operation: str, body: dict[str, Any]) -> dict[str, Any]:
        return self._submit(operation, body).result()

    def _submit(self, operation: str, body: dict[str, Any]) -> Sent:
        with self._lock:
            due, self._commit_due = self._commit_due, None
            if due is not None:
                body = {**body, "commit": game_id_to_wire(due)}
            return submit(
                self._session, self._keys.agent(self._id, operation), body, timeout=self.timeout
            )

    def _step(self, request: StepRequest[T]) -> T:
        return request.read(self._call(request.operation, request.body))

    def send(self, request: StepRequest[T]) -> RemoteStep[T]:
        """Query the agent with ``request`` (carrying a deferred commit, if one is due)."""
        pending = self._submit(request.operation, request.body)
        return RemoteStep(lambda: request.read(pending.result()))

    def initiate(self, start: GameStart) -> Performance:
        """As initiator: perform a category (or add one)."""
        return self._step(steps.initiate(start))

    def imitate(self, start: GameStart, observation: FloatArray) -> Performance:
        """As imitator: categorise and perform."""
        return self._step(steps.imitate(start, observation))

    def judge(self, game: GameId, observation: FloatArray) -> bool:
        """As initiator: was the imitation recognised as the category performed?"""
        return self._step(steps.judge(game, observation))

    def conclude(self, game: GameId, *, success: bool) -> int:
        """Stage the outcome's updates; the staged repertoire size."""
        return self._step(steps.conclude(game, success=success))

    def commit(self, game: GameId) -> None:
        """Keep the staged game."""
        self._step(steps.commit(game))

    def defer_commit(self, game: GameId) -> None:
        """Commit ``game`` with the next request to this agent instead of a query of its own
        (or hand it to the lane of the agent's next game: :meth:`take_due`)."""
        self.flush()  # one due already cannot happen in a game run; never lose one all the same
        with self._lock:
            self._commit_due = game

    def take_due(self) -> GameId | None:
        """The deferred commit, if one is due, now the caller's to deliver (a lane carries it
        to the world process that plays the agent's next game, which sends it with that
        game's first request to the agent)."""
        with self._lock:
            due, self._commit_due = self._commit_due, None
        return due

    def flush(self) -> None:
        """Send a deferred commit now, if one is due."""
        with self._lock:
            due, self._commit_due = self._commit_due, None
        if due is not None:
            self.commit(due)

    def abort(self, game: GameId) -> None:
        """Drop the staged game."""
        self._step(steps.abort(game))

    def repertoire_actions(self) -> FloatArray:
        """The kept categories' actions."""
        reply = self._call("repertoire", {})
        value = field(reply, "actions", "array")
        return np.asarray(value, dtype=np.float64)

    def host_repertoires(self, agent_ids: list[str]) -> RemoteStep[dict[str, FloatArray]]:
        """Start asking this agent's host process for the repertoires of ``agent_ids`` (those
        it serves answer; the others are left out of the reply)."""
        pending = self._submit("repertoires", {"agents": agent_ids})
        wanted = set(agent_ids)

        def repertoires() -> dict[str, FloatArray]:
            reply = field(pending.result(), "repertoires", "map")
            return {
                str(name): np.asarray(actions, dtype=np.float64)
                for name, actions in reply.items()
                if name in wanted
            }

        return RemoteStep(repertoires)

    def host_categories(self, agent_ids: list[str]) -> RemoteStep[dict[str, list[dict[str, Any]]]]:
        """Start asking this agent's host process for the whole categories (``id``,
        ``action``, ``usage``, ``success``) of ``agent_ids`` (those it serves answer)."""
        pending = self._submit("categories", {"agents": agent_ids})
        wanted = set(agent_ids)

        def categories() -> dict[str, list[dict[str, Any]]]:
            reply = field(pending.result(), "categories", "map")
            found: dict[str, list[dict[str, Any]]] = {}
            for name, kept in reply.items():
                if name not in wanted:
                    continue
                if not isinstance(kept, list) or not all(isinstance(c, dict) for c in kept):
                    raise BadRequest(f"the categories of {name} are not a list of maps")
                found[str(name)] = kept
            return found

        return RemoteStep(categories)

    def size(self) -> int:
        """The number of kept categories."""
        return int(field(self._call("size", {}), "size", "int"))

    def reset(self, run: int, *, identity: str | None = None, force: bool = False) -> None:
        """Empty the memory for run ``run`` (of the run folder ``identity``, if given; with
        ``force``, even a memory of another run or experiment)."""
        body: dict[str, Any] = {"run": run}
        if identity is not None:
            body["identity"] = identity
        if force:
            body["force"] = True
        self._call("reset", body)

    def status(self) -> dict[str, Any]:
        """Run, size and whether a game is under way."""
        return self._call("status", {})
