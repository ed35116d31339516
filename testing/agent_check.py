"""``check_agent``: an agent driven through every operation of docs/protocol.md, section 3.2,
with good and bad input, against a world the check serves itself (so it sees every execution
the agent makes, and under which lease)."""

from __future__ import annotations

import time

import numpy as np

from imitation_games.core.types import ExecutionKey, action_shape
from imitation_games.protocol.messages import GameId, Lease, Role
from imitation_games.protocol.wire import game_id_to_wire
from imitation_games.testing.agent_probe import NOBODY, PEER, AgentProbe
from imitation_games.testing.probe import (
    LEASE_SECONDS,
    is_observation,
    outcome_codes,
    token,
)
from imitation_games.testing.report import Report

_STATUS_FIELDS = {
    "run": int,
    "size": int,
    "busy": bool,
    "concluded": bool,
    "params": dict,
    "host": list,
}


class AgentCheck(AgentProbe):
    """One check of agent ``agent_id``: every rule of docs/protocol.md section 3.2, in order."""

    def check(self) -> Report:
        """Every rule, in order; a participant that does not answer its status at all is
        reported at once."""
        if not self.presence():
            return self.report
        return self.rules(
            self.malformed,
            self.missing_game,
            self.refused_starts,
            self.first_game,
            self.staged_game,
            self.stale_leases,
            self.imitator,
            self.reads,
            self.step,
        )

    def presence(self) -> bool:
        self.holds_token("agent", self.agent)
        answer = self.op("status", {})
        wrong = [
            name
            for name, kind in _STATUS_FIELDS.items()
            if not isinstance(answer.body.get(name), kind)
            or (kind is int and isinstance(answer.body.get(name), bool))
        ]
        # present, each nil when there is none
        wrong += [name for name in ("game", "identity", "last") if name not in answer.body]
        host = answer.body.get("host", [])
        if answer.ok and self.agent not in host:
            wrong.append("host (without the agent)")
        if not self.rule(
            "status.fields",
            "status answers run, size, busy, game, concluded, identity, last, params, host",
            answer.ok and not wrong,
            answer if not answer.ok or not wrong else f"wrong or missing: {', '.join(wrong)}",
        ):
            return False
        self.lead = min(str(name) for name in host)
        run = answer.body["run"] + 1 if answer.body["run"] < 2**31 - 2 else 1
        reset = self.op("reset", {"run": run, "force": True})
        idle, seen = self.idle(size=0)
        after = self.status()
        self.rule(
            "reset.empties",
            "reset {run, force} answers {} and leaves run = run, size 0, no game",
            reset.ok and idle and after.get("run") == run,
            f"{reset.describe()}; {seen} run={after.get('run')!r}",
        )
        self.run = run
        return True

    def malformed(self) -> None:
        self.refuses_malformed("initiate")
        answer = self.op("initiate", {})
        self.rule(
            "malformed.missing-field",
            "initiate without start is refused with bad-request",
            answer.is_error("bad-request"),
            answer,
        )
        lease = self.lease(self.game(), (PEER, self.agent))
        nan = np.full((5, 3), np.nan)
        answer = self.op("imitate", {"start": self.start(lease, Role.IMITATOR), "observation": nan})
        self.rule(
            "malformed.nan-observation",
            "an observation with NaN is refused with bad-request",
            answer.is_error("bad-request"),
            answer,
        )
        flat = np.zeros((5, 2))
        answer = self.op(
            "imitate", {"start": self.start(lease, Role.IMITATOR), "observation": flat}
        )
        self.rule(
            "malformed.observation-shape",
            "an observation not of shape (T, 3) is refused with bad-request",
            answer.is_error("bad-request"),
            answer,
        )
        self.world.release(lease.token)
        idle, seen = self.idle(size=0)
        self.rule("malformed.no-state-change", "refused requests change nothing", idle, seen)

    def missing_game(self) -> None:
        missing = game_id_to_wire(GameId(self.run, 10**6))
        obs = np.zeros((4, 3))
        for operation, body in (
            ("judge", {"id": missing, "observation": obs}),
            ("conclude", {"id": missing, "success": True}),
            ("commit", {"id": missing}),
        ):
            answer = self.op(operation, body)
            self.rule(
                f"missing-game.{operation}",
                f"{operation} of a game it is not playing is refused with unknown-game",
                answer.is_error("unknown-game"),
                answer,
            )
        answer = self.op("abort", {"id": missing})
        self.rule(
            "abort.unknown-ignored",
            "abort of a game it is not playing answers {}",
            answer.ok,
            answer,
        )

    def refused_starts(self) -> None:
        lease = self.lease(self.game(), (self.agent, PEER))
        cases = [
            ("start.role-mismatch", "initiate of a start whose role is 1", "bad-request",
             {"start": self.start(lease, Role.IMITATOR)}),
            ("start.not-in-lease", "initiate under a lease that does not name it", "bad-request",
             {"start": self.start(Lease(lease.token, self.world_id, lease.game,
                                        (PEER, NOBODY), LEASE_SECONDS), Role.INITIATOR)}),
            ("start.wrong-run", "initiate of a game of another run", "unknown-game",
             {"start": self.start(lease, Role.INITIATOR, game=GameId(self.run + 7, 1))}),
        ]  # fmt: skip
        for name, what, code, body in cases:
            answer = self.op("initiate", body)
            idle, seen = self.idle(size=0)
            self.rule(
                name,
                f"{what} is refused with {code} and changes nothing",
                answer.is_error(code) and idle,
                f"{answer.describe()}; {seen}",
            )
        self.world.release(lease.token)

    def first_game(self) -> None:
        game = self.game()
        lease = self.lease(game, (self.agent, PEER))
        before = self.world.executions
        answer = self.op("initiate", {"start": self.start(lease, Role.INITIATOR)})
        moved = self.world.executions - before
        self.rule(
            "initiate.empty-memory",
            "with an empty memory, initiate adds a category (one execution) and answers "
            "observation nil",
            answer.ok
            and "observation" in answer.body
            and answer.body["observation"] is None
            and moved == 1,
            f"{answer.describe()}; executions under the lease: {moved}",
        )
        concluded = self.op("conclude", {"id": game_id_to_wire(game), "success": False})
        status = self.status()
        self.rule(
            "conclude.stages",
            "conclude answers the staged size; status then names the game, concluded",
            concluded.ok
            and concluded.body.get("size") == 1
            and status.get("game") == game_id_to_wire(game)
            and status.get("concluded") is True,
            f"{concluded.describe()}; status game={status.get('game')!r} "
            f"concluded={status.get('concluded')!r}",
        )
        committed = self.op("commit", {"id": game_id_to_wire(game)})
        idle, seen = self.idle(size=1)
        last = self.status().get("last")
        self.rule(
            "commit.keeps",
            "commit answers {}; the category is kept, no game held, last is the game",
            committed.ok and idle and last == game_id_to_wire(game),
            f"{committed.describe()}; {seen} last={last!r}",
        )
        kept = self.repertoire()
        again = self.op("commit", {"id": game_id_to_wire(game)})
        idle, seen = self.idle(size=1)
        self.rule(
            "commit.repeated",
            "a repeated commit is refused with unknown-game and changes nothing (categories, "
            "usage, success, last game)",
            again.is_error("unknown-game")
            and idle
            and kept is not None
            and self.repertoire() == kept,
            f"{again.describe()}; {seen}",
        )
        self.world.release(lease.token)

    def staged_game(self) -> None:
        game = self.game()
        lease = self.lease(game, (self.agent, PEER))
        kept = self.repertoire()
        before = self.world.executions
        answer = self.op("initiate", {"start": self.start(lease, Role.INITIATOR)})
        moved = self.world.executions - before
        shown = answer.body.get("observation")
        self.rule(
            "initiate.performs",
            "with categories, initiate executes one under the game's lease and answers its "
            "observation (T, 3)",
            answer.ok and is_observation(shown) and moved == 1,
            f"{answer.describe()}; executions under the lease: {moved}",
        )
        other = self.game()
        second = self.lease(other, (self.agent, PEER))
        busy = self.op("initiate", {"start": self.start(second, Role.INITIATOR)})
        self.rule(
            "busy.second-game",
            "initiate of another game while one is under way is refused with busy",
            busy.is_error("busy"),
            busy,
        )
        reset = self.op("reset", {"run": self.run + 1})
        self.rule("busy.reset", "reset while a game is under way is refused with busy",
                  reset.is_error("busy"), reset)  # fmt: skip
        self.world.release(second.token)
        observation = shown if is_observation(shown) else np.zeros((4, 3))
        judged = self.op("judge", {"id": game_id_to_wire(game), "observation": observation})
        self.rule(
            "judge.answers",
            "judge of the game it initiated answers success: bool",
            judged.ok and isinstance(judged.body.get("success"), bool),
            judged,
        )
        twice = self.op("judge", {"id": game_id_to_wire(game), "observation": observation})
        self.rule(
            "judge.repeated",
            "a second judge (a step out of order) is refused with unknown-game",
            twice.is_error("unknown-game"),
            twice,
        )
        concluded = self.op("conclude", {"id": game_id_to_wire(game), "success": True})
        aborted = self.op("abort", {"id": game_id_to_wire(game)})
        idle, seen = self.idle(size=1)
        after = self.repertoire()
        self.rule(
            "abort.after-stage",
            "abort after conclude answers {} and drops everything the game staged (the "
            "categories' actions, usage and success, and the last game kept are as before)",
            concluded.ok and aborted.ok and idle and kept is not None and after == kept,
            f"conclude {concluded.describe()}; abort {aborted.describe()}; {seen}; kept "
            f"unchanged: {after == kept} (last game {after[1] if after else None})",
        )
        again = self.op("abort", {"id": game_id_to_wire(game)})
        self.rule("abort.repeated", "abort again answers {} (idempotent)", again.ok, again)
        self.world.release(lease.token)

    def stale_leases(self) -> None:
        released = self.lease(self.game(), (self.agent, PEER))
        self.world.release(released.token)
        expired = self.lease(self.game(), (self.agent, PEER), duration=0.2)
        time.sleep(0.3)
        forged = Lease(token(), self.world_id, self.game(), (self.agent, PEER), LEASE_SECONDS)
        for name, lease in (
            ("lease.released", released),
            ("lease.expired", expired),
            ("lease.forged", forged),
        ):
            answer = self.op("initiate", {"start": self.start(lease, Role.INITIATOR)})
            idle, seen = self.idle(size=1)
            self.rule(
                name,
                "initiate under a stale lease fails with the world's lease error and leaves "
                "no game held",
                answer.is_error("lease") and idle,
                f"{answer.describe()}; {seen}",
            )

    def imitator(self) -> None:
        game = self.game()
        lease = self.lease(game, (PEER, self.agent))
        action = self.world.info().sample_action(self._rng, self.space)
        shown = self.world.observe(action, space=self.space, key=ExecutionKey(1, 1, 0, 0))
        before = self.world.executions
        answer = self.op(
            "imitate", {"start": self.start(lease, Role.IMITATOR), "observation": shown}
        )
        moved = self.world.executions - before
        self.rule(
            "imitate.performs",
            "imitate with categories performs the recognised one under the lease and answers "
            "its observation (T, 3)",
            answer.ok and is_observation(answer.body.get("observation")) and moved == 1,
            f"{answer.describe()}; executions under the lease: {moved}",
        )
        concluded = self.op("conclude", {"id": game_id_to_wire(game), "success": True})
        carried = self.op("size", {"commit": game_id_to_wire(game)})
        status = self.status()
        self.rule(
            "commit.carried",
            "a request carrying commit: GameId keeps that game before it is answered",
            concluded.ok
            and carried.ok
            and status.get("busy") is False
            and status.get("last") == game_id_to_wire(game),
            f"conclude {concluded.describe()}; size {carried.describe()}; status "
            f"busy={status.get('busy')!r} last={status.get('last')!r}",
        )
        self.world.release(lease.token)

    def reads(self) -> None:
        status = self.status()
        size, via = status.get("size"), (status.get("params") or {}).get("via_points", 1)
        targets = via if isinstance(via, int) and not isinstance(via, bool) and via >= 1 else 1
        width = int(np.prod(action_shape(self.space, targets=targets)))
        answer = self.op("repertoire", {})
        actions = answer.body.get("actions")
        self.rule(
            "repertoire.shape",
            f"repertoire answers actions f8[size, {width}]",
            answer.ok and isinstance(actions, np.ndarray) and actions.shape == (size, width),
            f"{answer.describe()}; size {size!r}",
        )
        many = self.op("repertoires", {"agents": [self.agent, NOBODY]})
        got = many.body.get("repertoires")
        self.rule(
            "repertoires.its-own",
            "repertoires answers the named agents it serves, leaving others out",
            many.ok and isinstance(got, dict) and set(got) == {self.agent},
            many,
        )
        kept = self.op("categories", {"agents": [self.agent, NOBODY]})
        categories = (kept.body.get("categories") or {}).get(self.agent)
        fields = {"id", "action", "usage", "success"}
        self.rule(
            "categories.fields",
            "categories answers each kept category's id, action, usage and success",
            kept.ok
            and isinstance(categories, list)
            and len(categories) == size
            and all(isinstance(c, dict) and fields <= c.keys() for c in categories),
            kept,
        )

    def step(self) -> None:
        key = self.wire.keys.agent(self.lead, "step")
        bad = self.wire.call(key, {"items": "not a list"})
        self.rule("step.malformed", "a step whose items are not a list is refused with "
                  "bad-request", bad.is_error("bad-request"), bad)  # fmt: skip
        game = self.game()
        lease = self.lease(game, (self.agent, PEER))
        wire_game = game_id_to_wire(game)
        begin = {"start": self.start(lease, Role.INITIATOR)}
        items = [
            {"agent": self.agent, "op": "initiate", "body": begin},
            {"agent": NOBODY, "op": "abort", "body": {"id": wire_game}},
            {"agent": self.agent, "op": "commit", "body": {"id": wire_game}},
        ]  # fmt: skip
        answer = self.wire.call(key, {"items": items, "via": self.world_id})
        results = answer.body.get("results")
        shape = outcome_codes(results, ok=lambda r: "ok" in r)
        first = results[0].get("ok", {}) if isinstance(results, list) and results else {}
        self.rule(
            "step.items",
            f"step on {key} answers each item in order: its agent's initiate ok, an agent not of "
            "the host unknown-game, a commit (not a step) bad-request",
            answer.ok
            and shape == ["ok", "unknown-game", "bad-request"]
            and is_observation(first.get("observation")),
            f"{answer.describe()}; results {shape}",
        )
        rest = [
            {"agent": self.agent, "op": "conclude", "body": {"id": wire_game, "success": False}},
        ]
        concluded = self.wire.call(key, {"items": rest, "via": None})
        aborted = self.wire.call(
            key, {"items": [{"agent": self.agent, "op": "abort", "body": {"id": wire_game}}]}
        )
        idle, seen = self.idle()
        self.rule(
            "step.abort",
            "conclude then abort as step items answer ok and leave no game held",
            concluded.ok and aborted.ok and idle,
            f"{concluded.describe()}; {aborted.describe()}; {seen}",
        )
        self.world.release(lease.token)
