"""A short run with the arbiter against whatever is on a router: ``imitation arbiter`` as a
new program, told which agents and worlds to wait for (by their liveliness tokens, whoever
started them), and its run folder's tables read back."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from imitation_games.app.config import ExperimentConfig, write_config
from imitation_games.testing.processes import Processes


@dataclass(frozen=True)
class RunTables:
    """A run folder and its tables: ``games`` (games.csv: one row per decided game),
    ``metrics`` (metrics.csv: one row per window) and ``summary`` (summary.json)."""

    folder: Path
    games: pd.DataFrame
    metrics: pd.DataFrame
    summary: dict[str, Any]

    @classmethod
    def read(cls, folder: Path) -> RunTables:
        """The tables of the run folder ``folder``."""
        return cls(
            folder=folder,
            games=pd.read_csv(folder / "games.csv"),
            metrics=pd.read_csv(folder / "metrics.csv"),
            summary=json.loads((folder / "summary.json").read_text()),
        )


class RunFailed(AssertionError):
    """The arbiter did not finish its run; the message holds the end of its log."""


def play_run(
    endpoint: str,
    *,
    prefix: str,
    config: ExperimentConfig,
    out: Path,
    agents: Sequence[str],
    worlds: Sequence[str] = ("world-0",),
    timeout: float = 5.0,
    join_timeout: float = 30.0,
    within: float = 300.0,
    zenoh_config: Path | None = None,
) -> RunTables:
    """Play ``config``'s runs with the arbiter against the ``agents`` and ``worlds`` on the
    router at ``endpoint`` under ``prefix`` (any mix of built-in and outside participants;
    ``len(agents)`` must be ``config.agents``), writing the run folder ``out``; its tables.

    RunFailed, with the end of the arbiter's log, when the arbiter exits with another code
    than 0 or does not finish ``within`` seconds.
    """
    if len(agents) != config.agents:
        raise ValueError(f"{len(agents)} agents named for an experiment of {config.agents}")
    settings = out.parent / f"{out.name}.settings"
    settings.mkdir(parents=True, exist_ok=True)
    write_config(settings, config)
    argv = [
        "arbiter",
        "--config",
        str(settings / "config.toml"),
        "--out",
        str(out),
        "--connect",
        endpoint,
        "--prefix",
        prefix,
        "--timeout",
        str(timeout),
        "--join-timeout",
        str(join_timeout),
    ]
    argv += [arg for agent in agents for arg in ("--agent-id", agent)]
    argv += [arg for world in worlds for arg in ("--world-id", world)]
    if zenoh_config is not None:
        argv += ["--zenoh-config", str(zenoh_config)]
    # tagged, logging to settings/arbiter.log, as every process the kit starts
    processes = Processes(settings)
    process = processes.start("arbiter", argv)
    try:
        code: int | None = process.wait(timeout=within)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        code = None
    if code != 0:
        # its own log: a folder an earlier call ran in holds the earlier arbiter's as well
        name = next(key for key, started in processes.started.items() if started is process)
        tail = processes.log(name.replace("#", "."))[-3000:]
        what = f"exited with code {code}" if code is not None else f"ran over {within} s"
        raise RunFailed(f"the arbiter {what}; the end of its log:\n{tail}")
    return RunTables.read(out)
