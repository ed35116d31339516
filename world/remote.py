"""A world in another process, reached through Zenoh queries: the same port as :class:`World`."""

from __future__ import annotations

from typing import Any

import numpy as np
import zenoh

from imitation_games.core.types import ActionSpace, FloatArray, WorldInfo
from imitation_games.protocol.errors import BadRequest
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.messages import Lease
from imitation_games.protocol.timeouts import STEP_TIMEOUT
from imitation_games.protocol.wire import (
    array_field,
    field,
    info_from_wire,
    lease_to_wire,
    name_field,
)
from imitation_games.transport.nearby import Nearby
from imitation_games.transport.rpc import Sent, submit


class RemoteWorld:
    """A proxy of one world process (implements :class:`protocol.ports.WorldPort`); with
    ``nearby``, a world served by this very process is called directly."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        world_id: str,
        *,
        timeout: float = STEP_TIMEOUT,
        nearby: Nearby | None = None,
    ) -> None:
        self._session = session
        self._nearby = nearby
        self._keys = keys
        self.world_id = world_id
        self.timeout = timeout
        self._info: WorldInfo | None = None

    def _submit(self, operation: str, body: dict[str, Any]) -> Sent:
        return submit(
            self._session,
            self._keys.world(self.world_id, operation),
            body,
            timeout=self.timeout,
            nearby=self._nearby,
        )

    def _call(self, operation: str, body: dict[str, Any]) -> dict[str, Any]:
        return self._submit(operation, body).result()

    def info(self) -> WorldInfo:
        """The world's info (asked once, then remembered)."""
        if self._info is None:
            self._info = info_from_wire(self._call("info", {}))
        return self._info

    def process(self) -> tuple[str, list[str]]:
        """The first world of this world's process (whose lanes it serves) and all of them."""
        reply = self._call("arms", {})
        lead = name_field(reply, "lead")
        worlds = field(reply, "worlds", "list")
        if not all(isinstance(w, str) for w in worlds) or lead not in worlds:
            raise BadRequest(f"{self.world_id} named no process of its own: {reply}")
        return lead, [str(w) for w in worlds]

    def execute(
        self,
        action: FloatArray,
        *,
        space: ActionSpace,
        lease: str,
        performer: str,
    ) -> FloatArray:
        """Execute under a lease; the observation."""
        body = {
            "action": np.asarray(action, dtype=np.float64),
            "space": space,
            "lease": lease,
            "performer": performer,
        }
        return array_field(self._call("execute", body), "observation", width=3)

    def grant(self, lease: Lease) -> None:
        """Hand the world a lease."""
        self._call("grant", {"lease": lease_to_wire(lease)})

    def release(self, token: str) -> None:
        """End a lease."""
        self._call("release", {"token": token})

    def revoke(self) -> None:
        """End whatever lease is active."""
        self._call("revoke", {})
