"""Fault injection on run folders, part 2: real processes. Two resumes at once, a journal cut
mid-line, a full disk (a real tmpfs when this sandbox can mount one), agents that do not fit
the run, an agent that comes back empty, a child that fails at start, a join timeout. Each
data case compares the resumed folder with ``simulate``'s."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from imitation_games.app.launch import ChildFailedAtStart, Launcher
from imitation_games.arbiter.journal_check import read_checked
from tests.processes import Population, journal_games, run_command, start_up, start_up_until

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["--baseline-games", "10"]
GAMES, SEED = 400, 5
#: the experiment the interrupted runs and the reference share
RUN = ("--games", str(GAMES), "--seed", str(SEED), *SMALL)


_run = functools.partial(run_command, timeout=240)


def _interrupted(tmp: Path, out: Path, *, at: int) -> None:
    """An ``up`` run of GAMES games stopped with Ctrl-C after ``at`` games."""
    up = start_up_until(tmp, out, *RUN, decided=at, within=180)
    os.killpg(up.pid, signal.SIGINT)
    assert up.wait(timeout=90) == 130, (tmp / "up.log").read_text()[-3000:]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What ``simulate`` writes for the same experiment."""
    tmp = tmp_path_factory.mktemp("simulate")
    done = _run("simulate", *RUN, "--out", "ref", cwd=tmp)
    assert done.returncode == 0, done.stderr[-2000:]
    return tmp / "ref"


def _equals_simulate(out: Path, reference: Path) -> None:
    for name in ("games.csv", "metrics.csv", "repertoires.json"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["faithful"] is True


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_two_resumes_at_once_one_runs_the_other_is_refused(tmp_path: Path, reference: Path) -> None:
    out = tmp_path / "run"
    _interrupted(tmp_path, out, at=150)
    first = start_up(tmp_path, "--resume", str(out), log="first.log")
    time.sleep(1.0)
    second = start_up(tmp_path, "--resume", str(out), log="second.log")
    codes = {first.wait(timeout=400), second.wait(timeout=400)}
    logs = {
        p: (tmp_path / f"{n}.log").read_text() for p, n in ((first, "first"), (second, "second"))
    }
    assert codes == {0, 2}, logs
    # whichever took the lock first ran; the other was refused, naming it
    ran, refused = (first, second) if first.returncode == 0 else (second, first)
    assert f"is being written by process {ran.pid}" in logs[refused], logs[refused]
    assert "Traceback" not in logs[refused]
    found = read_checked(out / "journal.csv")  # no game twice: it would be refused
    assert sum(len(log.games) for log in found.runs.values()) == GAMES
    _equals_simulate(out, reference)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_journal_cut_mid_line_resumes_as_simulate(tmp_path: Path, reference: Path) -> None:
    out = tmp_path / "run"
    _interrupted(tmp_path, out, at=150)
    # a crash while the last game was written: everything after that line's middle is gone,
    # while its two agents kept the game (their memories are one game ahead)
    data = (out / "journal.csv").read_bytes()
    last = data.rfind(b"\ngame,", 0, len(data) - 1) + 1
    (out / "journal.csv").write_bytes(data[: last + 20])
    resumed = _run("up", "--resume", str(out), cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "was cut short" in resumed.stderr
    assert "brought back to game" in resumed.stderr
    _equals_simulate(out, reference)


@pytest.mark.slow
def test_a_journal_with_a_duplicated_line_is_refused_and_nothing_changes(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    _interrupted(tmp_path, out, at=60)
    lines = (out / "journal.csv").read_text().splitlines(keepends=True)
    (out / "journal.csv").write_text("".join([*lines[:10], lines[9], *lines[10:]]))
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    refused = _run("up", "--resume", str(out), cwd=tmp_path, timeout=60)
    assert refused.returncode == 2 and "line 11 is record 9, where record 10" in refused.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


@contextlib.contextmanager
def _tmpfs(where: Path, megabytes: int) -> Iterator[Path]:
    where.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={megabytes}m", "tmpfs", str(where)],
        capture_output=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_full_disk_stops_up_in_one_line_and_the_moved_folder_resumes_as_simulate(
    tmp_path: Path, reference: Path
) -> None:
    with _tmpfs(tmp_path / "disk", 64) as disk:
        out = disk / "run"
        up = start_up_until(tmp_path, out, *RUN, decided=120, within=180)
        with (disk / "filler").open("wb") as filler, contextlib.suppress(OSError):
            while True:  # another program fills the disk
                filler.write(b"\0" * 2**20)
                filler.flush()
        code = up.wait(timeout=180)
        log = (tmp_path / "up.log").read_text()
        assert code != 0, log[-3000:]
        assert "Traceback" not in log, log[-5000:]
        assert "No space left on device" in log and f"imitation up --resume {out}" in log
        assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
        found = read_checked(out / "journal.csv")
        assert found.torn is None and not found.complete
        moved = tmp_path / "run"
        shutil.copytree(out, moved, symlinks=True)
    # the folder's journal and memories name no path: the folder can be moved and resumed
    resumed = _run("up", "--resume", str(moved), cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    _equals_simulate(moved, reference)


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_an_arbiter_refuses_agents_holding_another_runs_categories(tmp_path: Path) -> None:
    population = Population(tmp_path, prefix="foreign")
    experiment = ["--agents", "2", "--games", "60", "--window", "20", *SMALL]
    try:
        population.router()
        population.world()
        population.agents(["agent-0", "agent-1"])
        first = population.arbiter(*experiment)
        assert first.wait(timeout=200) == 0, population.log("arbiter")
        # a second experiment against the agents still running from the first
        second = population.start(
            "second",
            "arbiter",
            *experiment,
            "--out",
            str(tmp_path / "second"),
            "--join-timeout",
            "60",
            *population.common,
        )
        assert second.wait(timeout=120) == 1, population.log("second")
        said = population.log("second")
        assert "cannot start run 0: agent-0 holds" in said
        assert "another run folder's run" in said and "--reset-agents" in said
        assert journal_games(tmp_path / "second") == 0
        reset = population.start(
            "reset",
            "arbiter",
            *experiment,
            "--out",
            str(tmp_path / "reset"),
            "--reset-agents",
            *population.common,
        )
        assert reset.wait(timeout=200) == 0, population.log("reset")
    finally:
        population.stop()


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_an_agent_back_with_less_than_it_committed_makes_the_run_not_faithful(
    tmp_path: Path,
) -> None:
    out = tmp_path / "run"
    up = start_up_until(
        tmp_path, out, "--games", "400", "--agents", "4", *SMALL, decided=120, within=180
    )
    # Every agent host at once, so that no game can be played before one of them is back and
    # settled (killing one host raced the run's end: the others could finish the run before it
    # rejoined). Stopped first, so that none writes its memory between the unlink and the kill.
    hosts = [
        int(pid)
        for pid in os.listdir("/proc")
        if pid.isdigit()
        and "--memory-dir" in _cmdline(int(pid))
        and any(str(out) in arg for arg in _cmdline(int(pid)))
    ]
    assert len(hosts) == 2, hosts
    for host in hosts:
        os.kill(host, signal.SIGSTOP)
    for memory in (out / "memory").glob("agent-*"):
        memory.unlink()  # restarted without their memory (up restarts them): they rejoin empty
    for host in hosts:
        os.kill(host, signal.SIGKILL)
    assert up.wait(timeout=300) == 0, (tmp_path / "up.log").read_text()[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["faithful"] is False
    lapse = summary["not_faithful_because"][0]
    assert " came back with its games up to 0, having committed up to " in lapse
    events = (out / "events.jsonl").read_text()
    assert '"event": "agent-lapsed"' in events


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []


@pytest.mark.timeout(90)
def test_a_child_that_fails_at_start_stops_the_supervisor_with_its_error_line(
    tmp_path: Path,
) -> None:
    bad = tmp_path / "agent-0.msgpack"
    bad.write_bytes(b"not a memory file")
    launcher = Launcher(restarts=3)
    began = time.monotonic()
    try:
        router = launcher.start("router", ["router", "--listen", "tcp/127.0.0.1:0"])
        arbiter = launcher.start("arbiter", ["router", "--listen", "tcp/127.0.0.1:0"])
        launcher.start(
            "agents-0",
            ["agent", "--id", "agent-0", "--memory", str(bad), "--connect", "tcp/127.0.0.1:1"],
            restartable=True,
        )
        with pytest.raises(ChildFailedAtStart) as failed:
            launcher.supervise(arbiter, router=router)
    finally:
        launcher.stop_all()
    assert time.monotonic() - began < 60
    message = str(failed.value)
    assert message.startswith("agents-0 exited with code")
    assert f"{bad} is not a valid memory file" in message
    assert launcher.children[-1].restarts == 0


@pytest.mark.timeout(120)
def test_a_join_timeout_reports_the_time_really_waited(tmp_path: Path) -> None:
    population = Population(tmp_path, prefix="timeout")
    try:
        population.router()
        arbiter = population.start(
            "arbiter",
            "arbiter",
            "--agents",
            "2",
            "--games",
            "10",
            "--join-timeout",
            "2",
            "--out",
            str(population.out),
            *population.common,
        )
        assert arbiter.wait(timeout=90) == 1
        said = population.log("arbiter")
        assert "still waiting for agent-0, agent-1, world-0 after 2." in said, said[-2000:]
    finally:
        population.stop()
