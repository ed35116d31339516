"""The installed pytest plugin (imitation_games.testing.plugin): its router, its populations
in process and as processes, and a run with the arbiter against what is on the router; and a
researcher's folder outside the checkout that uses it with no conftest.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from imitation_games.protocol.keys import Keys
from imitation_games.testing import small_config
from imitation_games.testing.plugin import PopulationFactory
from imitation_games.testing.router import client, opened, wait_alive, wait_served
from imitation_games.transport.rpc import Service, call


def test_every_export_is_what_its_module_defines_even_once_the_modules_are_loaded() -> None:
    """A name exported beside a submodule of the same name would turn into the submodule
    once that is imported (the ``population`` function once did)."""
    import importlib

    import imitation_games.testing as kit

    for name in kit.__all__:
        module = importlib.import_module(f"imitation_games.testing.{kit._EXPORTS[name]}")
        assert getattr(kit, name) is getattr(module, name), name


def test_the_router_fixture_is_a_loopback_router_sessions_meet_on(imitation_router: str) -> None:
    assert imitation_router.startswith("tcp/127.0.0.1:")
    with (
        opened(client(imitation_router, "meet")) as server,
        opened(client(imitation_router, "meet")) as caller,
    ):
        service = Service(server, "meet/echo", {"back": lambda body: body}, name="echo")
        try:
            wait_served(caller, "meet/echo/back", timeout=20)
            assert call(caller, "meet/echo/back", {"x": 3}, timeout=5.0) == {"x": 3}
        finally:
            service.close()


def test_an_in_process_population_is_live_on_the_router(
    imitation_router: str, imitation_population: PopulationFactory
) -> None:
    first = imitation_population(small_config(agents=4), worlds=2)
    second = imitation_population(small_config(agents=2), agents=["agent-1"])
    assert first.prefix != second.prefix  # a new prefix each: populations do not meet
    assert sorted(first.agent_services) == ["agent-0", "agent-1", "agent-2", "agent-3"]
    assert sorted(second.agent_services) == ["agent-1"]
    with opened(client(imitation_router, first.prefix)) as session:
        wait_alive(
            session, first.prefix, agents=first.agent_ids, worlds=["world-0", "world-1"], timeout=10
        )
        status = call(session, Keys(first.prefix).agent("agent-2", "status"), {}, timeout=5.0)
        assert status["host"] == ["agent-2"]


@pytest.mark.slow
def test_a_population_of_processes_plays_a_run_with_the_arbiter(
    imitation_population: PopulationFactory, imitation_run
) -> None:
    config = small_config(agents=4, games=100, window=50, baseline_games=20)
    pop = imitation_population(config, processes=True)
    assert {name for name in pop.processes.started} == {"worlds", "agents"}
    tables = imitation_run(
        prefix=pop.prefix, config=config, agents=pop.agent_ids, worlds=pop.world_ids
    )
    assert len(tables.games) == 100 and list(tables.metrics["game"]) == [50, 100]
    assert tables.summary["complete"] is True
    assert (tables.folder / "journal.csv").exists()


@pytest.mark.slow
def test_a_folder_outside_the_checkout_uses_the_fixtures_with_no_conftest(tmp_path: Path) -> None:
    (tmp_path / "test_mine.py").write_text(
        "from imitation_games.testing import check_agent\n\n\n"
        "def test_mine(imitation_router, imitation_population):\n"
        "    pop = imitation_population()\n"
        "    assert check_agent(imitation_router, 'agent-0', prefix=pop.prefix).passed\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_mine.py"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "1 passed" in done.stdout
