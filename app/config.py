"""An experiment's configuration: defaults, presets, a TOML file and command-line options.

Precedence, lowest first: the defaults, the preset, the TOML file, the explicit options.
Everything is validated before any work starts.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from imitation_games.agents.params import GameParams
from imitation_games.arbiter.measures import VarianceSampling
from imitation_games.arbiter.output import package_version, write_atomically
from imitation_games.arbiter.plan import RunPlan
from imitation_games.core.types import ACTION_SPACES, ActionSpace
from imitation_games.protocol.keys import check_name
from imitation_games.protocol.messages import VARIANTS, Variant
from imitation_games.world.sim.noise import NoiseModel

WORLD_BACKENDS = ("kinematic", "pybullet", "hardware")


class ConfigError(ValueError):
    """A configuration that cannot be run; the message says which value and why."""


def check_names(names: Sequence[str], flag: str, *, unique: str | None = None) -> None:
    """Each of ``names`` (given with ``flag``) a valid key chunk; with ``unique`` (what they
    name), none given twice. ConfigError otherwise."""
    for name in names:
        try:
            check_name(name, flag)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    if unique is not None and len(set(names)) != len(names):
        raise ConfigError(f"{flag} names {unique} twice: {list(names)}")


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """One experiment: its population, its length, its game and its world."""

    agents: int = 2
    games: int = 10_000
    runs: int = 1
    variant: Variant = "imitator-learns"
    action_space: ActionSpace = "cartesian"
    seed: int = 0
    #: games per measurement window (the paper's 100)
    window: int = 100
    #: games played with random repertoires to estimate the random baseline, per run
    baseline_games: int = 1_000
    #: populations of at most this many agents get the exact category variance; larger ones
    #: an estimate from ``cv_pairs`` sampled pairs (docs/paper-notes.md)
    cv_exact_up_to: int = 32
    #: agent pairs sampled per window for the estimated category variance
    cv_pairs: int = 500
    world: str = "kinematic"
    #: each camera's width and height in pixels (the pybullet world; 320 x 240 measured best)
    camera_width: int = 320
    camera_height: int = 240
    #: the hardware world's TOML file (servo bus, cameras, safety; world/hardware/config.py)
    hardware_config: str = ""
    #: a calibration file (``imitation calibrate --out``) the world loads and reports
    calibration: str = ""
    #: worker processes for runs in parallel; 0 means one per core, at most one per run
    workers: int = 0
    game: GameParams = field(default_factory=GameParams)
    noise: NoiseModel = field(default_factory=NoiseModel)

    @property
    def plan(self) -> RunPlan:
        """What the arbiter needs of this configuration to schedule and measure the runs."""
        return RunPlan(
            agents=self.agents,
            games=self.games,
            runs=self.runs,
            variant=self.variant,
            action_space=self.action_space,
            seed=self.seed,
            window=self.window,
            baseline_games=self.baseline_games,
            variance=VarianceSampling(exact_up_to=self.cv_exact_up_to, pairs=self.cv_pairs),
            targets=self.game.via_points,
        )

    def __post_init__(self) -> None:
        for name, least in (
            ("agents", 2),
            ("games", 1),
            ("runs", 1),
            ("window", 1),
            ("baseline_games", 0),
            ("cv_exact_up_to", 2),
            ("cv_pairs", 2),
            ("seed", 0),
            ("workers", 0),
            ("camera_width", 16),
            ("camera_height", 12),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{name} must be a whole number, got {value!r}")
            if value < least:
                hint = " (a game needs two distinct agents)" if name == "agents" else ""
                raise ConfigError(f"{name} must be at least {least}, got {value}{hint}")
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown variant {self.variant!r}; expected one of {VARIANTS}")
        if self.action_space not in ACTION_SPACES:
            raise ConfigError(
                f"unknown action space {self.action_space!r}; expected one of {ACTION_SPACES}"
            )
        if self.game.population_rules and self.variant != "initiator-learns":
            raise ConfigError(
                "game.imitator_tally, imitator_search and initiator_search modify the "
                "initiator-learns game only (--variant initiator-learns)"
            )
        if self.world not in WORLD_BACKENDS:
            raise ConfigError(f"unknown world {self.world!r}; expected one of {WORLD_BACKENDS}")
        if self.world == "hardware" and not self.hardware_config:
            raise ConfigError("the hardware world needs hardware_config (--hardware-config FILE)")


def check_files(config: ExperimentConfig) -> None:
    """The files ``config`` names (hardware config, calibration) exist and parse: what a run
    needs of them, and reading its folder afterwards does not."""
    if not (config.hardware_config or config.calibration):
        return  # the loaders bring OpenCV (15 MiB resident): not for every agent process
    from imitation_games.world.hardware.config import HardwareConfigError, load_hardware_config
    from imitation_games.world.vision.calibration_file import CalibrationFileError, load_calibration

    try:
        if config.hardware_config:
            load_hardware_config(config.hardware_config)
        if config.calibration:
            load_calibration(config.calibration)
    except (HardwareConfigError, CalibrationFileError) as exc:
        raise ConfigError(str(exc)) from None


#: the merging preset's distance per frame (metres), chosen by the sweep in docs/results.md
MERGE_DISTANCE = 0.08

#: the initiator-population preset's modification (docs/results.md, "Beyond the paper")
INITIATOR_POPULATION_GAME: dict[str, Any] = {"initiator_search": 0.3}

#: the trajectories preset's targets per action (K, the issue's)
TRAJECTORY_TARGETS = 3

PRESETS: dict[str, dict[str, Any]] = {
    "fig6": {"agents": 2, "games": 10_000, "runs": 10},
    "fig8": {"agents": 5, "games": 10_000, "runs": 10},
    "fig12": {
        "agents": 2,
        "games": 100_000,
        "runs": 1,
        "variant": "initiator-learns",
        "action_space": "motor",
    },
    # Extensions beyond the paper (docs/results.md, "Beyond the paper"): each is a paper
    # preset's set-up with the extension's options named, so config.toml says what ran.
    "merging": {
        "agents": 2,
        "games": 10_000,
        "runs": 10,
        "game": {"merge_distance": MERGE_DISTANCE},
    },
    # fig12's game at 5 agents with the modification that did best in the sweep of
    # docs/results.md (none reached the bar: see there); 20,000 games, since the
    # repertoire has collapsed, or not, within the first 2,000
    "initiator-population": {
        "agents": 5,
        "games": 20_000,
        "runs": 5,
        "variant": "initiator-learns",
        "action_space": "motor",
        "game": INITIATOR_POPULATION_GAME,
    },
    # fig6's set-up with trajectory actions of three targets (section 7, question 2)
    "trajectories": {
        "agents": 2,
        "games": 10_000,
        "runs": 10,
        "game": {"via_points": TRAJECTORY_TARGETS},
    },
}

_SECTIONS: dict[str, type] = {"game": GameParams, "noise": NoiseModel}
#: options naming files: recorded as absolute paths (relative ones are taken from the working
#: directory of the command that was given them)
PATH_OPTIONS = ("hardware_config", "calibration")


def _check_keys(values: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown {where} option(s) {', '.join(unknown)}; known: {', '.join(sorted(allowed))}"
        )


def _merge(base: dict[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in update.items():
        if key in _SECTIONS and isinstance(value, Mapping):
            merged[key] = {**merged.get(key, {}), **value}
        else:
            merged[key] = value
    return merged


def load_toml(path: Path) -> dict[str, Any]:
    """The options of a TOML config file; ConfigError if it cannot be read."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a folder, not a file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None


def load_saved(out: Path, *, files: bool = True) -> ExperimentConfig:
    """The configuration a run folder's config.toml records (what a resume continues); with
    ``files`` False the files it names need not be there (to read the folder: an emulator's
    hardware config is gone once it stopped)."""
    saved = load_toml(out / "config.toml")
    saved.pop("package_version", None)
    return resolve(file_values=saved, files=files)


def resolve(
    *,
    preset: str | None = None,
    file_values: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    files: bool = True,
) -> ExperimentConfig:
    """Build a validated configuration from a preset, file values and explicit overrides.

    ``file_values`` and ``overrides`` use the TOML layout: experiment options at the top,
    ``game`` and ``noise`` as tables.
    """
    values: dict[str, Any] = {}
    if preset is not None:
        if preset not in PRESETS:
            raise ConfigError(f"unknown preset {preset!r}; expected one of {', '.join(PRESETS)}")
        values = _merge(values, PRESETS[preset])
    # a run folder's config.toml records the version that wrote it: a record, not an option,
    # so that the file runs again as it is ('imitation simulate --config config.toml')
    file_layer = {k: v for k, v in (file_values or {}).items() if k != "package_version"}
    for layer in (file_layer, overrides or {}):
        values = _merge(values, layer)
    for key in PATH_OPTIONS:
        if isinstance(values.get(key), str) and values[key]:
            # absolute, so that config.toml replays from any working directory
            values[key] = str(Path(values[key]).expanduser().resolve())
    top = {f.name for f in fields(ExperimentConfig)}
    _check_keys(values, top, "experiment")
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key in _SECTIONS:
            if not isinstance(value, Mapping):
                raise ConfigError(f"[{key}] must be a table of options")
            section = _SECTIONS[key]
            _check_keys(value, {f.name for f in fields(section)}, f"[{key}]")
            for name, item in value.items():
                if isinstance(item, float) and math.isnan(item):
                    raise ConfigError(f"{key}.{name} is NaN")
            try:
                kwargs[key] = section(**value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"[{key}]: {exc}") from None
        else:
            kwargs[key] = value
    config = ExperimentConfig(**kwargs)
    if files:
        check_files(config)
    return config


def as_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The configuration as plain TOML-ready values (``game`` and ``noise`` as tables)."""
    return dataclasses.asdict(config)


def to_toml(values: Mapping[str, Any]) -> str:
    """``values`` (flat values and tables, as :func:`as_dict` gives them) as TOML text."""
    return tomli_w.dumps(dict(values))


def write_config(
    out: Path, config: ExperimentConfig, *, extra: dict[str, Any] | None = None
) -> None:
    """config.toml: the fully resolved configuration, the seed and the package version."""
    values: dict[str, Any] = {"package_version": package_version(), **(extra or {})}
    values.update(as_dict(config))
    write_atomically(out / "config.toml", to_toml(values))
