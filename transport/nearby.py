"""Services of this process that its own callers reach without Zenoh.

A process that hosts both arms and agents (``imitation world --agent``: the agents in the
arm's process) plays most of a batch inside itself: the world's step messages to its own
agents and their executions on its own arms would each cost a round trip through the router
(about 0.55 ms of CPU in all), for a call between two threads of one process. A
:class:`Nearby` is the list of the services such a process declares; a caller given it
answers a query whose key one of them serves by calling that service directly.

The request and the reply are still encoded and decoded as on the wire, so a handler sees
exactly the body a remote caller would send, and a caller gets exactly the error a remote one
would. The service's lock keeps its operations one at a time, as its own thread does. What
the router's access rules no longer see is a call between two parts of one process, which
already holds both parts' credentials: only what the rules allow those parts anyway.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from imitation_games.protocol.codec import decode_reply, encode

if TYPE_CHECKING:
    from imitation_games.transport.rpc import Service


class Nearby:
    """The services of this process that callers given this object call directly."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._services: dict[str, Service] = {}
        #: queries answered directly so far
        self.calls = 0

    def add(self, service: Service) -> None:
        """Reach ``service`` (every key under its base) directly from now on."""
        with self._lock:
            self._services[service.base] = service

    def remove(self, service: Service) -> None:
        """No longer reach ``service`` directly (it is closing)."""
        with self._lock:
            if self._services.get(service.base) is service:
                del self._services[service.base]

    def find(self, key: str) -> Service | None:
        """The service of this process that answers ``key``, if any."""
        base = key.rsplit("/", 1)[0]
        with self._lock:
            return self._services.get(base)


class NearbyPending:
    """A query to a service of this process (the interface of :class:`transport.rpc.Pending`):
    answered when :meth:`result` is first asked, so that queries to other processes sent
    after it are under way meanwhile."""

    def __init__(self, nearby: Nearby, service: Service, key: str, body: dict[str, Any]) -> None:
        self.key = key
        self._nearby = nearby
        self._service = service
        self._payload = encode(body)
        self._reply: bytes | None = None

    def result(self) -> dict[str, Any]:
        """The reply's body; the service's GameError raised as a remote caller gets it."""
        if self._reply is None:
            self._nearby.calls += 1
            _ok, self._reply = self._service.respond(self.key.rsplit("/", 1)[-1], self._payload)
        return decode_reply(self._reply)
