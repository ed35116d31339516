"""Repertoires for the category variance over Zenoh: one query per agent host process per
window, and a sampled CV under the distributed arbiter equal to simulate's."""

from __future__ import annotations

import contextlib
from typing import Any

import pytest

from imitation_games.agents.serve import AgentService, serve_agents
from imitation_games.arbiter.distributed import DistributedArbiter
from imitation_games.testing.population import Population
from tests.zenoh_fixtures import assert_same_rows, one_worker_config, reference_run

pytestmark = [pytest.mark.slow, pytest.mark.timeout(120)]


def test_one_host_process_answers_for_its_agents_and_the_sampled_cv_equals_simulates(
    imitation_router: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # 6 agents, CV sampled above 3 agents from 40 pairs: the sampled estimate and its standard
    # error must come out of up exactly as out of simulate.
    config = one_worker_config(
        agents=6, games=200, seed=5, baseline_games=0, cv_exact_up_to=3, cv_pairs=40
    )
    reference = reference_run(config)
    assert all(row.category_variance_se > 0 for row in reference.windows)
    asked: list[list[str]] = []
    answer = AgentService._repertoires

    def counted(self: AgentService, body: dict[str, Any]) -> dict[str, Any]:
        asked.append(list(body["agents"]))
        return answer(self, body)

    monkeypatch.setattr(AgentService, "_repertoires", counted)
    pop = Population(imitation_router, "scale-host", config)
    try:
        pop.start_world("world-0")
        host = pop.connection.open()
        pop.sessions["host"] = host
        services = serve_agents(
            host,
            pop.keys,
            pop.agent_ids,
            params=config.game,
            memory_dir=None,
            memory_file=None,
            save_interval=1.0,
            timeout=pop.timeout,
        )
        pop.agent_services = {s.agent.agent_id: s for s in services}
        # in the population's sessions, so that its close closes this one too
        pop.sessions["arbiter"] = pop.connection.open()
        arbiter = pop.arbiter = DistributedArbiter(
            pop.sessions["arbiter"],
            pop.keys,
            config.plan,
            agent_ids=pop.agent_ids,
            world_ids=pop.world_ids,
            timeout=pop.timeout,
            keep_records=True,
        )
        arbiter.wait_for_population(timeout=20)
        distributed = arbiter.play_run(0, reference.run_seed)
    finally:
        with contextlib.suppress(Exception):
            pop.close()
    assert_same_rows(distributed, reference)
    # one query per window to the one host process, naming only the sampled agents
    assert len(asked) == len(reference.windows) == 2
    assert all(set(names) <= set(pop.agent_ids) for names in asked)
