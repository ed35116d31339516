"""An agent dying mid-game, in this process: its session is closed while it is in a game.

The game is voided and played again with the agents that are there; the survivor keeps nothing
of the voided game; the run goes on without the dead agent; the agent comes back from its
memory file (saved after every commit here) and plays again; every game is played exactly once.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

from imitation_games.agents.persistence import load_memory
from imitation_games.app.config import ExperimentConfig
from imitation_games.arbiter.distributed import DistributedArbiter
from imitation_games.arbiter.membership import Membership
from imitation_games.protocol.errors import PeerGone
from imitation_games.protocol.keys import Keys
from imitation_games.testing.plugin import PopulationFactory
from imitation_games.testing.router import client, opened, wait_until
from tests.zenoh_fixtures import EventLog, RunInThread, memory_snapshot, one_worker_config

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

KILL_AT = 100


class _Tripwire:
    """Wraps every agent: snapshots at the start of a game and after an abort, and kills the
    first initiator that is asked for its judgement in game KILL_AT or later."""

    def __init__(self, pop: Any) -> None:
        self.pop = pop
        self.before: dict[tuple[str, int], Any] = {}
        self.after_abort: dict[tuple[str, int], tuple[Any, bool]] = {}
        self.victim: tuple[str, int, Any] | None = None  # id, game, committed memory
        self.asked = threading.Event()
        self.killed = threading.Event()
        for agent_id, service in pop.agent_services.items():
            self._wrap(agent_id, service.agent)

    def _wrap(self, agent_id: str, agent: Any) -> None:
        initiate, imitate, judge, abort = agent.initiate, agent.imitate, agent.judge, agent.abort

        def snapshot_initiate(start: Any) -> Any:
            self.before[(agent_id, start.game.game)] = memory_snapshot(agent)
            return initiate(start)

        def snapshot_imitate(start: Any, observation: Any) -> Any:
            self.before[(agent_id, start.game.game)] = memory_snapshot(agent)
            return imitate(start, observation)

        def deadly_judge(game: Any, observation: Any) -> Any:
            if game.game >= KILL_AT and self.victim is None:
                self.victim = (agent_id, game.game, memory_snapshot(agent))
                self.asked.set()
                self.killed.wait(10)  # the test closes this agent's session meanwhile
                raise PeerGone(f"{agent_id} died in game {game.game}")
            return judge(game, observation)

        def snapshot_abort(game: Any) -> None:
            abort(game)
            self.after_abort[(agent_id, game.game)] = (memory_snapshot(agent), agent.busy)

        agent.initiate, agent.imitate = snapshot_initiate, snapshot_imitate
        agent.judge, agent.abort = deadly_judge, snapshot_abort


def _saving_at_once(
    imitation_population: PopulationFactory, config: ExperimentConfig, prefix: str, folder: Path
) -> tuple[Any, DistributedArbiter]:
    """A population with its arbiter whose agents save every commit to ``folder`` at once, on a
    short timeout: a killed agent's file then holds its last committed memory."""
    pop = imitation_population(
        config, prefix=prefix, arbiter=True, memory_dir=folder, save_interval=0.0, timeout=3.0
    )
    assert pop.arbiter is not None
    return pop, pop.arbiter


def test_an_agent_dying_mid_game_voids_it_and_the_run_goes_on(
    imitation_router: str, imitation_population: PopulationFactory, tmp_path: Path
) -> None:
    config = one_worker_config(agents=3, games=400, seed=2, baseline_games=0)
    pop, arbiter = _saving_at_once(imitation_population, config, "loss", tmp_path)
    with opened(client(imitation_router, "loss")) as watcher:
        events = EventLog(watcher, pop.keys.events)
        trip = _Tripwire(pop)
        runner = RunInThread(arbiter, config).start()
        assert trip.asked.wait(30), "no game reached its judgement"
        assert trip.victim is not None
        victim, number, committed = trip.victim
        pop.kill(f"agent:{victim}")
        trip.killed.set()

        void = events.wait_for(
            lambda e: e.get("event") == "game-voided" and e.get("game") == number,
            timeout=10,
            what=f"game {number} voided",
        )
        assert void["initiator"] == victim
        survivor = void["imitator"]
        # the survivor was told to abort and holds exactly what it held before the game
        assert trip.after_abort[(survivor, number)] == (trip.before[(survivor, number)], False)
        events.wait_for(
            lambda e: e.get("event") == "agent-left" and e.get("agent") == victim,
            timeout=10,
            what=f"{victim} left",
        )
        # the run goes on with the two others: the voided number again, and more
        runner.wait_games(number + 50, timeout=30)
        absent = runner.games[number - 1 : number + 50]
        assert all(victim not in (r.initiator, r.imitator) for r in absent)

        # the dead agent's file holds its last committed memory, the voided game not in it
        saved = load_memory(tmp_path / f"{victim}.msgpack", agent_id=victim)
        run, memory = saved.run, saved.memory
        assert len(memory) > 0
        back = pop.start_agent(victim)
        assert memory_snapshot(back.agent) == committed
        assert (run, len(memory)) == (0, back.agent.size())

        result = runner.join(60)
        events.close()
    voided = arbiter.voided
    numbers = [r.game.game for r in result.games]
    assert numbers == list(range(1, config.games + 1))
    assert voided >= 1
    rejoined = result.games[number + 50 :]
    assert any(victim in (r.initiator, r.imitator) for r in rejoined), "it never played again"


def test_an_agent_that_leaves_and_comes_back_while_the_others_play_is_announced(
    imitation_router: str,
    imitation_population: PopulationFactory,
    tmp_path: Path,
) -> None:
    config = one_worker_config(agents=3, games=300, seed=9, baseline_games=0)
    pop, arbiter = _saving_at_once(imitation_population, config, "rejoin", tmp_path)
    with opened(client(imitation_router, "rejoin")) as watcher:
        events = EventLog(watcher, pop.keys.events)
        membership = Membership(watcher, pop.keys)
        runner = RunInThread(arbiter, config).start()
        runner.wait_games(100, timeout=30)
        pop.kill("agent:agent-2")
        wait_until(
            lambda: "agent-2" not in membership.live("agent"), timeout=10, what="agent-2 gone"
        )
        runner.wait_games(len(runner.games) + 30, timeout=30)
        back = len(runner.games)
        assert pop.start_agent("agent-2").agent.size() > 0
        assert membership.wait_for(agents={"agent-2"}, worlds=0, timeout=10)
        result = runner.join(60)
        membership.close()
        events.close()
    # it did come back and play (so the run went on without it, then with it) ...
    assert any("agent-2" in (r.initiator, r.imitator) for r in result.games[back + 10 :])
    # ... and the arbiter said so
    said = [(e["event"], e.get("agent")) for e in events.events if "agent" in e]
    assert said == [("agent-left", "agent-2"), ("agent-rejoined", "agent-2")], said


@pytest.mark.timeout(30)
def test_an_agent_whose_token_came_back_is_not_drawn_until_it_is_settled(
    imitation_router: str,
) -> None:
    """The lanes draw from live_agents: an agent back after a crash must not play before the
    arbiter's poll has settled it (drawn first, one back empty hid its lapse)."""
    config = one_worker_config(agents=2, games=10)
    with (
        opened(client(imitation_router, "ready")) as arbiter_session,
        opened(client(imitation_router, "ready")) as agent_session,
    ):
        keys = Keys("ready")
        arbiter = DistributedArbiter(
            arbiter_session,
            keys,
            config.plan,
            agent_ids=["agent-0", "agent-1"],
            world_ids=["world-0"],
            timeout=2.0,
        )
        try:
            token = agent_session.liveliness().declare_token(keys.alive("agent", "agent-0"))
            wait_until(
                lambda: "agent-0" in arbiter.membership.live("agent"), timeout=10, what="token"
            )
            assert "agent-0" not in arbiter.live_agents()  # live, never settled
            arbiter._settled("agent-0", arbiter.membership.generation("agent", "agent-0"))
            assert arbiter.live_agents() == frozenset({"agent-0"})
            before = arbiter.membership.generation("agent", "agent-0")
            token.undeclare()  # the process dies and up restarts it
            token = agent_session.liveliness().declare_token(keys.alive("agent", "agent-0"))
            wait_until(
                lambda: arbiter.membership.generation("agent", "agent-0") == before + 2,
                timeout=10,
                what="the token to go and come back",
            )
            assert "agent-0" in arbiter.membership.live("agent")
            assert "agent-0" not in arbiter.live_agents()  # back, not settled again yet
            token.undeclare()
        finally:
            arbiter.close()
