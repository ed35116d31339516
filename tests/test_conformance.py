"""The conformance checks of docs/protocol.md: the built-in agent and world keep every rule
(in this process, as real processes, and through ``imitation check``); an agent broken on
purpose fails the check, with the rule it breaks named."""

from __future__ import annotations

import json
from typing import Any

import pytest

from imitation_games.agents.serve import AgentService
from imitation_games.protocol.wire import game_id_from_wire
from imitation_games.testing import check_agent, check_world, small_config
from imitation_games.testing.plugin import PopulationFactory
from tests.processes import run_command


def test_the_built_in_agent_and_world_keep_every_rule(
    imitation_router: str, imitation_population: PopulationFactory
) -> None:
    pop = imitation_population(small_config(agents=2))
    agent = check_agent(imitation_router, "agent-0", prefix=pop.prefix)
    assert agent.passed, agent.text()
    world = check_world(imitation_router, "world-0", prefix=pop.prefix)
    assert world.passed, world.text()
    # every operation of the contract was driven, with bad input as well as good
    names = {rule.name for rule in agent.rules}
    for rule in (
        "malformed.not-msgpack",
        "lease.expired",
        "abort.after-stage",
        "commit.repeated",
        "missing-game.commit",
        "step.items",
        "commit.carried",
    ):
        assert rule in names  # fmt: skip
    assert {"grant.two-slots", "lease.expires", "execute.keyed-noise", "arms.execute"} <= {
        rule.name for rule in world.rules
    }


class KeepsWhatItAborts(AgentService):
    """Broken on purpose: an abort of a concluded game keeps it instead of dropping it."""

    def _abort(self, body: dict[str, Any]) -> dict[str, Any]:
        game = game_id_from_wire(body["id"])
        if self.agent.concluded and self.agent.staged == game:
            self.agent.commit(game)
            return {}
        return super()._abort(body)


class TakesACommitTwice(AgentService):
    """Broken on purpose: a commit of the game it kept last answers {} again (a commit made
    idempotent, which lets a replayed commit pass unnoticed)."""

    def _commit(self, body: dict[str, Any]) -> dict[str, Any]:
        game = game_id_from_wire(body["id"])
        if self.agent.staged is None and self.agent.last_committed == game:
            return {}
        return super()._commit(body)


class AnswersCategoriesAsAList(AgentService):
    """Broken on purpose: its categories answer is a list where the contract has a map."""

    def _categories(self, body: dict[str, Any]) -> dict[str, Any]:
        return {"categories": [1, 2]}


@pytest.mark.parametrize(
    ("broken", "rule", "seen"),
    [
        (KeepsWhatItAborts, "abort.after-stage", "kept unchanged: False"),
        (TakesACommitTwice, "commit.repeated", "ok {}"),
    ],
)
def test_a_broken_agent_fails_the_rule_it_breaks_alone(
    imitation_router: str,
    imitation_population: PopulationFactory,
    broken: type[AgentService],
    rule: str,
    seen: str,
) -> None:
    pop = imitation_population(small_config(agents=2), prefix="broken", agents=[])  # the world
    session = pop._session("agent:broken-0")
    pop.agent_services["broken-0"] = broken(  # closed with the population
        session, pop.keys, "broken-0", params=pop.config.game, timeout=5.0
    )
    report = check_agent(imitation_router, "broken-0", prefix="broken")
    assert not report.passed
    assert [failed.name for failed in report.failed] == [rule], report.text()
    assert seen in report.rule(rule).seen  # what it answered, in the report
    assert f"FAIL  {rule}" in report.text()


def test_an_answer_the_check_cannot_take_apart_fails_a_rule_and_the_check_goes_on(
    imitation_router: str, imitation_population: PopulationFactory
) -> None:
    pop = imitation_population(small_config(agents=2), prefix="garbled", agents=[])
    session = pop._session("agent:garbled-0")
    pop.agent_services["garbled-0"] = AnswersCategoriesAsAList(
        session, pop.keys, "garbled-0", params=pop.config.game, timeout=5.0
    )
    report = check_agent(imitation_router, "garbled-0", prefix="garbled")  # no exception
    failed = {rule.name: rule for rule in report.failed}
    assert "first_game.answered" in failed, report.text()
    assert "AttributeError" in failed["first_game.answered"].seen
    names = [rule.name for rule in report.rules]
    assert "step.items" in names, names  # the groups after it ran
    # on a world with no lease of the failed group's left standing in their way
    assert not any("WorldLeased" in rule.seen for rule in report.failed), report.text()


def test_an_agent_nobody_serves_fails_at_once(imitation_router: str) -> None:
    report = check_agent(imitation_router, "nobody-here", prefix="empty", timeout=1.0, wait=0.5)
    assert not report.passed
    assert [rule.name for rule in report.rules] == ["alive", "status.fields"]


@pytest.mark.slow
def test_imitation_check_against_agent_and_world_processes(
    imitation_router: str, imitation_population: PopulationFactory
) -> None:
    pop = imitation_population(small_config(agents=2), processes=True)
    common = ["--connect", imitation_router, "--prefix", pop.prefix]
    agent = run_command("check", "agent", "agent-0", *common, cwd=None, timeout=120)
    assert agent.returncode == 0, agent.stdout + agent.stderr
    assert agent.stdout.strip().endswith("rules passed")
    world = run_command("check", "world", "world-0", *common, "--json", cwd=None, timeout=120)
    assert world.returncode == 0, world.stdout + world.stderr
    report = json.loads(world.stdout)
    assert report["passed"] is True and all(rule["passed"] for rule in report["rules"])
