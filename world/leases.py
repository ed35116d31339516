"""The world's record of who may use its arm and head, and until when."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from protocol.errors import BadRequest, LeaseRefused, WorldLeased
from protocol.messages import Lease
from world.types import ExecutionKey


@dataclass
class _Granted:
    lease: Lease
    expires: float


class LeaseBook:
    """One lease at a time: the world has one arm, so games on it are serial.

    Expiry runs on this process's monotonic clock from the moment of the grant.
    """

    def __init__(self, world_id: str, *, clock: Callable[[], float] = time.monotonic) -> None:
        self.world_id = world_id
        self._clock = clock
        self._current: _Granted | None = None

    def _active(self) -> _Granted | None:
        if self._current is not None and self._clock() >= self._current.expires:
            self._current = None
        return self._current

    def grant(self, lease: Lease) -> None:
        """Accept ``lease``; WorldLeased if another lease is still active."""
        self._check(lease)
        active = self._active()
        if active is not None and active.lease.token != lease.token:
            raise WorldLeased(f"world {self.world_id} is leased for game {active.lease.game}")
        self._current = _Granted(lease, self._clock() + lease.duration)

    def _check(self, lease: Lease) -> None:
        if lease.world_id != self.world_id:
            raise BadRequest(f"lease names world {lease.world_id!r}, this is {self.world_id!r}")
        if not (
            isinstance(lease.duration, (int, float))
            and math.isfinite(lease.duration)
            and lease.duration > 0
        ):
            raise BadRequest(f"lease duration must be a positive number, got {lease.duration!r}")
        if len(lease.token) < 16:
            raise BadRequest("lease token is too short to be unguessable (16 characters at least)")

    def release(self, token: str, *, then_grant: Lease | None = None) -> None:
        """End the lease ``token`` if it is the current one; then grant ``then_grant``, if
        given, in the same step (the next game's lease, handed over without a round trip of
        its own). A ``then_grant`` that is refused leaves the book as it was."""
        if then_grant is not None:
            self._check(then_grant)
            active = self._active()
            if active is not None and active.lease.token not in (token, then_grant.token):
                raise WorldLeased(f"world {self.world_id} is leased for game {active.lease.game}")
        if self._current is not None and self._current.lease.token == token:
            self._current = None
        if then_grant is not None:
            self._current = _Granted(then_grant, self._clock() + then_grant.duration)

    def revoke(self) -> None:
        """End whatever lease is active (an arbiter taking over after a crash)."""
        self._current = None

    def check(self, token: str, *, performer: str, key: ExecutionKey) -> Lease:
        """The lease that allows ``performer`` to execute ``key``; LeaseRefused saying why not."""
        active = self._active()
        if active is None or active.lease.token != token:
            raise LeaseRefused(
                f"no valid lease with that token on world {self.world_id} "
                "(missing, forged, expired or released)"
            )
        lease = active.lease
        if performer not in lease.agents:
            raise LeaseRefused(f"the lease of game {lease.game} is not for {performer!r}")
        if key.game != lease.game.game:
            raise LeaseRefused(f"the lease is for game {lease.game.game}, not game {key.game}")
        return lease
