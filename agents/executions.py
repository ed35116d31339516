"""An agent host's executions gathered into one message per world process and step.

A step message from a world process asks several agents of this host for their part in
several games at once. Their parts are run side by side (one worker thread each), and every
execution an agent asks of the arm meanwhile is held (:class:`ExecutionBatcher`): once every
part is either done or waiting for an execution, the executions held are sent in one query to
the world process that plays the games (``{prefix}/world/{lead}/arm/execute``, served by
:class:`world.serve.ArmsService`), whose reply answers each of them. The agents' code is that
of one process: only the port behind their bodies changes (:class:`BatchingWorlds`).

Each execution's noise is keyed by its lease and the world's count (never by timing), so the
observations are those of the executions sent one by one.
"""

from __future__ import annotations

import functools
import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from imitation_games.core.types import ActionSpace, FloatArray, WorldInfo
from imitation_games.protocol.errors import GameError, PeerGone, error_from_code
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.messages import Lease
from imitation_games.protocol.wire import array_field, field
from imitation_games.transport.nearby import Nearby
from imitation_games.transport.rpc import submit
from imitation_games.world.remote import RemoteWorld

_local = threading.local()


class _Held:
    def __init__(self, world_id: str, body: dict[str, Any]) -> None:
        self.world_id = world_id
        self.body = body
        self.observation: FloatArray | None = None
        self.error: BaseException | None = None
        self.answered = False


class _Workers:
    """Threads that run the parts of a step, as many as the largest step asked for."""

    def __init__(self) -> None:
        self._tasks: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._count = 0
        self._lock = threading.Lock()

    def run(self, tasks: list[Callable[[], None]]) -> None:
        with self._lock:
            while self._count < len(tasks):
                threading.Thread(target=self._work, name="step-part", daemon=True).start()
                self._count += 1
        for task in tasks:
            self._tasks.put(task)

    def _work(self) -> None:
        while True:
            self._tasks.get()()


class ExecutionBatcher:
    """Runs the parts of one step side by side, their executions sent together (to the arms
    of this process directly, with ``nearby``)."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, *, timeout: float, nearby: Nearby | None = None
    ) -> None:
        self._session = session
        self._nearby = nearby
        self._keys = keys
        self.timeout = timeout
        self._workers = _Workers()
        self._changed = threading.Condition()
        self._held: list[_Held] = []
        self._waiting = 0
        self._done = 0
        #: messages sent so far (one per world process and round of executions)
        self.sent = 0

    def run(self, parts: list[Callable[[], Any]], *, via: str) -> list[Any]:
        """Run ``parts`` side by side, their executions sent to the world process led by
        ``via``; each part's result, or the exception it raised. One step at a time."""
        results: list[Any] = [None] * len(parts)
        with self._changed:
            self._held, self._waiting, self._done = [], 0, 0

        def task(index: int) -> Callable[[], None]:
            def run_part() -> None:
                _local.batcher = self
                try:
                    results[index] = parts[index]()
                except BaseException as exc:  # handed back to the caller, not lost on a thread
                    results[index] = exc
                finally:
                    _local.batcher = None
                    with self._changed:
                        self._done += 1
                        self._changed.notify_all()

            return run_part

        self._workers.run([task(i) for i in range(len(parts))])
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._done + self._waiting == len(parts))
                if self._done == len(parts):
                    return results
                held, self._held = self._held, []
            self._send(held, via)
            with self._changed:
                for item in held:
                    item.answered = True
                self._waiting -= len(held)
                self._changed.notify_all()

    def execute(self, world_id: str, body: dict[str, Any]) -> FloatArray:
        """From a part's thread: hold an execution until the parts all wait; its observation."""
        item = _Held(world_id, body)
        with self._changed:
            self._held.append(item)
            self._waiting += 1
            self._changed.notify_all()
            self._changed.wait_for(lambda: item.answered)
        if item.error is not None:
            raise item.error
        assert item.observation is not None
        return item.observation

    def _send(self, held: list[_Held], via: str) -> None:
        self.sent += 1
        try:
            reply = submit(
                self._session,
                self._keys.arms(via, "execute"),
                {"executions": [{"world": item.world_id, **item.body} for item in held]},
                timeout=self.timeout,
                nearby=self._nearby,
            ).result()
            results = field(reply, "results", "list")
            if len(results) != len(held):
                raise GameError(f"the world process {via} answered {len(results)} executions")
        except (GameError, OSError, TimeoutError, zenoh.ZError) as exc:
            error = exc if isinstance(exc, GameError) else PeerGone(str(exc))
            for item in held:
                item.error = error
            return
        for item, result in zip(held, results, strict=True):
            try:
                if not isinstance(result, dict):
                    raise GameError("an execution's answer is a map")
                if "error" in result:
                    failure = field(result, "error", "map")
                    raise error_from_code(str(failure.get("code")), str(failure.get("message")))
                item.observation = array_field(result, "observation", width=3)
            except GameError as exc:
                item.error = exc


class _BatchingWorld:
    """A world as an agent's body reaches it: executions go with the step's others when the
    agent's part runs under a batcher, one by one otherwise."""

    def __init__(self, world_id: str, direct: Any) -> None:
        self.world_id = world_id
        self._direct = direct

    def info(self) -> WorldInfo:
        """The world's info (asked once)."""
        info: WorldInfo = self._direct.info()
        return info

    def execute(
        self, action: FloatArray, *, space: ActionSpace, lease: str, performer: str
    ) -> FloatArray:
        """Execute under a lease; the observation."""
        batcher: ExecutionBatcher | None = getattr(_local, "batcher", None)
        if batcher is None:
            observation: FloatArray = self._direct.execute(
                action, space=space, lease=lease, performer=performer
            )
            return observation
        body = {
            "action": np.asarray(action, dtype=np.float64),
            "space": space,
            "lease": lease,
            "performer": performer,
        }
        return batcher.execute(self.world_id, body)

    def grant(self, lease: Lease) -> None:
        """Not an agent's to do: the world's own port."""
        self._direct.grant(lease)

    def release(self, token: str) -> None:
        """Not an agent's to do: the world's own port."""
        self._direct.release(token)


class BatchingWorlds:
    """An agent host's way to the worlds: a remote world by id, whose executions go in one
    message with the others of the step when a part runs under an :class:`ExecutionBatcher`."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, *, timeout: float, nearby: Nearby | None = None
    ) -> None:
        self._remote = functools.partial(RemoteWorld, session, keys, timeout=timeout, nearby=nearby)
        self._worlds: dict[str, _BatchingWorld] = {}

    def __call__(self, world_id: str) -> _BatchingWorld:
        world = self._worlds.get(world_id)
        if world is None:
            world = self._worlds[world_id] = _BatchingWorld(world_id, self._remote(world_id))
        return world
