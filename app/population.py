"""An in-process population: agents and a world as plain objects, for ``imitation simulate``."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from imitation_games.agents.agent import Agent
from imitation_games.app.config import ExperimentConfig
from imitation_games.arbiter.game import GameRecord
from imitation_games.arbiter.run import RunResult, play_local_run
from imitation_games.world.world import Backend, World


def make_backend(
    config: ExperimentConfig, *, world_id: str = "world-0", uncalibrated: bool = False
) -> Backend:
    """The world backend the configuration names, with the configuration's noise (in the
    pybullet world, added on top of what its vision measures) and its calibration file if one
    is given. ``uncalibrated``: in the pybullet and the hardware world neither a file nor a
    fit at start (``imitation calibrate`` fits its own), an identity head-to-arm transform
    until then (the kinematic world's calibration is its head's true pose: left as it is)."""
    # Imported only when used: the calibration files bring OpenCV, which the kinematic world
    # without a calibration file never needs (about 0.3 s of CPU at every start-up).
    calibration = None
    if uncalibrated and config.world != "kinematic":
        from imitation_games.world.vision.calibration_file import IDENTITY, CalibrationData

        calibration = CalibrationData(head_to_arm=IDENTITY)
    elif config.calibration:
        from imitation_games.world.vision.calibration_file import load_calibration

        calibration = load_calibration(config.calibration)
    head = calibration.head_to_arm if calibration is not None else None
    if config.world == "hardware":
        from imitation_games.world.hardware.config import load_hardware_config
        from imitation_games.world.hardware.world import open_hardware

        return open_hardware(
            load_hardware_config(config.hardware_config),
            world_id=world_id,
            calibration=calibration,
        )
    if config.world == "kinematic":
        from imitation_games.world.sim.kinematic import KinematicBackend

        return KinematicBackend(world_id=world_id, noise=config.noise, calibration=head)
    from imitation_games.world.sim.pybullet_world import PybulletBackend

    return PybulletBackend(
        world_id=world_id,
        resolution=(config.camera_width, config.camera_height),
        noise=config.noise,
        calibration=head,
        calibration_rms=calibration.head_to_arm_rms if calibration is not None else None,
        stereo=calibration.stereo if calibration is not None else None,
    )


def expected_world_settings(config: ExperimentConfig) -> dict[str, object]:
    """What every world of ``config`` must report running with (its backend, noise and
    seed), as :func:`arbiter.conformance.reported_world_settings` reads them from a world's info.

    The hardware world's noise is its devices', not the config's noise options (it reports
    none): only its backend and seed are checked."""
    if config.world == "hardware":
        return {"backend": config.world, "seed": config.seed}
    return {"backend": config.world, "seed": config.seed, **config.noise.settings()}


def expected_agent_settings(config: ExperimentConfig) -> dict[str, object]:
    """The game parameters every agent of ``config`` must report running with."""
    return dataclasses.asdict(config.game)


def agent_ids(count: int) -> list[str]:
    """The names of a population of ``count`` agents; zero-padded so they sort numerically."""
    width = len(str(count - 1))
    return [f"agent-{i:0{width}d}" for i in range(count)]


@dataclass
class LocalPopulation:
    """``config.agents`` agents sharing one world, all in this process."""

    world: World
    agents: list[Agent]

    @classmethod
    def build(cls, config: ExperimentConfig) -> LocalPopulation:
        """Make the world and the agents of ``config``."""
        # The world draws its noise from the experiment's seed, as a world process does.
        world = World(make_backend(config), seed=config.seed)
        agents = [
            Agent(name, params=config.game, worlds=lambda _world_id: world)
            for name in agent_ids(config.agents)
        ]
        return cls(world, agents)

    def play(
        self,
        config: ExperimentConfig,
        *,
        run: int,
        run_seed: int,
        on_game: Callable[[GameRecord], None] | None = None,
    ) -> RunResult:
        """Play run ``run`` of ``config``'s plan with these agents on this world (whatever
        backend the world has now: a benchmark may have wrapped it)."""
        return play_local_run(
            plan=config.plan,
            run=run,
            run_seed=run_seed,
            agents=self.agents,
            world=self.world,
            world_id=self.world.info().world_id,
            on_game=on_game,
        )
