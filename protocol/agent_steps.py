"""An agent's game steps as requests (docs/protocol.md section 3.2): each step's operation, its
body and how its reply is read, written once for every caller that asks an agent, whether it
queries the agent itself (:class:`agents.remote.RemoteAgent`) or holds the step for the
agent's host (:class:`agents.batch.HostedAgent`); :class:`SentSteps` gives both the
``*_later`` steps of :class:`protocol.ports.AgentPort`."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from imitation_games.core.types import FloatArray
from imitation_games.protocol.messages import GameId, GameStart, Performance
from imitation_games.protocol.ports import Later
from imitation_games.protocol.wire import array_field, field, game_id_to_wire, start_to_wire

T = TypeVar("T")


@dataclass(frozen=True)
class StepRequest(Generic[T]):
    """One request to an agent: the ``operation``, its ``body``, and ``read``, which turns the
    agent's reply into the step's result (BadRequest if the reply is malformed)."""

    operation: str
    body: dict[str, Any]
    read: Callable[[dict[str, Any]], T]


def _performance(reply: dict[str, Any]) -> Performance:
    if reply.get("observation") is None:
        return Performance(None)
    return Performance(array_field(reply, "observation", width=3))


def initiate(start: GameStart) -> StepRequest[Performance]:
    """As initiator: perform a category (or add one)."""
    return StepRequest("initiate", {"start": start_to_wire(start)}, _performance)


def imitate(start: GameStart, observation: FloatArray) -> StepRequest[Performance]:
    """As imitator: categorise ``observation`` and perform the category."""
    body = {"start": start_to_wire(start), "observation": np.asarray(observation)}
    return StepRequest("imitate", body, _performance)


def judge(game: GameId, observation: FloatArray) -> StepRequest[bool]:
    """As initiator: whether the imitation was recognised as the category performed."""
    body = {"id": game_id_to_wire(game), "observation": np.asarray(observation)}
    return StepRequest("judge", body, lambda reply: bool(field(reply, "success", "bool")))


def conclude(game: GameId, *, success: bool) -> StepRequest[int]:
    """Stage the outcome's updates; the result is the staged repertoire size."""
    body = {"id": game_id_to_wire(game), "success": success}
    return StepRequest("conclude", body, lambda reply: int(field(reply, "size", "int")))


def commit(game: GameId) -> StepRequest[None]:
    """Keep the staged game."""
    return StepRequest("commit", {"id": game_id_to_wire(game)}, lambda _reply: None)


def abort(game: GameId) -> StepRequest[None]:
    """Drop the staged game."""
    return StepRequest("abort", {"id": game_id_to_wire(game)}, lambda _reply: None)


class SentSteps(ABC):
    """The ``*_later`` steps of :class:`protocol.ports.AgentPort`, for a port that sends each
    step's request its own way (:meth:`send`)."""

    @abstractmethod
    def send(self, request: StepRequest[T]) -> Later[T]:
        """Send ``request`` (or hold it to be sent); its result once the reply is read."""

    def initiate_later(self, start: GameStart) -> Later[Performance]:
        """Start initiate."""
        return self.send(initiate(start))

    def imitate_later(self, start: GameStart, observation: FloatArray) -> Later[Performance]:
        """Start imitate."""
        return self.send(imitate(start, observation))

    def judge_later(self, game: GameId, observation: FloatArray) -> Later[bool]:
        """Start judge."""
        return self.send(judge(game, observation))

    def conclude_later(self, game: GameId, *, success: bool) -> Later[int]:
        """Start conclude; ``wait()`` gives the staged size."""
        return self.send(conclude(game, success=success))

    def abort_later(self, game: GameId) -> Later[None]:
        """Start abort."""
        return self.send(abort(game))
