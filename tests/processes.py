"""Real processes of a population for the fault tests: router, world, agents and arbiter as
new programs on a free loopback port, each killable on its own."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imitation_games.app.net import free_loopback_port as free_port

#: the project's command line, run as a child of the test interpreter
CLI = [sys.executable, "-m", "imitation_games"]

ROOT = Path(__file__).resolve().parent.parent


def journal_games(out: Path) -> int:
    """How many decided games the arbiter's journal in ``out`` holds."""
    path = out / "journal.csv"
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line.startswith("game,"))


def restore_sigint() -> None:
    """A child's SIGINT back at its default: a background job of a non-interactive shell starts
    with SIGINT ignored, while a terminal's Ctrl-C reaches a program that has the default."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_command(*argv: str, cwd: Path | None, timeout: float) -> subprocess.CompletedProcess[str]:
    """``imitation ARGV`` run to its end in ``cwd`` (None: this process's), its output
    captured."""
    return subprocess.run(
        [*CLI, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False
    )


def start_up(
    folder: Path, *argv: str, log: str = "up.log", out: str | None = None
) -> subprocess.Popen[str]:
    """``imitation up ARGV`` started in ``folder`` as a terminal's job: a session of its own
    (Ctrl-C is sent to its group) and SIGINT at its default; stderr to ``folder/log``, stdout
    to ``folder/out`` or nowhere."""
    return subprocess.Popen(
        [*CLI, "up", *argv],
        cwd=folder,
        stdin=subprocess.DEVNULL,
        stdout=(folder / out).open("w") if out is not None else subprocess.DEVNULL,
        stderr=(folder / log).open("w"),
        text=True,
        start_new_session=True,
        preexec_fn=restore_sigint,
    )


def start_up_until(
    folder: Path, out: Path, *argv: str, decided: int, within: float, stdout: str | None = None
) -> subprocess.Popen[str]:
    """``imitation up ARGV --out OUT`` started as :func:`start_up` does (stderr to
    ``folder/up.log``, stdout to ``folder/stdout`` or nowhere), returned once the journal in
    ``out`` holds ``decided`` games; fails, with the end of the log, if up ends first or
    ``within`` s pass."""
    up = start_up(folder, *argv, "--out", str(out), out=stdout)
    log, deadline = folder / "up.log", time.monotonic() + within
    while journal_games(out) < decided:
        assert up.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
        time.sleep(0.05)
    return up


def stop_processes(
    processes: Iterable[subprocess.Popen[Any]],
    *,
    signum: signal.Signals = signal.SIGTERM,
    timeout: float = 20.0,
) -> None:
    """Send ``signum`` to every process still running (in order), then wait up to ``timeout``
    s for each, killing any that has not ended by then."""
    running = [process for process in processes if process.poll() is None]
    for process in running:
        process.send_signal(signum)
    for process in running:
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@dataclass
class Population:
    """The processes of one small experiment under ``tmp``."""

    tmp: Path
    prefix: str = "faults"
    port: int = field(default_factory=free_port)
    processes: dict[str, subprocess.Popen[str]] = field(default_factory=dict)

    @property
    def endpoint(self) -> str:
        """The router's endpoint."""
        return f"tcp/127.0.0.1:{self.port}"

    @property
    def common(self) -> list[str]:
        """Connection options of every client process."""
        return ["--connect", self.endpoint, "--prefix", self.prefix]

    def start(self, name: str, *argv: str) -> subprocess.Popen[str]:
        """Start ``imitation ARGV`` as ``name`` (stderr kept in ``tmp/NAME.log``)."""
        log = (self.tmp / f"{name}.log").open("a")
        process = subprocess.Popen(
            [*CLI, *argv],
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=log,
            text=True,
        )
        self.processes[name] = process
        return process

    def router(self) -> subprocess.Popen[str]:
        """(Re)start the router on the population's port and wait until it listens."""
        process = self.start("router", "router", "--listen", self.endpoint)
        deadline = time.monotonic() + 30
        while True:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", self.port)) == 0:
                    return process
            assert process.poll() is None, self.log("router")
            assert time.monotonic() < deadline, "the router did not listen"
            time.sleep(0.05)

    def world(self, world_id: str = "world-0") -> subprocess.Popen[str]:
        """(Re)start a world."""
        return self.start(world_id, "world", "--id", world_id, *self.common)

    def agents(self, names: list[str], *, process: str = "agents") -> subprocess.Popen[str]:
        """(Re)start agents in one process, with memory files."""
        ids = [arg for name in names for arg in ("--id", name)]
        return self.start(
            process, "agent", *ids, "--memory-dir", str(self.tmp / "memory"), *self.common
        )

    def arbiter(self, *experiment: str) -> subprocess.Popen[str]:
        """Start the arbiter writing into ``tmp/out``."""
        return self.start("arbiter", "arbiter", *experiment, "--out", str(self.out), *self.common)

    @property
    def out(self) -> Path:
        """The arbiter's output folder."""
        return self.tmp / "out"

    def log(self, name: str) -> str:
        """What process ``name`` wrote to stderr."""
        return (self.tmp / f"{name}.log").read_text()

    def wait_for_games(self, count: int, *, timeout: float = 120) -> None:
        """Wait until the journal holds ``count`` games."""
        deadline = time.monotonic() + timeout
        while journal_games(self.out) < count:
            arbiter = self.processes["arbiter"]
            assert arbiter.poll() is None, self.log("arbiter")
            assert time.monotonic() < deadline, f"fewer than {count} games in {timeout} s"
            time.sleep(0.05)

    def signal(self, name: str, signum: int) -> None:
        """Send ``signum`` to process ``name`` (and reap it if it was a kill)."""
        process = self.processes[name]
        process.send_signal(signum)
        if signum == signal.SIGKILL:
            process.wait()

    def stop(self) -> None:
        """Stop every process: clients first, the router last."""
        order = [n for n in self.processes if n != "router"] + ["router"]
        for name in order:
            process = self.processes.get(name)
            if process is None or process.poll() is not None:
                continue
            process.send_signal(signal.SIGCONT)
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
