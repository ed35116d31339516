"""Merging of close categories (the de Boer extension), on hand-built memories and in games."""

import itertools

import numpy as np
import pytest

from imitation_games.agents.dtw import dtw
from imitation_games.agents.memory import CategoryMemory
from imitation_games.agents.merging import changed_categories, frame_distance, merge_close
from imitation_games.agents.params import GameParams
from imitation_games.agents.rules import imitator_feedback
from imitation_games.app.config import ConfigError, ExperimentConfig, resolve
from imitation_games.app.population import LocalPopulation
from imitation_games.arbiter.run import RunResult
from imitation_games.core.seeding import run_seeds
from tests.helpers import agents_on, centre_action, game_body, quiet_world


def _line(x: float) -> np.ndarray:
    """A straight 5-frame observation along y at height x (DTW of two: 5 |x1 - x2|, so
    |x1 - x2| per frame)."""
    return np.stack([[x, y, 0.0] for y in np.linspace(0.0, 0.04, 5)])


def _memory(entries: list[tuple[float, int, int]]) -> CategoryMemory:
    """Categories at ``x`` with (usage, successes); the action records x for checking."""
    memory = CategoryMemory()
    for x, usage, successes in entries:
        category = memory.add(np.full((2, 3), x), _line(x))
        memory.tally(category, uses=usage, successes=successes)
    return memory


def _state(memory: CategoryMemory) -> list[tuple[int, float, int, int]]:
    return [(c.id, float(c.action[0, 0]), c.usage, c.successes) for c in memory]


def test_close_categories_merge_into_the_more_successful_with_the_counts_summed() -> None:
    memory = _memory([(0.00, 10, 9), (0.10, 4, 1), (0.101, 6, 3)])
    assert dtw(_line(0.10), _line(0.101)) == pytest.approx(0.005)
    assert frame_distance(_line(0.10), _line(0.101)) == pytest.approx(0.001)
    merges = merge_close(memory, [2], distance=0.01)
    # category 2 (ratio 0.5) beats category 1 (0.25); it keeps its action, takes the counts
    assert _state(memory) == [(0, 0.0, 10, 9), (2, 0.101, 10, 4)]
    assert [(m.kept.id, m.dropped.id) for m in merges] == [(2, 1)]
    assert merges[0].distance == pytest.approx(0.001)


def test_a_tie_keeps_the_older_category_and_a_far_one_is_left_alone() -> None:
    memory = _memory([(0.10, 2, 1), (0.00, 3, 3), (0.1005, 4, 2)])
    merge_close(memory, [2], distance=0.01)
    assert _state(memory) == [(0, 0.10, 6, 3), (1, 0.0, 3, 3)]


def test_a_kept_category_absorbs_every_neighbour_within_the_distance_nearest_first() -> None:
    memory = _memory([(0.100, 1, 0), (0.103, 1, 0), (0.2, 5, 5), (0.101, 5, 5)])
    merges = merge_close(memory, [3], distance=0.02)
    assert [m.dropped.id for m in merges] == [0, 1]  # at 0.001, then at 0.002
    assert _state(memory) == [(2, 0.2, 5, 5), (3, 0.101, 7, 5)]


def test_distance_zero_merges_nothing() -> None:
    memory = _memory([(0.1, 1, 1), (0.1, 1, 1)])
    assert merge_close(memory, [0, 1], distance=0.0) == []
    assert len(memory) == 2


def test_changed_categories_are_the_added_and_the_reobserved_not_the_counted() -> None:
    before = _memory([(0.0, 1, 1), (0.1, 1, 1), (0.2, 1, 1)])
    after = before.copy()
    after.tally(next(iter(after)), uses=1)  # counts only
    shifted = after.get(1)
    after.shift_closer(shifted, shifted.action, _line(0.11))
    added = after.add(np.zeros((2, 3)), _line(0.5))
    assert changed_categories(after, before) == [1, added.id]


def test_an_imitators_copy_of_an_observation_close_to_its_category_is_merged_back() -> None:
    """imitator-learns: a failure of a good category adds findaction(O1); with merging on, a
    copy within the distance is absorbed by the category it was confused with."""
    world = quiet_world()
    body = game_body(world)
    params = GameParams(merge_distance=0.02, add_probability=0.0)
    (agent,) = agents_on(world, ["agent-a"], params)
    a = centre_action(world)
    near = centre_action(world, 0.004)
    category = agent.memory.add(a, body.perform(a))
    agent.memory.tally(category, uses=4, successes=4)
    assert frame_distance(body.perform(a), body.perform(near)) < 0.02
    # the rules' copy and the merge, as Agent.conclude applies them
    staged = agent.memory.copy()
    imitator_feedback(staged, category, body, body.perform(near), success=False, params=params)
    assert len(staged) == 2
    merges = merge_close(staged, changed_categories(staged, agent.memory), distance=0.02)
    assert len(merges) == 1 and len(staged) == 1
    (kept,) = staged
    assert kept.id == category.id and (kept.usage, kept.successes) == (5, 4)
    np.testing.assert_array_equal(kept.action, a)


def _play(config: ExperimentConfig) -> tuple[RunResult, LocalPopulation]:
    population = LocalPopulation.build(config)
    return population.play(config, run=0, run_seed=run_seeds(config.seed, 1)[0]), population


@pytest.mark.slow
def test_games_with_merging_keep_every_pair_of_categories_apart() -> None:
    base = {"agents": 2, "games": 600, "seed": 2, "baseline_games": 0, "workers": 1}
    plain, _ = _play(resolve(overrides=base))
    merged, population = _play(resolve(overrides={**base, "game": {"merge_distance": 0.05}}))
    assert [r.success for r in merged.games] != [r.success for r in plain.games]
    assert max(merged.final_sizes) < max(plain.final_sizes)
    for agent in population.agents:
        observations = [c.observation for c in agent.memory]
        assert len(observations) >= 2
        for i, j in itertools.combinations(range(len(observations)), 2):
            assert frame_distance(observations[i], observations[j]) >= 0.05


@pytest.mark.parametrize("value", [-0.1, float("inf"), "near", True])
def test_bad_merge_distances_are_refused_in_one_line(value: object) -> None:
    with pytest.raises(ConfigError, match=r"game\.merge_distance must be a number >= 0") as info:
        resolve(overrides={"game": {"merge_distance": value}})
    assert "\n" not in str(info.value)


def test_the_merging_preset_is_fig6_with_merging_named() -> None:
    merging, fig6 = resolve(preset="merging"), resolve(preset="fig6")
    assert (merging.agents, merging.games, merging.runs) == (fig6.agents, fig6.games, fig6.runs)
    assert merging.game.merge_distance > 0.0 and fig6.game.merge_distance == 0.0
    assert merging.game.extensions() == [f"merging at {merging.game.merge_distance:g} m"]
    assert fig6.game.extensions() == []
