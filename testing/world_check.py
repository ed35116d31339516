"""``check_world``: a world driven through every operation of docs/protocol.md, sections 3.3
and 3.4, with good and bad input: leases granted, renewed, stacked, released, expired and
forged; executions by strangers and with bad actions; the process's arms in one query."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from imitation_games.arbiter.game import new_lease
from imitation_games.core.types import ActionSpace, WorldInfo
from imitation_games.protocol.errors import GameError
from imitation_games.protocol.messages import GameId, Lease
from imitation_games.protocol.wire import info_from_wire, lease_to_wire
from imitation_games.testing.probe import (
    LEASE_SECONDS,
    Answer,
    ParticipantCheck,
    Wire,
    is_observation,
    outcome_codes,
    token,
)
from imitation_games.testing.report import Report

#: the agents the check's leases name (the check performs as them)
INITIATOR, IMITATOR, STRANGER = "check-initiator", "check-imitator", "check-stranger"
#: the run the check's games are of: far from a real run's numbers
RUN = 2**30


def reachable_action(info: WorldInfo, space: ActionSpace) -> np.ndarray:
    """An action well inside the world's reach: a short move about the workspace's middle
    (cartesian), or about the joints' middle (motor)."""
    if space == "cartesian":
        low, high = np.asarray(info.workspace.low), np.asarray(info.workspace.high)
        middle, span = (low + high) / 2, high - low
        return np.stack([middle - 0.2 * span, middle + 0.2 * span])
    limits = np.asarray(info.joint_limits)
    middle, span = limits.mean(axis=1), limits[:, 1] - limits[:, 0]
    return np.stack([middle - 0.1 * span, middle + 0.1 * span])


class WorldCheck(ParticipantCheck):
    """One check of world ``world_id``, as the arbiter (grant, release, revoke) and as the
    agents its leases name (execute)."""

    def __init__(self, wire: Wire, world_id: str, *, space: ActionSpace, wait: float = 0.0) -> None:
        self.wire = wire
        self.wait = wait
        self.world = world_id
        self.space = space
        self.report = Report("world", world_id)
        self._games = 0
        self.action = np.zeros((2, 3))

    def key(self, operation: str) -> str:
        """The key expression of the world's ``operation``."""
        return self.wire.keys.world(self.world, operation)

    def end_leases(self) -> None:
        """End every lease on the world (its ``revoke``)."""
        self.op("revoke", {})

    def lease(self, *, duration: float = LEASE_SECONDS, game: GameId | None = None) -> Lease:
        """A new lease of a new game (or of ``game``) on this world for the check's pair."""
        if game is None:
            self._games += 1
            game = GameId(RUN, self._games)
        return new_lease(
            world_id=self.world, game=game, agents=(INITIATOR, IMITATOR), duration=duration
        )

    def grant(self, lease: Lease) -> Answer:
        """Grant ``lease`` on the world."""
        return self.op("grant", {"lease": lease_to_wire(lease)})

    def execute(
        self, lease: str, *, performer: str = INITIATOR, action: Any = None, space: str = ""
    ) -> Answer:
        """Execute as ``performer`` under ``lease`` (the check's reachable action unless
        ``action``, in the check's space unless ``space``)."""
        body = {
            "action": self.action if action is None else action,
            "space": space or self.space,
            "lease": lease,
            "performer": performer,
        }
        return self.op("execute", body)

    def check(self) -> Report:
        """Every rule, in order; a world whose info cannot be read is reported at once."""
        if not self.presence():
            return self.report
        report = self.rules(
            self.malformed,
            self.grants,
            self.executions,
            self.noise,
            self.slots,
            self.expiry,
            self.arms,
        )
        self.end_leases()  # none of the check's left in force
        return report

    def presence(self) -> bool:
        self.holds_token("world", self.world)
        answer = self.op("info", {})
        try:
            info = info_from_wire(answer.body) if answer.ok else None
            problem = "" if info is None or info.world_id == self.world else "another world's id"
        except GameError as exc:
            info, problem = None, str(exc)
        if not self.rule(
            "info.fields",
            "info answers world, backend, low, high, joint_limits f8[6,2], rotation f8[3,3], "
            "translation, frame_rate, noise, seed",
            info is not None and not problem,
            problem or answer,
        ):
            return False
        assert info is not None
        self.action = reachable_action(info, self.space)
        arms = self.op("arms", {})
        worlds, lead = arms.body.get("worlds"), arms.body.get("lead")
        self.rule(
            "arms.lead",
            "arms answers lead and worlds, the world and its lead among them",
            arms.ok
            and isinstance(worlds, list)
            and isinstance(lead, str)
            and self.world in worlds
            and lead in worlds
            and lead == min(worlds),
            arms,
        )
        # the later rules' keys: the world's own, if it named no lead
        self.lead = lead if isinstance(lead, str) else self.world
        revoked = self.op("revoke", {})
        self.rule("revoke.answers", "revoke answers {}", revoked.ok, revoked)
        return True

    def malformed(self) -> None:
        self.refuses_malformed("grant")

    def grants(self) -> None:
        good = self.lease()
        bad = {
            "grant.short-token": Lease("short", self.world, good.game, good.agents, 5.0),
            "grant.no-duration": Lease(token(), self.world, good.game, good.agents, 0.0),
            "grant.other-world": Lease(token(), "check-elsewhere", good.game, good.agents, 5.0),
            "grant.three-agents": Lease(
                token(), self.world, good.game, (INITIATOR, IMITATOR, STRANGER), 5.0
            ),
            "grant.same-agent-twice": Lease(
                token(), self.world, good.game, (INITIATOR, INITIATOR), 5.0
            ),
        }
        for name, lease in bad.items():
            answer = self.grant(lease)
            self.rule(name, "a lease it cannot honour is refused with bad-request",
                      answer.is_error("bad-request"), answer)  # fmt: skip
        # nothing of those was granted: a valid one still takes the current slot
        granted = self.grant(good)
        again = self.grant(good)
        self.rule("grant.renewed", "a lease is granted; the same lease again renews it ({})",
                  granted.ok and again.ok, f"{granted.describe()}; {again.describe()}")  # fmt: skip
        self.current = good

    def executions(self) -> None:
        token_ = self.current.token
        cases = [
            ("execute.no-lease", "an execution under a token never granted", "lease",
             self.execute(token())),
            ("execute.stranger", "an execution by an agent the lease does not name", "lease",
             self.execute(token_, performer=STRANGER)),
            ("execute.bad-space", "an execution in an unknown action space", "bad-request",
             self.execute(token_, space="elsewhere")),
            ("execute.bad-shape", "an action of the wrong shape", "bad-request",
             self.execute(token_, action=np.zeros((3, 7)))),
            ("execute.nan", "an action with NaN", "bad-request",
             self.execute(token_, action=np.full(self.action.shape, np.nan))),
        ]  # fmt: skip
        if self.space == "cartesian":
            far = np.full(self.action.shape, 50.0)
            cases.append(("execute.unreachable", "an action 50 m away", "unreachable",
                          self.execute(token_, action=far)))  # fmt: skip
        for name, what, code, answer in cases:
            self.rule(name, f"{what} is refused with {code}", answer.is_error(code), answer)
        answer = self.execute(token_)
        self.rule(
            "execute.observes",
            "an execution under the lease by one it names answers observation f8[T,3]",
            answer.ok and is_observation(answer.body.get("observation")),
            answer,
        )
        imitator = self.execute(token_, performer=IMITATOR)
        self.rule(
            "execute.both-performers",
            "the lease's second agent may execute under it too",
            imitator.ok and is_observation(imitator.body.get("observation")),
            imitator,
        )
        released = self.op("release", {"token": token_})
        stale = self.execute(token_)
        self.rule(
            "release.ends",
            "release answers {}; an execution under the released lease is refused with lease",
            released.ok and stale.is_error("lease"),
            f"{released.describe()}; {stale.describe()}",
        )
        unknown = self.op("release", {"token": token()})
        self.rule("release.unknown-ignored", "release of an unknown token answers {}",
                  unknown.ok, unknown)  # fmt: skip

    def noise(self) -> None:
        """The observation of an execution depends on the game, the role and the count under
        the lease, not on the token or the time: the same game under a new lease sees the
        same noise."""
        seen: list[Any] = []
        game = self.lease().game
        for _ in range(2):
            lease = self.lease(game=game)
            self.grant(lease)
            answer = self.execute(lease.token)
            seen.append(answer.body.get("observation") if answer.ok else np.zeros(0))
            self.op("release", {"token": lease.token})
        same = all(is_observation(o) for o in seen) and np.array_equal(seen[0], seen[1])
        self.rule(
            "execute.keyed-noise",
            "the same game, role and count under a fresh lease observe exactly the same",
            same,
            "equal"
            if same
            else f"observations differ or missing: {[type(o).__name__ for o in seen]}",
        )

    def slots(self) -> None:
        current, following, third = self.lease(), self.lease(), self.lease()
        first, second = self.grant(current), self.grant(following)
        full = self.grant(third)
        self.rule(
            "grant.two-slots",
            "a current and a next lease are granted; a third is refused with leased",
            first.ok and second.ok and full.is_error("leased"),
            f"{first.describe()}; {second.describe()}; {full.describe()}",
        )
        used = self.execute(following.token)
        ended = self.execute(current.token)
        self.rule(
            "grant.next-ends-current",
            "using the next lease ends the current one (its executions then refused with lease)",
            used.ok and ended.is_error("lease"),
            f"next: {used.describe()}; current: {ended.describe()}",
        )
        revoked = self.op("revoke", {})
        after = self.execute(following.token)
        self.rule(
            "revoke.ends-all",
            "revoke answers {}; no lease is in force after it",
            revoked.ok and after.is_error("lease"),
            f"{revoked.describe()}; {after.describe()}",
        )

    def expiry(self) -> None:
        lease = self.lease(duration=0.3)
        granted = self.grant(lease)
        time.sleep(0.5)
        late = self.execute(lease.token)
        self.rule(
            "lease.expires",
            "an execution after the lease's duration (its own clock, from the grant) is "
            "refused with lease",
            granted.ok and late.is_error("lease"),
            f"{granted.describe()}; {late.describe()}",
        )

    def arms(self) -> None:
        lease = self.lease()
        self.grant(lease)
        key = self.wire.keys.arms(self.lead, "execute")
        good = {"world": self.world, "action": self.action, "space": self.space,
                "lease": lease.token, "performer": INITIATOR}  # fmt: skip
        executions = [good, {**good, "world": "check-elsewhere"}, "not a map",
                      {**good, "lease": token()}]  # fmt: skip
        answer = self.wire.call(key, {"executions": executions})
        results = answer.body.get("results")
        codes = outcome_codes(results, ok=lambda r: is_observation(r.get("observation")))
        self.rule(
            "arms.execute",
            f"{key} answers each execution in order: observation, bad-request (another "
            "process's world), bad-request (not a map), lease (no lease)",
            answer.ok and codes == ["ok", "bad-request", "bad-request", "lease"],
            f"{answer.describe()}; results {codes}",
        )
        lane = self.wire.call(
            self.wire.keys.lane(self.lead, "play"),
            {"run_seed": 1, "variant": "no-such-variant", "space": self.space, "games": []},
        )
        self.rule("lane.bad-variant", "a lane of an unknown variant is refused with bad-request",
                  lane.is_error("bad-request"), lane)  # fmt: skip
        self.op("release", {"token": lease.token})
