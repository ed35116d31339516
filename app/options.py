"""Command-line option groups shared by the commands: the experiment, its world, its rules and
the Zenoh connection. Every help text names the default that applies when the option is
absent (experiment options default to "not given" so a preset or a TOML file can set them)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from imitation_games.agents.params import INITIATOR_SHIFTS, GameParams
from imitation_games.app.config import (
    PRESETS,
    WORLD_BACKENDS,
    ConfigError,
    ExperimentConfig,
    load_toml,
    resolve,
)
from imitation_games.app.hardware_options import add_hardware_options
from imitation_games.core.types import ACTION_SPACES
from imitation_games.protocol.keys import DEFAULT_PREFIX, check_name
from imitation_games.protocol.messages import VARIANTS
from imitation_games.protocol.timeouts import STEP_TIMEOUT
from imitation_games.transport.connection import (
    DEFAULT_ENDPOINT,
    DEFAULT_LEASE_MS,
    MODES,
    Connection,
)
from imitation_games.transport.lifecycle import LAST_WORDS_VARIABLE
from imitation_games.world.sim.noise import NoiseModel


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (what is wrong, and where help is),
    exit code 2, like every other refusal of bad local input."""

    def error(self, message: str) -> NoReturn:
        """Refuse the command line in one line (left as the process's last words too, for an
        ``up`` that started it)."""
        line = f"{self.prog}: error: {message} (see {self.prog} --help)\n"
        words = os.environ.get(LAST_WORDS_VARIABLE)
        if words:
            with contextlib.suppress(OSError):
                Path(words).write_text(line, encoding="utf-8")
        self.exit(2, line)


def seconds(text: str) -> float:
    """An option's value as a positive, finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def seconds_or_zero(text: str) -> float:
    """A finite number of seconds, zero allowed."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(
            f"must be zero or a positive number of seconds, got {text}"
        )
    return value


def at_least(least: int) -> Callable[[str], int]:
    """A whole-number option of at least ``least``."""

    def whole(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < least:
            raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
        return value

    return whole


_ENDPOINT = re.compile(
    r"^(?:(?P<ip>tcp|udp|tls|quic|ws)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.\-]+):(?P<port>\d{1,5})"
    r"|unixsock-stream/.+)(?:#.*)?$"
)


def endpoint(text: str) -> str:
    """A Zenoh endpoint, checked here so a typo gets our own message, not Zenoh's."""
    match = _ENDPOINT.match(text)
    if match is None or (match.group("port") is not None and int(match.group("port")) > 65535):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a Zenoh endpoint: expected PROTOCOL/HOST:PORT with PROTOCOL tcp, "
            "udp, tls, quic or ws (e.g. tcp/127.0.0.1:7447), or unixsock-stream/PATH"
        )
    return text


def key_prefix(text: str) -> str:
    """A key prefix: chunks of letters, digits, '_', '.' or '-' separated by '/', so that it
    cannot widen a key expression (no '*', '$', '?', '#' or empty chunk)."""
    for chunk in text.split("/"):
        try:
            check_name(chunk, "a chunk of the prefix")
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None
    return text


@dataclass(frozen=True)
class ExperimentOption:
    """One experiment option, declared once: where it lives in the configuration (a top-level
    key, or a key of the ``game`` or ``noise`` table, named as the option), which group of the
    command line shows it, and how it is parsed; its default is the configuration's own."""

    name: str
    #: None for the top level of the configuration, else its table ("game", "noise")
    table: str | None
    #: the argument group (:data:`_GROUPS`), or None where a command adds the option itself
    group: str | None
    help: str = ""
    type: Callable[[str], Any] = str
    metavar: str | None = None
    choices: tuple[str, ...] | None = None
    #: other spellings of the flag
    aliases: tuple[str, ...] = ()

    @property
    def flag(self) -> str:
        """The command-line flag: the name with dashes."""
        return "--" + self.name.replace("_", "-")

    @property
    def default(self) -> Any:
        """The value the configuration takes when no preset, file or option sets it."""
        holder = {"game": GameParams(), "noise": NoiseModel()}.get(self.table or "")
        return getattr(holder if holder is not None else ExperimentConfig(), self.name)


_option = ExperimentOption
#: every experiment option, in the order each group shows them; a new key is one line here
EXPERIMENT_SPEC: tuple[ExperimentOption, ...] = (
    _option("agents", None, "experiment", "population size", int, "N"),
    _option("games", None, "experiment", "games per run", int, "G"),
    _option("runs", None, "experiment", "independent runs", int, "R"),
    _option("variant", None, "experiment", "who learns: the imitator (paper, section 3) or the "
            "initiator (section 6)", choices=VARIANTS),
    _option("action_space", None, "experiment", "actions as gripper points (cartesian) or motor "
            "targets (motor)", choices=ACTION_SPACES),
    _option("seed", None, "experiment", "experiment seed", int, "S"),
    _option("window", None, "experiment", "games per measurement window", int, "W"),
    _option("baseline_games", None, "experiment", "games with random repertoires for the baseline, "
            "per run", int, "B"),
    _option("cv_exact_up_to", None, "experiment", "populations of at most N agents get the exact "
            "category variance, larger ones an estimate from --cv-pairs sampled pairs with its "
            "standard error (a large N keeps it exact)", int, "N"),
    _option("cv_pairs", None, "experiment", "agent pairs sampled per window for the estimated "
            "category variance", int, "M"),
    _option("world", None, "world", "world backend", choices=WORLD_BACKENDS,
            aliases=("--backend",)),
    _option("jitter", "noise", "noise", "per-frame sd", float, "M"),
    _option("offset", "noise", "noise", "per-execution offset sd", float, "M"),
    _option("drop_probability", "noise", "noise", "probability a frame is lost", float, "P"),
    _option("camera_width", None, "camera", "image width", int, "PX"),
    _option("camera_height", None, "camera", "image height", int, "PX"),
    _option("shift_factor", "game", "rules", "the shift factor s", float, "S"),
    _option("initiator_shift", "game", "rules", "reading of fig. 11 in the initiator-learns game",
      choices=INITIATOR_SHIFTS),
    _option("add_probability", "game", "rules", "probability of adding a random category after a "
            "game", float, "P"),
    # extensions of the paper's game (docs/paper-notes.md, "Beyond the paper"); 0 or off: the paper
    _option("merge_distance", "game", "rules", "extension (de Boer 2000): merge an agent's "
            "categories whose observations are closer than this DTW distance per frame (metres); "
            "0 is off, the paper's game", float, "D"),
    _option("imitator_tally", "game", "rules", "extension of the initiator-learns game: the "
            "imitator counts the use and success of the category it imitated with", bool),
    _option("imitator_search", "game", "rules", "extension of the initiator-learns game: on a "
            "failure the imitator tries a random step of this sd and keeps it if its observation "
            "comes closer; 0 is off", float, "SD"),
    _option("initiator_search", "game", "rules", "extension of the initiator-learns game: fig. "
            "11's shift on a failure becomes a random step of this sd kept if it brings a closer "
            "to the imitation; 0 is off", float, "SD"),
    _option("via_points", "game", "rules", "extension (section 7, question 2): an action is a "
            "start and this many targets (K via points, the end included) the arm passes "
            "through in order; 1 is the paper's action", int, "K"),
    # added by their commands (simulate's --workers, the hardware options)
    _option("workers", None, None),
    _option("hardware_config", None, None),
    _option("calibration", None, None),
)  # fmt: skip

#: the argument groups' titles
_GROUPS = {
    "experiment": "experiment",
    "world": "world",
    "noise": "observation noise (metres, per axis)",
    "camera": "stereo head (pybullet world)",
    "rules": "update rules",
}

#: the options that define an experiment (and that a resumed run takes from its folder)
EXPERIMENT_OPTIONS = (*(o.name for o in EXPERIMENT_SPEC), "config", "preset", "out", "replace")


def _add_group(parser: argparse.ArgumentParser, group: str) -> None:
    """The options of ``group``, each with its default named in its help."""
    shown = parser.add_argument_group(_GROUPS[group])
    for option in (o for o in EXPERIMENT_SPEC if o.group == group):
        value = option.default
        default = f" (default {value:g})" if isinstance(value, float) else f" (default {value})"
        if option.type is bool:  # --x / --no-x, unset (None) unless given
            shown.add_argument(
                option.flag,
                *option.aliases,
                dest=option.name,
                action=argparse.BooleanOptionalAction,
                default=None,
                help=option.help + default,
            )
            continue
        shown.add_argument(
            option.flag,
            *option.aliases,
            dest=option.name,
            type=option.type,
            metavar=option.metavar,
            choices=option.choices,
            help=option.help + default,
        )


def add_config_options(parser: argparse.ArgumentParser, *, presets: bool = True) -> None:
    """--config (the experiment's TOML file) and, where it applies, --preset."""
    group = parser.add_argument_group("configuration")
    group.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="the experiment's TOML file (top-level options and [game] and [noise] tables); "
        "not a Zenoh config, which is --zenoh-config",
    )
    if presets:
        group.add_argument(
            "--preset",
            choices=sorted(PRESETS),
            help="a paper experiment: fig6 (2 agents, 10,000 games, 10 runs), fig8 "
            "(5 agents, same), fig12 (2 agents, initiator learns, motor space, "
            "100,000 games); or an extension beyond the paper: merging (fig6 with close "
            "categories merged), initiator-population (fig12's game modified for 5 agents); "
            "the file and explicit options override it",
        )


def add_world_options(parser: argparse.ArgumentParser) -> None:
    """The world's backend, observation noise and stereo head."""
    for group in ("world", "noise", "camera"):
        _add_group(parser, group)
    add_hardware_options(parser)


def add_rule_options(parser: argparse.ArgumentParser) -> None:
    """The agents' update-rule parameters."""
    _add_group(parser, "rules")


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The shape of an experiment's runs: population, length, variant, seed, windows."""
    _add_group(parser, "experiment")


def add_out_option(parser: argparse.ArgumentParser, *, command: str) -> None:
    """--out, the output folder, and --replace."""
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help=f"output folder (default: a new folder per run, runs/{command}-DATE-TIME); one "
        "that already holds a run's results is refused unless --replace",
    )
    parser.add_argument(
        "--replace",
        action="store_true",
        help="overwrite the results an existing --out holds (default: refuse)",
    )


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """--json: the end-of-run summary as one JSON object on stdout, for scripts."""
    parser.add_argument(
        "--json",
        action="store_true",
        help="end with the run's summary as one JSON object on stdout (summary.json's keys, "
        "the folder, and for a run that can be continued the command that does it) instead "
        "of a table",
    )


def add_experiment_options(parser: argparse.ArgumentParser, *, command: str) -> None:
    """Everything that defines an experiment and where its results go."""
    add_config_options(parser)
    add_run_options(parser)
    add_out_option(parser, command=command)
    add_world_options(parser)
    add_rule_options(parser)


def experiment_from_args(args: argparse.Namespace) -> ExperimentConfig:
    """The validated configuration the options describe (ConfigError if it cannot run)."""
    overrides: dict[str, Any] = {}
    for option in EXPERIMENT_SPEC:
        value = getattr(args, option.name, None)
        if value is None:
            continue
        if option.table is None:
            overrides[option.name] = value
        else:
            overrides.setdefault(option.table, {})[option.name] = value
    config_file = getattr(args, "config", None)
    file_values = load_toml(config_file) if config_file is not None else None
    return resolve(
        preset=getattr(args, "preset", None), file_values=file_values, overrides=overrides
    )


def add_connection_options(
    parser: argparse.ArgumentParser, *, default_mode: str = "client"
) -> None:
    """The Zenoh connection options of every networked command (the short flags are Zenoh's
    own: -m, -e, -l; -c is not one here, since --config is the experiment's file)."""
    group = parser.add_argument_group("zenoh connection")
    group.add_argument(
        "-m",
        "--mode",
        choices=MODES,
        default=default_mode,
        help=f"zenoh session mode (default {default_mode})",
    )
    group.add_argument(
        "-e",
        "--connect",
        action="append",
        default=[],
        type=endpoint,
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default {DEFAULT_ENDPOINT} for "
        "clients and peers)",
    )
    group.add_argument(
        "-l",
        "--listen",
        action="append",
        default=[],
        type=endpoint,
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_ENDPOINT} for a router)",
    )
    group.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="a Zenoh JSON5 config file; the options above override it, and "
        "multicast scouting is always off",
    )
    group.add_argument(
        "--prefix",
        default=DEFAULT_PREFIX,
        type=key_prefix,
        help=f"key prefix of the experiment (default {DEFAULT_PREFIX!r})",
    )
    group.add_argument(
        "--lease-ms",
        type=at_least(100),
        metavar="MS",
        help=f"link lease: a hung process is noticed after about this long (default "
        f"{DEFAULT_LEASE_MS}; with --zenoh-config, the file's)",
    )


def connection_from_args(args: argparse.Namespace) -> Connection:
    """The connection the options describe."""
    if args.lease_ms is not None:
        lease_ms: int | None = args.lease_ms
    else:
        lease_ms = None if args.zenoh_config is not None else DEFAULT_LEASE_MS
    return Connection(
        mode=args.mode,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        config_file=args.zenoh_config,
        prefix=args.prefix,
        lease_ms=lease_ms,
    )


def add_memory_options(group: argparse._ActionsContainer) -> None:
    """--memory-dir and --save-interval: where a process's agents keep their memory files and
    how often they save them (``imitation agent``, and ``imitation world --agent``)."""
    group.add_argument(
        "--memory-dir",
        type=Path,
        metavar="DIR",
        help="a memory file per agent in DIR, ID.msgpack (default: none)",
    )
    group.add_argument(
        "--save-interval",
        type=seconds_or_zero,
        default=1.0,
        metavar="S",
        help="save an agent's memory after a game at most every S seconds (default 1)",
    )


def add_timeout_option(parser: argparse._ActionsContainer, *, what: str) -> None:
    """--timeout: how long to wait for one answer."""
    parser.add_argument(
        "--timeout",
        type=seconds,
        default=STEP_TIMEOUT,
        metavar="S",
        help=f"seconds to wait for {what} (default {STEP_TIMEOUT:g})",
    )


def check_worlds(worlds: int, *, agents: int) -> None:
    """A game takes two agents and a world: more worlds than agents / 2 could never all play
    (and would each cost a process). ConfigError otherwise."""
    if worlds > agents // 2:
        raise ConfigError(
            f"--worlds {worlds} is more than {agents} agents can keep busy (a game takes two "
            f"agents: at most {agents // 2} world(s))"
        )
