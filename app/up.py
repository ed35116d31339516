"""``imitation up``: a whole population on this machine as real processes over loopback.

Starts an embedded Zenoh router on a free loopback port, the worlds, the agents and the
arbiter, each its own OS process started as a new program (:mod:`app.launch`); streams the
arbiter's progress, restarts an agent or world process that dies, and on completion, failure,
Ctrl-C, SIGTERM or SIGHUP stops every process it started.

:func:`up` reads in four steps: take the folder's writer lock and verify what a resume
continues (:mod:`app.resume_check`) before any process starts; plan the population
(:class:`UpProcesses`: names, credentials, each process's options); start and supervise it
(:func:`_run`); and finish the folder from the journal (:func:`finish_folder`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from imitation_games.app.config import ConfigError, ExperimentConfig, as_dict, to_toml
from imitation_games.app.dashboard.launch import start_dashboard
from imitation_games.app.folders import check_free_space
from imitation_games.app.launch import ChildFailedAtStart, Launcher
from imitation_games.app.launch_settings import LaunchSettings
from imitation_games.app.net import free_loopback_port, wait_for_port
from imitation_games.app.population import agent_ids
from imitation_games.app.processes import EXIT_WRITE_FAILED
from imitation_games.app.resources import ResourceLog, report_memory
from imitation_games.app.resume_check import check_launch_overrides, check_resume
from imitation_games.app.run_lock import RUN_LOCK_FD_VARIABLE, RunLock, lock_run_folder
from imitation_games.app.security import RunCredentials, make_run_credentials, sweep_stale
from imitation_games.arbiter.events import EventLog
from imitation_games.arbiter.journal import Journal
from imitation_games.arbiter.journal_check import JournalFile, read_checked
from imitation_games.arbiter.output import describe_distributed_folder, write_outputs_from_journal
from imitation_games.transport.access import write_secret
from imitation_games.transport.connection import DEFAULT_LEASE_MS

logger = logging.getLogger(__name__)

#: the arbiter and the worlds link to every peer they learn of through the router's gossip
#: (both sides may start a link: the other end may be an agent, which starts none)
HUB_ZENOH_CONFIG = (
    '{scouting: {gossip: {autoconnect_strategy: {peer: {to_router: "always", to_peer: "always"}}}}}'
)
#: agents link only to the router themselves, and accept the links the hubs start
LEAF_ZENOH_CONFIG = '{scouting: {gossip: {autoconnect: {peer: ["router"]}}}}'
#: a run's scratch folder (its experiment file, the Zenoh configs of an --insecure run)
SCRATCH_PREFIX = "imitation-up-scratch-"
#: ``up``'s exit code when a child failed at start
EXIT_CHILD_FAILED = 5


@dataclass(kw_only=True)
class UpProcesses:
    """What ``up`` starts for one run: every process's name and options."""

    config: ExperimentConfig
    launch: LaunchSettings
    out: Path
    port: int
    #: agent process name -> the agents it serves
    groups: dict[str, list[str]]
    world_names: list[str]
    #: world process name -> the worlds it serves
    world_groups: dict[str, list[str]]
    config_file: Path
    credentials: RunCredentials | None
    #: process name -> its connection options
    links: Callable[[str], list[str]]

    @property
    def endpoint(self) -> str:
        """The router's endpoint."""
        return f"tcp/127.0.0.1:{self.port}"

    @classmethod
    def plan(
        cls, config: ExperimentConfig, launch: LaunchSettings, *, out: Path, scratch: Path
    ) -> UpProcesses:
        """Name the processes, write the experiment file and the credentials (or, with
        ``insecure``, the open links) into ``scratch``."""
        port = free_loopback_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        outside = list(launch.outside_agents)
        # the outside agents take the places of the last built-in names
        names = agent_ids(config.agents)[: config.agents - len(outside)]
        taken = sorted(set(names) & set(outside))
        if len(outside) >= config.agents or taken:
            raise ConfigError(
                f"--outside-agent names {len(outside)} of the {config.agents} agents"
                + (f", and {', '.join(taken)} is a name up gives its own" if taken else "")
                + ": up starts at least one agent and names its own agent-0, agent-1, ..."
            )
        world_names = [f"world-{i}" for i in range(launch.worlds)]
        spread = max(1, min(launch.world_processes, launch.worlds))
        # colocated: agents-g is served by the world process worlds-g (its user all the same)
        step = -(-len(names) // spread) if launch.colocate else launch.count
        groups = {
            f"agents-{g}": names[start : start + step]
            for g, start in enumerate(range(0, len(names), step))
        }
        world_groups = {f"worlds-{g}": world_names[g::spread] for g in range(spread)}
        config_file = scratch / "experiment.toml"
        write_secret(config_file, to_toml(as_dict(config)))
        credentials = None
        if launch.insecure:
            logger.warning(
                "--insecure: any process on this machine can join this run's router and call "
                "every operation of its agents and worlds"
            )
            links = _open_links(scratch, endpoint)
        else:
            credentials = make_run_credentials(
                out=out,
                endpoint=endpoint,
                prefix=launch.prefix,
                worlds=world_names,
                agent_groups={**groups, **{name: [name] for name in outside}},
                world_groups=world_groups,
                lease_ms=DEFAULT_LEASE_MS,
                outside=outside,
            )
            links = _secured_links(credentials, endpoint)
            logger.info("a follower of this run may join with %s", credentials.observer)
        return cls(
            config=config,
            launch=launch,
            out=out,
            port=port,
            groups=groups,
            world_names=world_names,
            world_groups=world_groups,
            config_file=config_file,
            credentials=credentials,
            links=links,
        )

    @property
    def common(self) -> list[str]:
        """The options every world, agent and arbiter process gets."""
        return [
            *("--lease-ms", str(DEFAULT_LEASE_MS)),
            *("--prefix", self.launch.prefix),
            *("--config", str(self.config_file)),
        ]

    def world_argv(self, name: str) -> list[str]:
        """The options of world process ``name`` (with its agents, when colocated)."""
        ids = [arg for world in self.world_groups[name] for arg in ("--id", world)]
        hosted: list[str] = []
        if self.launch.colocate:
            group = name.replace("worlds-", "agents-", 1)
            hosted = [arg for agent in self.groups[group] for arg in ("--agent", agent)]
            hosted += ["--memory-dir", str(self.out / "memory")]
            if self.credentials is not None:
                hosted += ["--agents-zenoh-config", str(self.credentials.clients[group])]
        return [
            "world",
            *ids,
            *hosted,
            *("--timeout", str(self.launch.timeout)),
            *self.common,
            *self.links(name),
        ]

    def agents_argv(self, group: str) -> list[str]:
        """The options of agent process ``group``."""
        ids = [arg for name in self.groups[group] for arg in ("--id", name)]
        return [
            "agent",
            *ids,
            *("--memory-dir", str(self.out / "memory")),
            *("--timeout", str(self.launch.timeout)),
            *self.common,
            *self.links(group),
        ]

    def arbiter_argv(self, *, resume: bool) -> list[str]:
        """The options of the arbiter: the run's agents named when some are outside ones."""
        outside = self.launch.outside_agents
        started = [name for members in self.groups.values() for name in members]
        named = [arg for name in (*started, *outside) for arg in ("--agent-id", name)]
        return [
            "arbiter",
            *(["--resume", str(self.out)] if resume else ["--out", str(self.out)]),
            *("--agents", str(self.config.agents)),
            *(named if outside else []),
            *("--worlds", str(self.launch.worlds)),
            *("--timeout", str(self.launch.timeout)),
            *("--join-timeout", str(self.launch.join_timeout)),
            *self.common,
            *self.links("arbiter"),
        ]


def up(
    config: ExperimentConfig,
    *,
    out: Path,
    launch: LaunchSettings,
    resume: bool = False,
    dashboard: int | None = None,
) -> int:
    """Run the experiment on a local population (with ``resume``, continue the run in ``out``
    from its journal and memory files; with ``dashboard``, a dashboard on that port, 0 for a
    free one); the arbiter's exit code (see :meth:`Launcher.supervise`), 128 + the signal's
    number when a signal stopped it, :data:`EXIT_CHILD_FAILED` when a process failed at start,
    :data:`EXIT_WRITE_FAILED` when a write failed.

    However the run ends, ``out`` holds its games, windows and summary rebuilt from the journal.
    Refused (ConfigError, one line, nothing changed) when another process writes ``out``, or
    a resume would not continue the run as it was started.
    """
    began = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    with lock_run_folder(out, command="up") as lock:
        if resume:
            found = check_resume(out)
            check_launch_overrides(found, launch.as_dict())
        check_free_space(out, config=config)
        parts = len(read_checked(out / "journal.csv").parts) if resume else 0
        sweep_stale(SCRATCH_PREFIX)
        with tempfile.TemporaryDirectory(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-") as scratch:
            # refused (a symlink at the observer file, say) before the folder gets a file
            population = UpProcesses.plan(config, launch, out=out, scratch=Path(scratch))
            launcher = Launcher(restarts=launch.restarts)
            launcher.catch_stop_signals()
            try:
                launcher.event_log = EventLog(out)
            except BaseException:
                if population.credentials is not None:
                    population.credentials.remove()
                raise
            code = _run(launcher, population, lock=lock, resume=resume, dashboard=dashboard)
        if not finish_folder(
            out,
            config,
            worlds=launch.worlds,
            wall_seconds=time.perf_counter() - began,
            parts_before=parts,
        ):
            code = code or EXIT_WRITE_FAILED
    return code


def _run(
    launcher: Launcher,
    population: UpProcesses,
    *,
    lock: RunLock,
    resume: bool,
    dashboard: int | None,
) -> int:
    """Start the population and supervise it until the arbiter exits; stop everyone in order
    however that ends. The exit code of :func:`up`."""
    code = 1
    try:
        router = _start(launcher, population, lock=lock, resume=resume, dashboard=dashboard)
        arbiter = next(p for n, p in launcher.processes if n == "arbiter")
        resources = ResourceLog(population.out / "resources.csv", launcher)
        code = launcher.supervise(arbiter, router=router, tick=resources.sample)
        if code != EXIT_WRITE_FAILED:  # the arbiter said what failed; nothing more to write
            report_memory(launcher, population.out, per_process=population.launch.count)
    except KeyboardInterrupt:
        logger.warning("interrupted: stopping the arbiter first so it writes what it has")
        _stop_arbiter_first(launcher, population.launch.timeout)
        code = launcher.stop_code
    except ChildFailedAtStart as exc:
        logger.error("%s; stopping every process", exc)
        _stop_arbiter_first(launcher, population.launch.timeout)
        code = EXIT_CHILD_FAILED
    except OSError as exc:  # up's own files (events, resources) could not be written
        logger.error(
            "cannot write into %s: %s; stopping every process (continue with: imitation up "
            "--resume %s once there is space)",
            population.out,
            exc.strerror or exc,
            population.out,
        )
        _stop_arbiter_first(launcher, population.launch.timeout)
        code = EXIT_WRITE_FAILED
    finally:
        killed = launcher.stop_all()
        if killed:
            logger.warning("had to kill %s", ", ".join(killed))
        else:
            logger.info("every process stopped cleanly")
        if population.credentials is not None:
            population.credentials.remove()
    return code


def _start(
    launcher: Launcher,
    population: UpProcesses,
    *,
    lock: RunLock,
    resume: bool,
    dashboard: int | None,
) -> subprocess.Popen[bytes]:
    """Start the router, the dashboard (if asked), the worlds, the agents and the arbiter (it
    inherits the folder's writer lock); the router's process."""
    p, links = population, population.links
    prefix = p.launch.prefix
    router = launcher.start(
        "router", ["router", "--listen", p.endpoint, "--prefix", prefix, *links("router")]
    )
    wait_for_port(p.port, timeout=30, process=router)
    for name in p.launch.outside_agents:  # once the router listens: they may join now
        joins = (
            f"with --zenoh-config {p.credentials.clients[name]}"
            if p.credentials is not None
            else "(no credentials: --insecure)"
        )
        logger.info(
            "outside agent %s: up waits for it to join %s under prefix %r %s",
            name,
            p.endpoint,
            prefix,
            joins,
        )
    launcher.open_events(
        p.endpoint,
        prefix=prefix,
        config_file=None if p.credentials is None else p.credentials.clients["launcher"],
    )
    if dashboard is not None:
        start_dashboard(
            launcher,
            endpoint=p.endpoint,
            prefix=prefix,
            port=dashboard,
            zenoh_config=p.credentials.observer if p.credentials else None,
        )
    for name in p.world_groups:
        launcher.start(name, p.world_argv(name), restartable=True)
    if not p.launch.colocate:
        for group in p.groups:
            launcher.start(group, p.agents_argv(group), restartable=True)
    arbiter = launcher.start(
        "arbiter", p.arbiter_argv(resume=resume), keep={RUN_LOCK_FD_VARIABLE: lock.fd}
    )
    logger.info(
        "started a router on %s, %d world(s), %d agent(s) in %d process(es) and "
        "the arbiter (pid %d)",
        p.endpoint,
        len(p.world_names),
        p.config.agents,
        len(p.groups),
        arbiter.pid,
    )
    return router


def _stop_arbiter_first(launcher: Launcher, timeout: float) -> None:
    """Ask the arbiter to stop and give it time to journal its part and write the folder."""
    arbiter = next((p for n, p in launcher.processes if n == "arbiter"), None)
    if arbiter is not None and arbiter.poll() is None:
        arbiter.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            arbiter.wait(timeout=timeout + 20)


def _open_links(scratch: Path, endpoint: str) -> Callable[[str], list[str]]:
    """The connection options of each process of an --insecure run: peers with a listening
    endpoint of their own, which talk over direct links once they meet through the router (a
    raw query round trip of 229 us here against 401 us through the router). Only the arbiter
    and the worlds link to other peers: agents never talk to each other, and a full mesh of N
    agents would carry N^2 links and their keep-alives (50 agents: 49 games/s meshed, 130
    with these links)."""
    hub, leaf = scratch / "hub.json5", scratch / "leaf.json5"
    write_secret(hub, HUB_ZENOH_CONFIG)
    write_secret(leaf, LEAF_ZENOH_CONFIG)

    def links(name: str) -> list[str]:
        if name == "router":
            return []
        config = leaf if name.startswith("agents-") else hub
        peer = ["--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--connect", endpoint]
        return [*peer, "--zenoh-config", str(config)]

    return links


def _secured_links(credentials: RunCredentials, endpoint: str) -> Callable[[str], list[str]]:
    """The connection options of each process of a secured run: every process a client of
    the router with its own user, since the router is where the access rules are enforced
    (a direct link between two peers would bypass them)."""

    def links(name: str) -> list[str]:
        if name == "router":
            return ["--zenoh-config", str(credentials.router)]
        return [
            "--mode",
            "client",
            "--connect",
            endpoint,
            "--zenoh-config",
            str(credentials.clients[name]),
        ]

    return links


def finish_folder(
    out: Path,
    config: ExperimentConfig,
    *,
    worlds: int,
    wall_seconds: float,
    parts_before: int = 0,
) -> bool:
    """Make ``out`` hold every decided game however the run ended: journal this part of the
    run if the arbiter could not (it was killed, or lost with its router), rebuild the output
    files from the journal unless the arbiter wrote them after its last journal line, and say
    where the results are and how to go on with the run if it is not complete. False, with
    one line saying why, when the folder could not be written."""
    journal, summary_path = out / "journal.csv", out / "summary.json"
    if not journal.exists():
        logger.info("no game was decided; nothing written to %s", out)
        return True
    try:
        found = read_checked(journal)
        if not found.legacy and len(found.parts) == parts_before:
            _journal_part(out, found, wall_seconds=wall_seconds)
        if not summary_path.exists() or summary_path.stat().st_mtime < journal.stat().st_mtime:
            logger.info("rebuilding the output files of %s from its journal", out)
            write_outputs_from_journal(
                out,
                config.plan,
                wall_seconds=wall_seconds if found.legacy else 0.0,
                extra={"worlds": worlds, "mode": "distributed", "rebuilt_from_journal": True},
            )
        describe_distributed_folder(
            out, agent_ids=agent_ids(config.agents), action_space=config.action_space
        )
        summary = json.loads(summary_path.read_text())
    except OSError as exc:
        decided = {run: len(log.games) for run, log in read_checked(journal).runs.items()}
        logger.error(
            "cannot write the output files of %s: %s; the journal holds the %d game(s) decided "
            "(%s): after freeing space, continue with: imitation up --resume %s",
            out,
            exc.strerror or exc,
            sum(decided.values()),
            ", ".join(f"run {run} up to game {games}" for run, games in sorted(decided.items())),
            out,
        )
        return False
    logger.info("results in %s", out)
    if not summary.get("complete"):
        # the command that continues it ends up's summary (app/commands/up.py)
        logger.warning(
            "the run is not complete (%d games decided)", summary.get("games_decided", 0)
        )
    if summary.get("faithful") is False:
        logger.warning(
            "the run is not faithful: %s", "; ".join(summary.get("not_faithful_because", []))
        )
    return True


def _journal_part(out: Path, found: JournalFile, *, wall_seconds: float) -> None:
    """Journal the part of the run the arbiter could not journal itself."""
    decided = sum(len(log.games) for log in found.runs.values())
    before = sum(games for _seconds, games in found.parts)
    unfinished = [run for run, log in sorted(found.runs.items()) if not log.finished]
    run = unfinished[0] if unfinished else max(found.runs, default=0)
    if decided <= before:
        return  # nothing was played: no part to count
    journal = Journal(out)
    try:
        journal.part(run, wall_seconds=wall_seconds, games=decided - before)
    finally:
        journal.close()


__all__ = ["EXIT_CHILD_FAILED", "UpProcesses", "finish_folder", "up"]
