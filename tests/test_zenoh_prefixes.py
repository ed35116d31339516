"""Two experiments with different key prefixes on one router do not interfere.

Both use the same participant names (agent-0, agent-1, world-0), and one prefix lies inside
the other's key space ("exp" and "exp/inner"), so a key built or matched carelessly would
cross over. Both run at the same time; each must play exactly its own in-process run, each
arbiter must see only its own agents and worlds, and each world must have executed exactly
what its own run needed.
"""

from __future__ import annotations

import threading
from typing import Any

import pytest

from imitation_games.app.config import ExperimentConfig, resolve
from imitation_games.app.population import LocalPopulation
from imitation_games.arbiter.run import RunResult
from imitation_games.core.seeding import run_seeds
from imitation_games.testing.population import started_population
from imitation_games.testing.router import client, opened
from tests.zenoh_fixtures import EventLog, game_rows

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]


def _local(config: ExperimentConfig) -> tuple[RunResult, int]:
    """The in-process run and how many executions its world made."""
    local = LocalPopulation.build(config)
    seed = run_seeds(config.seed, 1)[0]
    result = local.play(config, run=0, run_seed=seed)
    return result, local.world.executions


def _without_variance(result: RunResult) -> list[tuple[Any, ...]]:
    return [(w.run, w.game, w.success_rate, w.categories) for w in result.windows]


def test_two_prefixes_on_one_router_run_at_once_without_seeing_each_other(
    imitation_router: str,
) -> None:
    configs = {
        "exp": resolve(overrides={"agents": 3, "games": 300, "seed": 1, "baseline_games": 30}),
        "exp/inner": resolve(
            overrides={"agents": 2, "games": 250, "seed": 2, "baseline_games": 30}
        ),
    }
    expected = {prefix: _local(config) for prefix, config in configs.items()}
    results: dict[str, RunResult] = {}
    errors: list[BaseException] = []
    endpoint = imitation_router
    with (
        started_population(endpoint, "exp", configs["exp"]) as outer,
        started_population(endpoint, "exp/inner", configs["exp/inner"]) as inner,
    ):
        pops = {"exp": outer, "exp/inner": inner}
        with opened(client(endpoint, "exp")) as watcher:
            events = {p: EventLog(watcher, pop.keys.events) for p, pop in pops.items()}
            start = threading.Barrier(2)

            def play(prefix: str) -> None:
                arbiter = pops[prefix].arbiter
                assert arbiter is not None
                try:
                    start.wait(timeout=10)
                    results[prefix] = arbiter.play_run(0, expected[prefix][0].run_seed)
                except BaseException as exc:
                    errors.append(exc)

            threads = [threading.Thread(target=play, args=(p,)) for p in pops]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join(timeout=60)
            assert not errors, errors
            for prefix, pop in pops.items():
                arbiter = pop.arbiter
                assert arbiter is not None
                assert arbiter.membership.live("agent") == set(pop.agent_ids), prefix
                assert arbiter.membership.live("world") == {"world-0"}, prefix
                assert arbiter.voided == 0, prefix
            executions = {
                p: pop.world_services["world-0"].world.executions for p, pop in pops.items()
            }
            for log in events.values():
                log.close()
    for prefix, (local, local_executions) in expected.items():
        assert game_rows(results[prefix]) == game_rows(local), prefix
        assert _without_variance(results[prefix]) == _without_variance(local), prefix
        assert results[prefix].baseline_success == local.baseline_success, prefix
        assert executions[prefix] == local_executions, prefix
        # each follower of a prefix heard only that experiment
        started = [e for e in events[prefix].events if e.get("event") == "run-started"]
        assert [(e["agents"], e["games"]) for e in started] == [
            (configs[prefix].agents, configs[prefix].games)
        ], prefix
        assert {e["_key"] for e in events[prefix].events} == {f"{prefix}/results/event"}
