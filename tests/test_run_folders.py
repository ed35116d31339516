"""Output folders and the edges of a run: a run never overwrites another, a folder that cannot
be written is refused in one line before any work, a run stopped early leaves a well-formed
folder rebuilt from its journal, and ``up --resume`` finishes it as ``simulate`` would."""

from __future__ import annotations

import functools
import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from imitation_games.agents.memory import CategoryMemory
from imitation_games.agents.persistence import load_memory, save_memory
from imitation_games.app.config import ConfigError
from imitation_games.app.folders import claim_output_folder, new_run_folder
from imitation_games.protocol.messages import GameId
from tests.processes import journal_games, run_command, start_up_until

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["--baseline-games", "10"]


#: the resume command as up writes it when started as ``python -m imitation_games``: one a
#: user can paste (tests/test_run_endings.py has the other ways to start it)
RESUME = f"{sys.executable} -m imitation_games up --resume"


_run = functools.partial(run_command, timeout=180)


def _well_formed(out: Path) -> dict[str, object]:
    """The folder holds every output file, and games.csv every game the journal decided."""
    for name in ("config.toml", "games.csv", "metrics.csv", "summary.json", "journal.csv"):
        assert (out / name).is_file(), f"{name} missing in {out}"
    games = (out / "games.csv").read_text().splitlines()
    assert games[0] == "run,game,initiator,imitator,success"
    assert len(games) - 1 == journal_games(out)
    summary: dict[str, object] = json.loads((out / "summary.json").read_text())
    assert summary["games_decided"] == journal_games(out)
    return summary


# -- claiming a folder ------------------------------------------------------------------------


def test_runs_without_out_get_a_new_folder_each(tmp_path: Path) -> None:
    first = new_run_folder("up", under=tmp_path)
    second = new_run_folder("up", under=tmp_path)
    assert first != second and first.is_dir() and second.is_dir()
    assert first.name.startswith("up-") and second.parent == tmp_path


def test_a_folder_with_results_is_refused_unless_replaced(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "games.csv").write_text("old\n")
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(ConfigError, match="already holds the results"):
        claim_output_folder(out, command="up")
    assert (out / "games.csv").read_text() == "old\n"
    claim_output_folder(out, command="up", replace=True)
    assert not (out / "games.csv").exists()
    assert (out / "notes.txt").read_text() == "mine\n"  # only results are removed


def _a_file(tmp: Path) -> Path:
    (tmp / "file").write_text("")
    return tmp / "file"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (_a_file, "is a file, not a folder"),
        (lambda tmp: _a_file(tmp) / "out", "is a file"),
        (lambda tmp: Path("/proc/imitation-games-out"), "cannot create"),
    ],
    ids=["a file", "below a file", "under /proc"],
)
def test_an_out_that_cannot_be_written_is_refused(tmp_path: Path, make, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        claim_output_folder(make(tmp_path), command="simulate")


@pytest.mark.parametrize("command", ["simulate", "up"])
@pytest.mark.slow
def test_the_cli_refuses_a_bad_out_in_one_line_before_any_work(
    tmp_path: Path, command: str
) -> None:
    (tmp_path / "file").write_text("")
    began = time.monotonic()
    done = _run(command, "--out", str(tmp_path / "file" / "out"), cwd=tmp_path, timeout=60)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "is a file" in done.stderr
    assert time.monotonic() - began < 30  # refused before any game (a run takes minutes)
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_simulate_onto_an_earlier_run_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert (
        _run("simulate", "--games", "100", *SMALL, "--out", str(out), cwd=tmp_path).returncode == 0
    )
    before = (out / "games.csv").read_text()
    again = _run("simulate", "--games", "50", *SMALL, "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "--replace" in again.stderr
    assert (out / "games.csv").read_text() == before
    replaced = _run(
        "simulate", "--games", "50", *SMALL, "--out", str(out), "--replace", cwd=tmp_path
    )
    assert replaced.returncode == 0
    assert len((out / "games.csv").read_text().splitlines()) == 51


@pytest.mark.slow
def test_up_twice_without_out_gives_two_folders(tmp_path: Path) -> None:
    for _ in range(2):
        done = _run("up", "--games", "150", *SMALL, cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-2000:]
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2
    for folder in folders:
        assert str(folder.relative_to(tmp_path)) in done.stderr or folder != folders[-1]
        assert len((folder / "games.csv").read_text().splitlines()) == 151


@pytest.mark.slow
def test_up_saves_every_runs_repertoires_as_simulate_does(tmp_path: Path) -> None:
    """Each run's final repertoires, asked of the agents at its end before the next run
    empties them: with one world, the very categories simulate's agents end each run with."""
    common = ["--games", "300", "--runs", "2", "--seed", "13", *SMALL]
    up = _run("up", *common, "--out", str(tmp_path / "up"), cwd=tmp_path)
    assert up.returncode == 0, up.stderr[-3000:]
    reference = _run("simulate", *common, "--out", str(tmp_path / "sim"), cwd=tmp_path)
    assert reference.returncode == 0, reference.stderr[-3000:]
    ours = json.loads((tmp_path / "up" / "repertoires.json").read_text())
    theirs = json.loads((tmp_path / "sim" / "repertoires.json").read_text())
    assert [r["run"] for r in ours["runs"]] == [0, 1]
    assert all(sorted(r["agents"]) == ["agent-0", "agent-1"] for r in ours["runs"])
    assert ours == theirs
    # the arbiter journaled each run finished after saving its repertoires: none was
    # completed from the memory files
    assert "no final repertoire" not in up.stderr


# -- a concluded game survives a restart ------------------------------------------------------


def test_a_memory_file_keeps_a_concluded_game_until_it_is_settled(tmp_path: Path) -> None:
    path = tmp_path / "agent-0.msgpack"
    committed, staged = CategoryMemory(), CategoryMemory()
    save_memory(
        path, agent_id="agent-0", run=3, memory=committed, concluded=(GameId(3, 17), staged)
    )
    saved = load_memory(path, agent_id="agent-0")
    assert saved.run == 3 and saved.concluded is not None
    assert saved.concluded[0] == GameId(3, 17)
    save_memory(path, agent_id="agent-0", run=3, memory=committed)
    assert load_memory(path, agent_id="agent-0").concluded is None


# -- stopped early, then resumed --------------------------------------------------------------


@pytest.mark.slow
def test_up_interrupted_then_resumed_equals_simulate(tmp_path: Path) -> None:
    games, seed = 800, 9
    out, reference = tmp_path / "up", tmp_path / "simulate"
    run = ("--games", str(games), "--seed", str(seed), *SMALL)
    up = start_up_until(tmp_path, out, *run, decided=300, within=120, stdout="up.out")
    os.killpg(up.pid, signal.SIGINT)  # Ctrl-C at the terminal reaches the whole group
    assert up.wait(timeout=60) == 130
    # the resume hint that works ends up's summary; nothing says arbiter --resume
    ending = (tmp_path / "up.out").read_text()
    assert ending.rstrip("\n").splitlines()[-1] == f"continue the run with: {RESUME} {out}"
    assert "arbiter --resume" not in (tmp_path / "up.log").read_text()
    summary = _well_formed(out)
    assert summary["complete"] is False and 300 <= int(summary["games_decided"]) < games  # type: ignore[call-overload]

    resumed = _run("up", "--resume", str(out), cwd=tmp_path, timeout=240)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert (
        _run(
            "simulate",
            "--games",
            str(games),
            "--seed",
            str(seed),
            *SMALL,
            "--out",
            str(reference),
            cwd=tmp_path,
        ).returncode
        == 0
    )
    for name in ("games.csv", "metrics.csv", "repertoires.json"):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert _well_formed(out)["complete"] is True


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_killed_arbiter_under_up_leaves_the_folder_rebuilt_from_its_journal(
    tmp_path: Path,
) -> None:
    out = tmp_path / "up"
    up = start_up_until(
        tmp_path, out, "--games", "5000", *SMALL, decided=300, within=120, stdout="up.out"
    )
    arbiter = next(
        int(pid)
        for pid in os.listdir("/proc")
        if pid.isdigit()
        and _cmdline(int(pid))[:1] == [sys.executable]
        and "arbiter" in _cmdline(int(pid))
        and str(out) in _cmdline(int(pid))
    )
    os.kill(arbiter, signal.SIGKILL)
    assert up.wait(timeout=60) != 0
    summary = _well_formed(out)
    assert summary["complete"] is False
    assert f"continue the run with: {RESUME} {out}" in (tmp_path / "up.out").read_text()
    assert "arbiter --resume" not in (tmp_path / "up.log").read_text()


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:
        return []
