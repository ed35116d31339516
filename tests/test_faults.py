"""Faults injected into real processes mid-run: the router, a world and a hung agent.
After each, games.csv holds every game exactly once and the run's measures come from it."""

import csv
import json
import signal
import time
from pathlib import Path

import pytest

from tests.processes import Population

pytestmark = pytest.mark.slow

AGENTS = ["agent-0", "agent-1", "agent-2"]
GAMES = 900
EXPERIMENT = ("--agents", "3", "--games", str(GAMES), "--baseline-games", "20", "--timeout", "3")


@pytest.fixture
def population(tmp_path: Path):
    population = Population(tmp_path)
    try:
        yield population
    finally:
        population.stop()


def _playing(population: Population, hosts: dict[str, list[str]] | None = None) -> None:
    """Start the router, the world, the agents (each host process's, or all in one) and the
    arbiter; back once 300 games are decided."""
    population.router()
    population.world()
    for process, names in (hosts or {"agents": AGENTS}).items():
        population.agents(names, process=process)
    population.arbiter(*EXPERIMENT)
    population.wait_for_games(300)


def _finish(population: Population) -> list[dict]:
    arbiter = population.processes["arbiter"]
    assert arbiter.wait(timeout=240) == 0, population.log("arbiter")
    games = list(csv.DictReader((population.out / "games.csv").open()))
    assert [int(g["game"]) for g in games] == list(range(1, GAMES + 1))
    summary = json.loads((population.out / "summary.json").read_text())
    assert summary["complete"]
    successes = [int(g["success"]) for g in games[-1000:]]
    assert summary["final"]["success"] == pytest.approx(sum(successes) / len(successes), abs=1e-4)
    return games


def test_the_run_survives_the_router_being_killed_and_restarted(population) -> None:
    _playing(population)
    population.signal("router", signal.SIGKILL)
    time.sleep(1.0)  # the router stays away a while: the processes must wait, not fail
    population.router()
    _finish(population)
    assert "agent-rejoined" in population.log("arbiter")


def test_games_resume_when_a_killed_world_comes_back(population) -> None:
    _playing(population)
    population.signal("world-0", signal.SIGKILL)
    time.sleep(1.5)
    population.world()
    _finish(population)
    assert "world-left" in population.log("arbiter")


def test_a_hung_agent_is_treated_as_gone_and_rejoins_when_it_wakes(population) -> None:
    _playing(population, {"agents-a": AGENTS[:2], "agents-b": AGENTS[2:]})
    population.signal("agents-b", signal.SIGSTOP)
    time.sleep(3.0)  # well past the one-second lease
    population.signal("agents-b", signal.SIGCONT)
    _finish(population)
    log = population.log("arbiter")
    assert "agent-left agent=agent-2" in log
    assert "agent-rejoined agent=agent-2" in log
