"""Trajectory actions (issue 19, part 3; docs/paper-notes.md, "Trajectory actions"): an action
is a start and K targets; K = 1 is the paper's action exactly.

The kinematic world, Sinv, the random action, the shift and the configuration here; the
pybullet and hardware worlds in tests/test_trajectories_worlds.py; ``up`` == ``simulate`` in
tests/test_extensions.py.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from imitation_games.agents.memory import CategoryMemory
from imitation_games.agents.params import GameParams
from imitation_games.agents.persistence import MemoryFileError, load_memory, save_memory
from imitation_games.agents.rules import initiator_feedback, shift_closer
from imitation_games.agents.via_points import corner_indices
from imitation_games.app.config import ConfigError, resolve
from imitation_games.core.types import InvalidAction, UnreachableAction, check_action
from imitation_games.world.sim.arm import inverse_kinematics
from imitation_games.world.sim.kinematic import KinematicBackend
from imitation_games.world.sim.noise import NoiseModel
from imitation_games.world.sim.trajectory import joint_path, via_path
from imitation_games.world.world import World
from tests.helpers import game_body
from tests.processes import run_command

#: a start and three targets with sharp corners between them, inside the workspace
TRAJECTORY = np.array(
    [[0.12, -0.10, 0.15], [0.23, -0.08, 0.26], [0.13, 0.09, 0.25], [0.22, 0.10, 0.14]]
)
CLEAN = NoiseModel(jitter=0.0, offset=0.0, drop_probability=0.0)


@pytest.fixture
def clean() -> KinematicBackend:
    return KinematicBackend(noise=CLEAN)


def test_one_leg_is_the_papers_joint_path() -> None:
    q = inverse_kinematics(TRAJECTORY[:2])
    np.testing.assert_array_equal(via_path(q), joint_path(q[0], q[1]))


def test_the_kinematic_world_passes_through_every_target_in_order(
    clean: KinematicBackend,
) -> None:
    path = clean.path(TRAJECTORY, space="cartesian")
    q = inverse_kinematics(TRAJECTORY)
    legs = [len(joint_path(q[k], q[k + 1])) for k in range(3)]
    # one frame per target, shared by the two legs it joins
    assert len(path) == sum(legs) - (len(legs) - 1)
    at_targets = np.cumsum([0, *(n - 1 for n in legs)])
    np.testing.assert_allclose(path[at_targets], TRAJECTORY, atol=1e-9)
    # the observation is the whole trajectory, in the head's frame
    observed = clean.observe(TRAJECTORY, space="cartesian", rng=np.random.default_rng(0))
    np.testing.assert_allclose(clean.info.calibration.to_arm(observed), path, atol=1e-9)
    # motor-space trajectories are executed the same way
    motors = inverse_kinematics(TRAJECTORY)
    np.testing.assert_allclose(clean.path(motors, space="motor"), path, atol=1e-9)


def test_a_target_out_of_reach_is_named_and_nothing_is_observed(
    clean: KinematicBackend,
) -> None:
    bad = TRAJECTORY.copy()
    bad[2, 2] = 0.5
    with pytest.raises(UnreachableAction, match="target 2 point"):
        clean.observe(bad, space="cartesian", rng=np.random.default_rng(0))
    with pytest.raises(InvalidAction, match=r"\(K \+ 1, 3\) with 1 <= K <= 8"):
        check_action(np.zeros((10, 3)), "cartesian")


def test_a_random_action_has_k_targets_and_one_target_draws_as_the_paper() -> None:
    info = KinematicBackend().info
    one = info.sample_action(np.random.default_rng(4), "cartesian")
    before = np.random.default_rng(4).uniform(info.workspace.low, info.workspace.high, (2, 3))
    np.testing.assert_array_equal(one, before)
    many = info.sample_action(np.random.default_rng(4), "motor", targets=4)
    assert many.shape == (5, 6)
    limits = np.asarray(info.joint_limits)
    assert np.all((many >= limits[:, 0]) & (many <= limits[:, 1]))


def test_sinv_finds_the_targets_of_a_clean_trajectory(clean: KinematicBackend) -> None:
    body = game_body(World(clean))
    body.targets = 3
    observed = body.perform(TRAJECTORY)
    np.testing.assert_allclose(body.action_of(observed), TRAJECTORY, atol=1e-9)
    body.targets = 1  # the paper's Sinv: first and last point only
    np.testing.assert_allclose(body.action_of(observed), TRAJECTORY[[0, -1]], atol=1e-9)


def test_corners_of_a_short_path_repeat_its_end() -> None:
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert corner_indices(points, 3) == [0, 1, 1, 1]
    bent = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [2, 2, 0]], dtype=float)
    assert corner_indices(bent, 2) == [0, 2, 4]


def test_the_shift_moves_every_target_towards_its_counterpart(clean: KinematicBackend) -> None:
    body = game_body(World(clean))
    body.targets = 3
    memory = CategoryMemory()
    category = memory.add(TRAJECTORY, body.perform(TRAJECTORY))
    other = TRAJECTORY + np.array([0.01, 0.01, -0.01])
    params = GameParams(via_points=3, shift_factor=0.5)
    shift_closer(memory, category, body, body.perform(other), params=params)
    shifted = memory.get(category.id).action
    # each target halfway to the same target of the other action, in order
    np.testing.assert_allclose(shifted, TRAJECTORY + 0.5 * (other - TRAJECTORY), atol=1e-9)
    # fig. 11's shift of the initiator-learns game moves the targets consistently too
    recognised = memory.add(other, body.perform(other))
    initiator_feedback(
        memory, memory.get(category.id), recognised, body, success=True, params=params
    )
    moved = memory.get(category.id).action
    np.testing.assert_allclose(
        moved, body.info.clip_action(shifted + 0.5 * (shifted - other), "cartesian"), atol=1e-12
    )


@pytest.mark.parametrize("value", [0, 9, -1, 1.5, True, "3"])
def test_bad_target_counts_get_one_line_errors(value: object) -> None:
    with pytest.raises(ConfigError, match=r"game\.via_points must be a whole number") as info:
        resolve(overrides={"game": {"via_points": value}})
    assert "\n" not in str(info.value)


def test_the_preset_names_the_extension_and_the_papers_do_not() -> None:
    preset = resolve(preset="trajectories")
    assert (preset.agents, preset.game.via_points) == (2, 3)
    assert preset.plan.targets == 3
    assert preset.game.extensions() == ["trajectories of 3 targets"]
    for paper in ("fig6", "fig8", "fig12"):
        config = resolve(preset=paper)
        assert config.game.via_points == 1 and config.plan.targets == 1
        assert config.game.extensions() == []


def test_a_memory_file_of_trajectories_loads_for_its_experiment_only(
    tmp_path: Path, clean: KinematicBackend
) -> None:
    memory = CategoryMemory()
    memory.add(
        TRAJECTORY, clean.observe(TRAJECTORY, space="cartesian", rng=np.random.default_rng(0))
    )
    path = tmp_path / "agent-0.msgpack"
    save_memory(path, agent_id="agent-0", run=0, memory=memory)
    loaded = load_memory(path, agent_id="agent-0", action_shape=(4, 3))
    np.testing.assert_array_equal(next(iter(loaded.memory)).action, TRAJECTORY)
    with pytest.raises(
        MemoryFileError, match=r"shape \(4, 3\), but this experiment's have \(2, 3\)"
    ):
        load_memory(path, agent_id="agent-0", action_shape=(2, 3))


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_up_writes_the_games_and_windows_simulate_writes_for_the_preset(tmp_path: Path) -> None:
    # the check from outside, on the command line, cut to one run and a short baseline
    short = ["--preset", "trajectories", "--games", "200", "--runs", "1", "--baseline-games", "50"]
    for command in ("simulate", "up"):
        done = run_command(command, *short, "--out", str(tmp_path / command), cwd=None, timeout=540)
        assert done.returncode == 0, done.stderr[-3000:]
    for table in ("games.csv", "metrics.csv"):
        simulated = (tmp_path / "simulate" / table).read_bytes()
        assert (tmp_path / "up" / table).read_bytes() == simulated, table
    config = tomllib.loads((tmp_path / "up" / "config.toml").read_text())
    assert config["game"]["via_points"] == 3


def test_a_folder_of_trajectories_reads_with_every_target(tmp_path: Path) -> None:
    from imitation_games.app import api
    from imitation_games.app.simulate import simulate

    config = resolve(
        preset="trajectories",
        overrides={"games": 60, "runs": 1, "baseline_games": 10, "workers": 1},
    )
    simulate(config, tmp_path / "run", figures=False)
    table = api.load(tmp_path / "run").categories()
    assert len(table) > 0
    for name in ("start_0", "target1_2", "target2_0", "end_2"):
        assert name in table.columns
    assert "target3_0" not in table.columns


def test_an_agent_playing_another_k_is_refused_before_the_first_game() -> None:
    import dataclasses

    from imitation_games.app.population import expected_agent_settings
    from imitation_games.arbiter.conformance import SettingsDiffer, compare_settings

    expected = expected_agent_settings(resolve(preset="trajectories"))
    with pytest.raises(
        SettingsDiffer, match=r"via_points = 1, but config\.toml records via_points = 3"
    ):
        compare_settings("agent agent-0", expected, dataclasses.asdict(GameParams()))
