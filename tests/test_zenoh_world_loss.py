"""A world vanishing mid-run, in this process: its session closes while it executes an action.

The game under way is voided and neither participant keeps anything of it; no game is played
while the world is gone; when a world with the same id comes back the games resume, and the run
completes with every game exactly once.
"""

from __future__ import annotations

import threading
from typing import Any

import pytest

from imitation_games.testing.plugin import PopulationFactory
from imitation_games.testing.population import started_population
from imitation_games.testing.router import client, opened
from tests.zenoh_fixtures import EventLog, RunInThread, memory_snapshot, one_worker_config

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

VANISH_AT = 80


def _snapshots(pop: Any) -> dict[str, Any]:
    """Each agent's memory, a concluded earlier game counted as kept, and the game it is in:
    the one it holds staged, unless that is a decided game whose commit travels with the
    agent's next request."""
    return {
        agent_id: (
            memory_snapshot(service.agent, decided_before=VANISH_AT),
            None
            if service.agent.staged is None
            or (service.agent.concluded and service.agent.staged.game < VANISH_AT)
            else service.agent.staged,
        )
        for agent_id, service in pop.agent_services.items()
    }


def test_a_world_vanishing_voids_its_game_stops_play_and_play_resumes_on_its_return(
    imitation_router: str,
    imitation_population: PopulationFactory,
) -> None:
    config = one_worker_config(agents=3, games=300, seed=2, baseline_games=20)
    endpoint = imitation_router
    pop = imitation_population(config, prefix="vanish", arbiter=True, timeout=3.0)
    assert pop.arbiter is not None
    with opened(client(endpoint, "vanish")) as watcher:
        events = EventLog(watcher, pop.keys.events)
        world = pop.world_services["world-0"].world
        execute = world.execute
        asked, gone = threading.Event(), threading.Event()
        before: dict[str, Any] = {}

        def vanishing_execute(action: Any, **options: Any) -> Any:
            leased = {lease.token: lease.game.game for lease, _ in world.leases.in_force()}
            game = leased.get(options["lease"], 0)
            if game >= VANISH_AT and not asked.is_set():
                # every agent's committed memory as it is when the game is under way
                before.update(_snapshots(pop))
                asked.set()
                gone.wait(10)  # the test closes the world's session meanwhile
            return execute(action, **options)

        world.execute = vanishing_execute  # type: ignore[method-assign]
        runner = RunInThread(pop.arbiter, config).start()
        assert asked.wait(30)
        recorded = len(runner.games)
        pop.kill("world:world-0")
        gone.set()
        void = events.wait_for(
            lambda e: e.get("event") == "game-voided", timeout=10, what="a voided game"
        )
        assert void["game"] == recorded + 1 and "world-0" in void["reason"]
        events.wait_for(lambda e: e.get("event") == "world-left", timeout=10, what="world-0 left")
        # nothing was played or kept while the world was gone; the staged game was dropped
        assert len(runner.games) == recorded
        after = _snapshots(pop)
        for agent_id, (memory, playing) in after.items():
            assert memory == before[agent_id][0], f"{agent_id} kept part of the voided game"
            assert playing is None, f"{agent_id} is still in the voided game {playing}"
        voided_while_gone = pop.arbiter.voided

        pop.start_world("world-0")  # the same id, a new process's world
        result = runner.join(60)
        events.close()
    voided = pop.arbiter.voided
    assert [r.game.game for r in result.games] == list(range(1, config.games + 1))
    assert voided == voided_while_gone >= 1, "games were voided after the world came back"
    assert 0.0 <= result.baseline_success <= 1.0


def test_with_two_worlds_the_run_completes_on_one_when_the_other_is_gone_for_good(
    imitation_router: str,
) -> None:
    config = one_worker_config(agents=4, games=200, seed=2, baseline_games=0)
    endpoint = imitation_router
    with (
        started_population(endpoint, "one-left", config, worlds=2, timeout=3.0) as pop,
    ):
        assert pop.arbiter is not None
        runner = RunInThread(pop.arbiter, config).start()
        runner.wait_games(50, timeout=30)
        pop.kill("world:world-1")
        try:
            # the 150 games left take about 1-2 s on one world of a quiet machine, and up to
            # 15 s at a load average of 30 (both designs): a stall never finishes
            result = runner.join(30)
        except AssertionError:
            stalled = len(runner.games)
            runner.abandon(pop.arbiter)
            raise AssertionError(f"the run stalled at game {stalled} of {config.games}") from None
    assert [r.game.game for r in result.games] == list(range(1, config.games + 1))


def test_the_baseline_is_measured_on_a_world_that_is_there(imitation_router: str) -> None:
    config = one_worker_config(agents=4, games=200, seed=2, baseline_games=20)
    endpoint = imitation_router
    with (
        started_population(endpoint, "baseline", config, worlds=2, timeout=3.0) as pop,
    ):
        assert pop.arbiter is not None

        def at_the_last_game(record: Any) -> None:
            if record.game.game == config.games:
                pop.kill("world:world-0")  # every game is played; world-1 is still there

        runner = RunInThread(pop.arbiter, config, on_game=at_the_last_game).start()
        try:
            result = runner.join(30)
        except Exception as exc:
            raise AssertionError(f"the finished run was lost: {exc!r}") from exc
    assert len(result.games) == config.games
    assert 0.0 <= result.baseline_success <= 1.0
