"""How ``up`` starts a run's processes (``OUT/launch.json``), so that ``up --resume`` starts
the same population again."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imitation_games.app.config import ConfigError, check_names
from imitation_games.arbiter.output import write_atomically
from imitation_games.core.jsonfile import read_json_object
from imitation_games.protocol.keys import DEFAULT_PREFIX
from imitation_games.protocol.timeouts import STEP_TIMEOUT

LAUNCH_FILE = "launch.json"
#: restarts of one agent or world process before ``up`` gives up on it
DEFAULT_RESTARTS = 3
#: agent host processes when ``--count`` is not given: each step of a batch costs a message
#: per host, and two hosts let the agents' work run on two cores (10 agents, 4 worlds: 16.8
#: games/s with 2 hosts, 14.4 with 1, 14.6 with 10; benchmarks/transport/distributed.py)
AUTO_HOSTS = 2


def auto_count(agents: int) -> int:
    """Agents per agent process when ``--count`` is not given: the agents split over
    :data:`AUTO_HOSTS` processes."""
    return max(1, -(-agents // AUTO_HOSTS))


@dataclass(frozen=True, kw_only=True)
class LaunchSettings:
    """How ``up`` starts a run's processes; saved in the run folder (and fingerprinted in its
    journal's header, so that an edited launch.json is refused on resume)."""

    worlds: int = 1
    #: processes the worlds are spread over (each plays its worlds' batches in lockstep: one
    #: message per agent host and step for all of them, so fewer, larger ones cost less)
    world_processes: int = 1
    #: agents per agent process
    count: int = 1
    #: the agents served in the world processes, split over them, rather than in agent
    #: processes of their own (``imitation world --agent``): a process's games between its
    #: own agents on its own arms cost no message but the lane's
    colocate: bool = False
    prefix: str = DEFAULT_PREFIX
    timeout: float = STEP_TIMEOUT
    join_timeout: float = 300.0
    #: no credentials or access rules: any local process may join the run (for debugging)
    insecure: bool = False
    #: restarts of each agent or world process that dies before ``up`` gives up on it
    restarts: int = DEFAULT_RESTARTS
    #: agents of the run that ``up`` does not start: started by hand or by another program,
    #: they join by their liveliness token (docs/protocol.md, section 6)
    outside_agents: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.outside_agents, (list, tuple)):  # a list as launch.json holds it
            object.__setattr__(self, "outside_agents", tuple(self.outside_agents))
        if not isinstance(self.outside_agents, tuple) or not all(
            isinstance(name, str) for name in self.outside_agents
        ):
            raise ConfigError(f"outside_agents must be agent names, got {self.outside_agents!r}")
        check_names(self.outside_agents, "outside_agents", unique="an agent")
        for name in ("worlds", "world_processes", "count"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a whole number >= 1, got {value!r}")
        if (
            isinstance(self.restarts, bool)
            or not isinstance(self.restarts, int)
            or self.restarts < 0
        ):
            raise ConfigError(f"restarts must be a whole number >= 0, got {self.restarts!r}")
        for name in ("timeout", "join_timeout"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{name} must be a number of seconds, got {value!r}")
            if not math.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive number of seconds, got {value!r}")
        for name in ("insecure", "colocate"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not isinstance(self.prefix, str) or not self.prefix:
            raise ConfigError(f"prefix must be a key prefix, got {self.prefix!r}")

    def as_dict(self) -> dict[str, Any]:
        """The settings as JSON-ready values."""
        return dataclasses.asdict(self)

    def save(self, out: Path) -> None:
        """Write ``OUT/launch.json``."""
        write_atomically(out / LAUNCH_FILE, json.dumps(self.as_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, out: Path) -> LaunchSettings:
        """Read ``OUT/launch.json`` (the defaults where the folder has none)."""
        path = out / LAUNCH_FILE
        if not path.exists():
            return cls()
        try:
            values = json.loads(path.read_text())
            return cls(**values)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{path} is not a launch file of imitation up: {exc}") from None


def saved_launch(out: Path) -> dict[str, Any] | None:
    """``OUT/launch.json`` as plain values; None when the folder has none (an arbiter run)."""
    path = out / LAUNCH_FILE
    if not path.exists():
        return None
    return read_json_object(path, what="a launch file of imitation up", error=ConfigError)


__all__ = ["DEFAULT_RESTARTS", "LAUNCH_FILE", "LaunchSettings", "saved_launch"]
