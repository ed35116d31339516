"""The life of ``imitation up`` and its processes, on real processes: every stop (SIGINT as a
terminal sends it, SIGTERM, SIGHUP, SIGKILL) at start-up and mid-run leaves no process of the
run; an agent process killed mid-run is restarted and the run completes; a dead router stops
everyone with a clear message and exit code; a process told SIGTERM after its router died
still exits in bounded time.

A run's processes are found in /proc by the run's unique ``--prefix`` on their command line
(benchmarks/transport/stop_matrix.py, which this file loads, measures the same matrix from outside).
"""

from __future__ import annotations

import csv
import logging
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from benchmarks.transport import stop_matrix as matrix
from imitation_games.app.launch import EXIT_ROUTER_DIED, Launcher
from imitation_games.app.net import free_loopback_port as free_port
from imitation_games.protocol.keys import Keys
from imitation_games.testing.processes import Processes, wait_for_listener
from imitation_games.testing.router import opened, wait_until
from imitation_games.transport.connection import Connection
from imitation_games.transport.lifecycle import EXIT_STOP_TIMEOUT, LAUNCHER_FD_VARIABLE
from tests.zenoh_fixtures import EventLog

#: small: two agents, a run that lasts long enough to be stopped in the middle
RUN = ("--agents", "2", "--games", "1000", "--baseline-games", "20", "--seed", "3")
#: what ``up`` returns for each stop: 128 + the signal, as a shell reports it; -9 when killed
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGHUP: 129, signal.SIGKILL: -9}
#: seconds within which every process of a stopped run must be gone
GONE_WITHIN = 30.0


def _noise(text: str) -> list[str]:
    """Tracebacks and Python's shutdown noise in a log: an interrupt must print one line."""
    return [
        line for line in text.splitlines() if "Traceback" in line or "Exception ignored" in line
    ]


@pytest.mark.slow
@pytest.mark.timeout(90)
@pytest.mark.parametrize("moment", matrix.MOMENTS)
@pytest.mark.parametrize("signum", matrix.SIGNALS, ids=lambda s: s.name)
def test_every_stop_of_up_leaves_no_process(
    tmp_path: Path, signum: signal.Signals, moment: str
) -> None:
    up = matrix.start_up(tmp_path, argv=RUN)
    try:
        matrix.reach(up, moment, games=10)
        matrix.send(up, signum)
        seconds = matrix.seconds_until_gone(up, limit=GONE_WITHIN)
        assert seconds is not None, (
            f"left after {GONE_WITHIN} s: {matrix.run_processes(up.prefix)}\n{up.text()[-3000:]}"
        )
        assert up.process.wait(timeout=5) == EXIT_CODES[signum], up.text()[-3000:]
    finally:
        matrix.kill_run(up)
    log = up.text()
    assert _noise(log) == [], log[-3000:]
    if moment == "mid-run":
        # the arbiter was stopped, not killed, even when up was: it wrote what it had
        folder = matrix.inspect(up.out)
        assert folder.well_formed and folder.journal_games >= 10, (folder, log[-3000:])
        assert "the journal holds every decided game" in log
    if signum == signal.SIGKILL:
        assert "the launcher" in log and "is gone: stopping" in log, log[-3000:]
    else:
        assert f"{signum.name}: stopping every process" in log, log[-3000:]
        assert "every process stopped cleanly" in log, log[-3000:]


def _process_of(prefix: str, *words: bytes) -> int:
    """The pid of the run's process under ``prefix`` whose command line holds every word."""
    for pid in matrix.run_processes(prefix):
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if all(word in argv for word in words):
            return pid
    raise AssertionError(f"no process of the run has {words} on its command line")


def _agent_process(prefix: str, agent_id: str) -> int:
    """The pid of the agent process serving ``agent_id`` under ``prefix``."""
    return _process_of(prefix, b"agent", agent_id.encode())


def _follower(up: Any) -> Connection:
    """A connection as the run's observer (``up`` writes its config next to the output folder
    and logs where), to follow the run's events, once the router listens."""
    found: list[str] = []

    def logged() -> bool:
        text = up.text()
        found.extend(re.findall(r"a follower of this run may join with (\S+)", text))
        return bool(found) and "started a router on" in text

    matrix.wait_for(logged, up=up, timeout=60, what="the observer's config")
    return Connection(mode="client", config_file=Path(found[0]), prefix=up.prefix)


def _kill_mid_run(
    up: Any, *words: bytes, games: int, rejoin: tuple[str, ...] = ()
) -> tuple[int, dict[str, Any]]:
    """Once ``up`` has played ``games`` games, SIGKILL its process whose command line holds
    ``words``; see up announce the restart (and ``rejoin``'s agents rejoin), and up then finish
    with exit code 0. The killed pid and the restart's event."""
    try:
        with opened(_follower(up)) as session:
            events = EventLog(session, Keys(up.prefix).events)
            matrix.reach(up, "mid-run", games=games)
            victim = _process_of(up.prefix, *words)
            os.kill(victim, signal.SIGKILL)
            restarted = events.wait_for(
                lambda e: e.get("event") == "process-restarted", timeout=30, what="a restart"
            )
            for agent_id in rejoin:
                events.wait_for(
                    lambda e, a=agent_id: (
                        e.get("event") == "agent-rejoined" and e.get("agent") == a
                    ),
                    timeout=60,
                    what=f"{agent_id} rejoined",
                )
            events.close()
        assert up.process.wait(timeout=90) == 0, up.text()[-3000:]
    finally:
        matrix.kill_run(up)
    assert matrix.run_processes(up.prefix) == []
    return victim, restarted


def _each_game_once(up: Any, games: int) -> None:
    """games.csv of ``up``'s run holds every game of 1..``games`` once."""
    with (up.out / "games.csv").open(newline="") as handle:
        rows = list(csv.reader(handle))[1:]
    assert sorted(int(row[1]) for row in rows) == list(range(1, games + 1))


@pytest.mark.slow
@pytest.mark.timeout(150)
@pytest.mark.parametrize(
    ("layout", "words", "rejoin", "process"),
    [
        # a process per agent: agent-1's process dies alone
        (("--agents", "3", "--count", "1"), (b"agent", b"agent-1"), (), "agents-1"),
        # up --colocate: the arms and the agents of one process die together; the batch
        # under way is voided and its agents rejoin from their memory files
        (
            ("--agents", "4", "--worlds", "2", "--colocate"),
            (b"--agent",),
            ("agent-0", "agent-3"),
            "worlds-0",
        ),
    ],
    ids=["agent-process", "colocated-world-process"],
)
def test_a_process_killed_mid_run_is_restarted_and_the_run_completes(
    tmp_path: Path,
    layout: tuple[str, ...],
    words: tuple[bytes, ...],
    rejoin: tuple[str, ...],
    process: str,
) -> None:
    """up restarts the killed process once (of its three restarts) and says so, and the run
    completes with every game once."""
    games = 600
    up = matrix.start_up(tmp_path, argv=(*layout, "--games", str(games), "--baseline-games", "20"))
    victim, restarted = _kill_mid_run(up, *words, games=100, rejoin=rejoin)
    assert restarted["process"] == process and restarted["exit"] == -9
    assert restarted["restart"] == 1 and restarted["of"] == 3
    log = up.text()
    assert f"{process} (pid {victim}) was killed by SIGKILL; restarted as pid" in log, log[-3000:]
    _each_game_once(up, games)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_an_agent_killed_in_run_0_of_two_runs_is_restarted_and_both_runs_complete(
    tmp_path: Path,
) -> None:
    games = 400
    run = ("--agents", "3", "--games", str(games), "--runs", "2", "--baseline-games", "20")
    up = matrix.start_up(tmp_path, argv=run)
    try:
        matrix.reach(up, "mid-run", games=50)
        os.kill(_agent_process(up.prefix, "agent-2"), signal.SIGKILL)
        assert up.process.wait(timeout=150) == 0, up.text()[-3000:]
    finally:
        matrix.kill_run(up)
    assert "restarted as pid" in up.text()
    for name in ("config.toml", "games.csv", "metrics.csv", "summary.json", "journal.csv"):
        assert (up.out / name).is_file(), name
    with (up.out / "games.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["run"], int(r["game"])) for r in rows] == [
        (str(r), g) for r in (0, 1) for g in range(1, games + 1)
    ]
    assert '"complete": true' in (up.out / "summary.json").read_text()
    assert matrix.run_processes(up.prefix) == []


@pytest.mark.timeout(90)
@pytest.mark.slow
def test_a_dead_router_stops_everyone_and_says_so(tmp_path: Path) -> None:
    up = matrix.start_up(tmp_path, argv=RUN)
    try:
        matrix.reach(up, "mid-run", games=10)
        os.kill(_process_of(up.prefix, b"router"), signal.SIGKILL)
        assert matrix.seconds_until_gone(up, limit=GONE_WITHIN) is not None, up.text()[-3000:]
        assert up.process.wait(timeout=5) == EXIT_ROUTER_DIED
    finally:
        matrix.kill_run(up)
    log = up.text()
    assert "the router was killed by SIGKILL: stopping everyone" in log, log[-3000:]


@pytest.mark.timeout(90)
@pytest.mark.slow
def test_sigterm_after_the_router_died_stops_a_world_and_an_agent_in_bounded_time(
    tmp_path: Path,
) -> None:
    processes = Processes(tmp_path)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--mode", "peer", "--listen", "tcp/127.0.0.1:0", "--connect", endpoint]
    try:
        router = processes.start("router", ["router", "--listen", endpoint])
        wait_for_listener(port, timeout=30, process=router)
        world = processes.start("world", ["world", "--id", "world-0", *common])
        agent = processes.start("agent", ["agent", "--id", "agent-0", *common])
        for name in ("world", "agent"):
            wait_until(
                lambda n=name: "serving under" in processes.log(n), timeout=60, what=f"{name}"
            )
        router.kill()
        router.wait()
        for process in (world, agent):
            process.send_signal(signal.SIGTERM)
        for name, process in (("world", world), ("agent", agent)):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                raise AssertionError(f"{name} still running:\n{processes.log(name)}") from None
    finally:
        processes.stop_all()


#: a program that stops on the lifecycle's event, or hangs after it (as a session might)
_CHILD = """
import logging, sys, time
from imitation_games.transport.lifecycle import stop_on_signals
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
stop = stop_on_signals(stop_within=1.0)
print("ready", flush=True)
stop.wait()
print("stopping", flush=True)
if sys.argv[1] == "hang":
    time.sleep(60)
"""


def _child(mode: str, **popen: Any) -> subprocess.Popen[str]:
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,
    )
    assert child.stdout is not None and child.stdout.readline() == "ready\n"
    return child


@pytest.mark.timeout(30)
def test_a_child_stops_when_its_launcher_closes_the_pipe() -> None:
    read, write = os.pipe()
    try:
        child = _child(
            "stop", pass_fds=(read,), env={**os.environ, LAUNCHER_FD_VARIABLE: str(read)}
        )
    finally:
        os.close(read)
    os.close(write)  # what the kernel does when the launcher dies, however it dies
    out, err = child.communicate(timeout=10)
    assert child.returncode == 0 and out == "stopping\n"
    assert "is gone: stopping" in err


@pytest.mark.timeout(30)
def test_a_process_that_cannot_finish_stopping_exits_anyway_within_its_bound() -> None:
    child = _child("hang")
    began = time.monotonic()
    child.send_signal(signal.SIGHUP)
    _out, err = child.communicate(timeout=10)
    assert time.monotonic() - began < 5
    assert child.returncode == EXIT_STOP_TIMEOUT
    assert "SIGHUP: stopping" in err and "did not stop within 1 s" in err, err


@pytest.mark.timeout(90)
@pytest.mark.slow
def test_the_supervisor_restarts_a_process_a_bounded_number_of_times(
    caplog: pytest.LogCaptureFixture,
) -> None:
    launcher = Launcher(restarts=2, start_grace=0.0)
    try:
        router = launcher.start("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
        # another router stands in for the arbiter: it lives until it is told to stop
        arbiter = launcher.start("arbiter", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
        launcher.start("agents-0", ["agent"], restartable=True)  # no --id: it exits at once
        flaky = launcher.children[-1]

        def end_when_given_up() -> None:
            if not flaky.restartable and arbiter.poll() is None:
                arbiter.terminate()

        with caplog.at_level(logging.INFO, logger="imitation_games.app.launch"):
            code = launcher.supervise(arbiter, router=router, tick=end_when_given_up)
    finally:
        launcher.stop_all()
    assert code == 0
    assert flaky.restarts == 2
    said = [re.sub(r"pid \d+", "pid N", r.getMessage()) for r in caplog.records]
    # (a child exiting with an error this soon fails at start: see the test below; here the
    # grace is 0, so it is a child dying mid-run)
    assert said == [
        "agents-0 (pid N) exited with code 2; restarted as pid N (1 of 2)",
        "agents-0 (pid N) exited with code 2; restarted as pid N (2 of 2)",
        "agents-0 (pid N) exited with code 2; not restarted: it already was 2 time(s)",
    ]
