"""A world in another process, reached through Zenoh queries: the same port as :class:`World`."""

from __future__ import annotations

from typing import Any

import numpy as np
import zenoh

from protocol.keys import Keys
from protocol.messages import Lease
from protocol.rpc import Later, call, submit
from protocol.wire import array_field, info_from_wire, key_to_wire, lease_to_wire
from world.types import ActionSpace, ExecutionKey, FloatArray, WorldInfo


class RemoteWorld:
    """A proxy of one world process (implements :class:`protocol.ports.WorldPort`)."""

    def __init__(
        self, session: zenoh.Session, keys: Keys, world_id: str, *, timeout: float = 10.0
    ) -> None:
        self._session = session
        self._keys = keys
        self.world_id = world_id
        self.timeout = timeout
        self._info: WorldInfo | None = None

    def _call(self, operation: str, body: dict[str, Any]) -> dict[str, Any]:
        return call(
            self._session, self._keys.world(self.world_id, operation), body, timeout=self.timeout
        )

    def info(self) -> WorldInfo:
        """The world's info (asked once, then remembered)."""
        if self._info is None:
            self._info = info_from_wire(self._call("info", {}))
        return self._info

    def execute(
        self,
        action: FloatArray,
        *,
        space: ActionSpace,
        key: ExecutionKey,
        lease: str,
        performer: str,
    ) -> FloatArray:
        """Execute under a lease; the observation."""
        body = {
            "action": np.asarray(action, dtype=np.float64),
            "space": space,
            "key": key_to_wire(key),
            "lease": lease,
            "performer": performer,
        }
        return array_field(self._call("execute", body), "observation", width=3)

    def grant(self, lease: Lease) -> None:
        """Hand the world a lease."""
        self._call("grant", {"lease": lease_to_wire(lease)})

    @staticmethod
    def _release_body(token: str, then_grant: Lease | None) -> dict[str, Any]:
        body: dict[str, Any] = {"token": token}
        if then_grant is not None:
            body["then_grant"] = lease_to_wire(then_grant)
        return body

    def release(self, token: str, *, then_grant: Lease | None = None) -> None:
        """End a lease; grant ``then_grant`` in the same step, if given."""
        self._call("release", self._release_body(token, then_grant))

    def release_later(self, token: str, *, then_grant: Lease | None = None) -> Later:
        """Start release; ``wait()`` for its answer."""
        pending = submit(
            self._session,
            self._keys.world(self.world_id, "release"),
            self._release_body(token, then_grant),
            timeout=self.timeout,
        )
        return Later(pending.result)

    def revoke(self) -> None:
        """End whatever lease is active."""
        self._call("revoke", {})


class WorldDirectory:
    """Remote worlds by id, one proxy each (an agent's way to the world its lease names)."""

    def __init__(self, session: zenoh.Session, keys: Keys, *, timeout: float = 10.0) -> None:
        self._session = session
        self._keys = keys
        self._timeout = timeout
        self._worlds: dict[str, RemoteWorld] = {}

    def __call__(self, world_id: str) -> RemoteWorld:
        world = self._worlds.get(world_id)
        if world is None:
            world = self._worlds[world_id] = RemoteWorld(
                self._session, self._keys, world_id, timeout=self._timeout
            )
        return world
