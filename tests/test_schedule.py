"""The run scheduler with plain in-process agents and worlds: the draws in game order, voided
games played again first with a new pair and changing nothing, several worlds at once with
games of uneven length, windows closed in order after exactly their last game, and stops."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from imitation_games.agents.agent import Agent
from imitation_games.app.config import resolve
from imitation_games.app.population import agent_ids
from imitation_games.arbiter.game import GameRecord
from imitation_games.arbiter.pairing import Pairing
from imitation_games.arbiter.run import play_local_run
from imitation_games.arbiter.schedule import (
    AHEAD_PER_ARM,
    MAX_VOIDS_IN_A_ROW,
    Draw,
    Everyone,
    RunScheduler,
    TooManyVoids,
)
from imitation_games.protocol.errors import ObservationLost
from imitation_games.protocol.messages import GameId
from imitation_games.world.sim.kinematic import KinematicBackend
from imitation_games.world.world import World
from tests.helpers import play_one

SEED = 11

pytestmark = pytest.mark.timeout(120)


class Refusing(Agent):
    """An agent that fails to conclude the games of ``refuse`` (shared by the population): the
    first participant to conclude such a game voids it, as a lost observation would."""

    def __init__(self, *args: Any, refuse: set[int], lock: threading.Lock, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.refuse = refuse
        self.lock = lock

    def conclude(self, game_id: GameId, *, success: bool) -> int:
        with self.lock:
            refused = game_id.game in self.refuse
            self.refuse.discard(game_id.game)
        if refused:
            raise ObservationLost(f"game {game_id} was not seen")
        return super().conclude(game_id, success=success)


class Watched(Agent):
    """An agent that writes down, in a log shared by the population, the games it starts and
    commits and when the measures read its repertoire."""

    def __init__(self, *args: Any, log: list[tuple[str, int]], lock: threading.Lock, **kw: Any):
        super().__init__(*args, **kw)
        self.log = log
        self.lock = lock

    def initiate(self, start: Any) -> Any:
        with self.lock:
            self.log.append(("start", start.game.game))
        return super().initiate(start)

    def imitate(self, start: Any, observation: Any) -> Any:
        with self.lock:
            self.log.append(("start", start.game.game))
        return super().imitate(start, observation)

    def commit(self, game_id: GameId) -> None:
        super().commit(game_id)
        with self.lock:
            self.log.append(("commit", game_id.game))

    def repertoire_actions(self) -> Any:
        with self.lock:
            self.log.append(("repertoire", 0))
        return super().repertoire_actions()


class Slow(World):
    """A world whose executions take an uneven, seeded time: games on several worlds then
    finish out of order."""

    def __init__(self, backend: Any, *, seed: int) -> None:
        super().__init__(backend)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()

    def execute(self, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            pause = float(self._rng.uniform(0.0, 0.002))
        time.sleep(pause)
        return super().execute(*args, **kwargs)


def _config(**overrides: Any) -> Any:
    values = {"agents": 3, "games": 120, "seed": SEED, "window": 50, "baseline_games": 0}
    return resolve(overrides={**values, **overrides})


def _population(config: Any, *, worlds: int = 1, kind: type[Agent] = Agent, **agent_options: Any):
    directory = {
        f"world-{i}": (Slow if worlds > 1 else World)(
            KinematicBackend(world_id=f"world-{i}", noise=config.noise),
            **({"seed": i} if worlds > 1 else {}),
        )
        for i in range(worlds)
    }
    agents = [
        kind(name, params=config.game, worlds=directory.__getitem__, **agent_options)
        for name in agent_ids(config.agents)
    ]
    return agents, directory


def _draws(count: int, games: int, voided: set[int], *, arms: int = 1) -> list[tuple[str, str]]:
    """The pair of each game 1..games when the games in ``voided`` are voided once each, as
    the queue of drawn games makes them on one world: as game n starts, the queue is drawn
    ahead to ``AHEAD_PER_ARM * arms`` games; a voided n is drawn again, with the next pair,
    before the games drawn ahead are played."""
    ids = agent_ids(count)
    pairing = Pairing.of_run(_seed(SEED))
    draw = lambda: tuple(ids[i] for i in pairing.draw(count))  # noqa: E731
    pairs: dict[int, tuple[str, str]] = {}
    queue: dict[int, tuple[str, str]] = {}
    drawn = 0
    for number in range(1, games + 1):
        if number not in queue:
            drawn += 1
            queue[drawn] = draw()
        pair = queue.pop(number)
        while len(queue) < AHEAD_PER_ARM * arms and drawn < games:
            drawn += 1
            queue[drawn] = draw()
        if number in voided:
            pair = draw()
        pairs[number] = pair
    return [pairs[n] for n in range(1, games + 1)]


def _seed(seed: int) -> int:
    from imitation_games.core.seeding import run_seeds

    return run_seeds(seed, 1)[0]


def _play(config: Any, agents: list[Agent], worlds: dict[str, World], **options: Any) -> Any:
    return RunScheduler(
        plan=config.plan,
        run=0,
        run_seed=_seed(config.seed),
        agents={a.agent_id: a for a in agents},
        worlds=worlds,
        **options,
    ).play()


def test_one_world_plays_every_game_in_order_with_pairs_drawn_in_game_order() -> None:
    config = _config(agents=4, games=250, window=100)
    agents, worlds = _population(config)
    result = play_local_run(
        plan=config.plan,
        run=0,
        run_seed=_seed(SEED),
        agents=agents,
        world=worlds["world-0"],
        world_id="world-0",
    )
    assert [r.game.game for r in result.games] == list(range(1, 251))
    assert [(r.initiator, r.imitator) for r in result.games] == _draws(4, 250, set())
    assert [w.game for w in result.windows] == [100, 200, 250]
    assert result.voided == 0
    assert worlds["world-0"].leases.in_force() == []  # every lease was released


@pytest.mark.parametrize("voided", [{5}, {50, 51}, {7, 120}])
@pytest.mark.slow
def test_a_voided_game_is_played_again_first_with_a_new_pair_and_changes_nothing(
    voided: set[int],
) -> None:
    config = _config()
    refuse, lock = set(voided), threading.Lock()
    agents, worlds = _population(config, kind=Refusing, refuse=refuse, lock=lock)
    result = _play(config, agents, worlds)
    assert not refuse, "a game meant to be voided was never tried"
    assert result.voided == len(voided)
    assert [r.game.game for r in result.games] == list(range(1, config.games + 1))
    assert [(r.initiator, r.imitator) for r in result.games] == _draws(3, config.games, voided)
    # The voids changed no memory: the decided games alone, played one by one with the same
    # pairs, give the same games and the same memories.
    replayed, world = _population(config)
    by_id = {a.agent_id: a for a in replayed}
    again: list[GameRecord] = []
    for record in result.games:
        again.append(
            play_one(
                world["world-0"],
                by_id[record.initiator],
                by_id[record.imitator],
                record.game.game,
                run_seed=_seed(SEED),
                variant=config.variant,
                space=config.action_space,
            )
        )
    assert again == result.games
    for played, reference in zip(agents, replayed, strict=True):
        assert played.memory.next_id == reference.memory.next_id
        np.testing.assert_array_equal(played.repertoire_actions(), reference.repertoire_actions())


def test_a_run_whose_every_game_is_voided_stops() -> None:
    config = _config(games=10)
    refuse = set(range(1, 11))

    class Never(set):
        def discard(self, _value: object) -> None:  # every try fails, not just the first
            pass

    agents, worlds = _population(config, kind=Refusing, refuse=Never(refuse), lock=threading.Lock())
    with pytest.raises(TooManyVoids, match=f"{MAX_VOIDS_IN_A_ROW} games in a row"):
        _play(config, agents, worlds)
    assert all(not agent.busy for agent in agents)  # every voided game was aborted
    assert worlds["world-0"].leases.in_force() == []


@pytest.mark.slow
def test_several_worlds_play_each_game_once_never_one_agent_in_two_and_close_windows_in_order() -> (
    None
):
    config = _config(agents=6, games=300, window=50)
    log: list[tuple[str, int]] = []
    agents, worlds = _population(config, worlds=3, kind=Watched, log=log, lock=threading.Lock())
    started_on: dict[int, set[str]] = {}
    for world_id, world in worlds.items():
        book_grant = world.leases.grant

        def grant(lease: Any, _grant: Any = book_grant, _w: str = world_id) -> None:
            _grant(lease)
            started_on.setdefault(lease.game.game, set()).add(_w)

        world.leases.grant = grant  # type: ignore[method-assign]
    result = _play(config, agents, worlds)
    assert [r.game.game for r in result.games] == list(range(1, 301))
    # An agent asked into a second game while in one refuses it (Busy), which would void it.
    assert result.voided == 0
    # every game on one world, and all three worlds in use
    assert all(len(on) == 1 for on in started_on.values())
    assert set().union(*started_on.values()) == set(worlds)
    # the pairs were drawn in game order, whatever order the games were played in
    assert [(r.initiator, r.imitator) for r in result.games] == _draws(6, 300, set())
    # and games did finish out of order (else this proved little)
    committed = [n for kind, n in log if kind == "commit"]
    assert committed != sorted(committed)
    # Each window's variance was taken after its last game and before any later game began.
    assert [w.game for w in result.windows] == list(range(50, 301, 50))
    reads = [i for i, (kind, _) in enumerate(log) if kind == "repertoire"]
    assert len(reads) == 6 * len(result.windows)
    for window, read in zip(result.windows, reads[::6], strict=True):
        before = {n for kind, n in log[:read] if kind == "start"}
        assert max(before) == window.game, f"window {window.game} read after game {max(before)}"
        assert before == set(range(1, window.game + 1))


class _Partial(Everyone):
    """A roster in which one agent is away the whole run, and which keeps the draws."""

    def __init__(self, agents: dict[str, Any], worlds: list[str], away: str) -> None:
        super().__init__({k: v for k, v in agents.items() if k != away}, worlds)
        self.draws: list[Draw] = []

    def game_decided(self, record: GameRecord, draw: Draw) -> None:
        self.draws.append(draw)


def test_only_live_agents_are_drawn() -> None:
    config = _config(agents=4, games=60)
    agents, worlds = _population(config)
    roster = _Partial({a.agent_id: a for a in agents}, list(worlds), away="agent-2")
    result = _play(config, agents, worlds, roster=roster)
    assert all("agent-2" not in (r.initiator, r.imitator) for r in result.games)
    assert {d.population for d in roster.draws} == {3}
    assert result.final_sizes[2] == 0  # it is counted in the measures, with what it holds


def test_a_stop_ends_the_run_and_leaves_no_lease_and_no_game_staged() -> None:
    config = _config(games=400, window=100)
    agents, worlds = _population(config, worlds=2)
    stop = threading.Event()

    def on_game(record: GameRecord) -> None:
        if record.game.game == 30:
            stop.set()

    with pytest.raises(KeyboardInterrupt):
        _play(config, agents, worlds, stop=stop, on_game=on_game)
    assert all(not agent.busy for agent in agents)
    assert all(world.leases.in_force() == [] for world in worlds.values())


@pytest.mark.slow
def test_a_scheduler_keeping_no_records_holds_nothing_per_game_yet_knows_every_game_decided() -> (
    None
):
    config = _config(agents=4, games=250, window=100)
    kept = _play(config, *_population(config))
    agents, worlds = _population(config)
    seen: list[GameRecord] = []
    scheduler = RunScheduler(
        plan=config.plan,
        run=0,
        run_seed=_seed(config.seed),
        agents={a.agent_id: a for a in agents},
        worlds=worlds,
        on_game=seen.append,
        keep_records=False,
    )
    result = scheduler.play()
    assert result.games == [] and result.windows == []
    assert result.recorded == config.games == len(kept.games)
    assert seen == kept.games  # the same games, only not kept
    # what settling an agent asks, answered with no set of the decided games left behind
    assert scheduler.recorder.waiting == {}
    assert all(scheduler.decided(GameId(0, n)) for n in range(1, config.games + 1))
    assert not scheduler.decided(GameId(0, config.games + 1))
    assert not scheduler.decided(GameId(1, 1))


class SlowToMeasure(Agent):
    """An agent whose repertoire takes ``pause`` seconds to read: the window's measures hold
    the next game back that long, after its lease was granted ahead."""

    pause = 0.0

    def repertoire_actions(self) -> Any:
        time.sleep(self.pause)
        return super().repertoire_actions()


@pytest.mark.slow
def test_a_lease_granted_ahead_and_held_back_by_the_measures_is_granted_anew_not_lost() -> None:
    config = _config(agents=3, games=60, window=20)
    agents, worlds = _population(config, kind=SlowToMeasure)
    # a lease lasts 4 x 0.05 s; the measures after games 20 and 40 take 3 x 0.15 s
    SlowToMeasure.pause = 0.15
    try:
        result = _play(config, agents, worlds, timeout=0.05)
    finally:
        SlowToMeasure.pause = 0.0
    assert result.voided == 0  # the old leases would have expired in the games after a window
    assert [r.game.game for r in result.games] == list(range(1, 61))
    assert [(r.initiator, r.imitator) for r in result.games] == _draws(3, 60, set())
    assert worlds["world-0"].leases.in_force() == []
