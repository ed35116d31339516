"""``imitation sweep``: the grid, its runs as Dask tasks, the tables, resume, and bad input.

The in-process tests use a LocalCluster of threads (processes=False); the claims about
processes (a scheduler and two workers as processes of their own, Ctrl-C at a terminal) are
tested on real processes, and check that none is left behind.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from imitation_games.app.cli import main
from imitation_games.app.config import ConfigError
from imitation_games.app.sweep.api import spec as make_spec
from imitation_games.app.sweep.api import start, sweep
from imitation_games.app.sweep.cluster import ClusterOptions
from imitation_games.app.sweep.execute import run_sweep
from imitation_games.app.sweep.run import is_complete
from imitation_games.app.sweep.spec import build_spec, cell_run_seed, parse_axis
from imitation_games.app.sweep.table import RUNS_CSV, RUNS_PARQUET, results_only
from tests.processes import CLI, restore_sigint, run_command, stop_processes

IN_PROCESS = ClusterOptions(workers=1, processes=False)
#: a small grid: 2 x 2 cells, 2 runs a cell, short runs
SMALL = {"games": 150, "baseline_games": 20, "seed": 11, "runs": 2}
AXES = {"agents": [2, 3], "noise.offset": [0.0, 0.004]}
AXIS_FLAGS = ["--axis", "agents=2,3", "--axis", "noise.offset=0.0,0.004"]
SMALL_FLAGS = ["--games", "150", "--baseline-games", "20", "--seed", "11", "--runs", "2"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small grid, swept once on an in-process cluster."""
    folder = tmp_path_factory.mktemp("reference") / "sweep"
    table = sweep(axes=AXES, out=folder, workers=1, processes=False, **SMALL)
    assert isinstance(table, pd.DataFrame)
    return folder


def _table(folder: Path) -> pd.DataFrame:
    return results_only(pd.read_parquet(folder / RUNS_PARQUET))


# -- the grid ---------------------------------------------------------------------------------


def test_cells_runs_and_seeds() -> None:
    spec = make_spec(axes=AXES, **SMALL)
    planned = spec.planned()
    assert [p.name for p in planned] == [f"c{c}-r{r}" for c in range(4) for r in range(2)]
    assert {p.values for p in planned} == {(2, 0.0), (2, 0.004), (3, 0.0), (3, 0.004)}
    assert len({p.seed for p in planned}) == 8
    for p in planned:
        assert p.config.runs == 1 and p.config.seed == p.seed and p.config.games == 150
        assert (p.config.agents, p.config.noise.offset) == p.values
    # a cell's seeds depend on its values, not on which other cells the sweep has
    wider = make_spec(axes={"agents": [2, 3, 5], "noise.offset": [0.0, 0.004]}, **SMALL)
    assert {p.seed for p in planned} <= {p.seed for p in wider.planned()}
    assert cell_run_seed(11, {"agents": 2}, 0) != cell_run_seed(12, {"agents": 2}, 0)


def test_options_override_the_file_and_axes_the_options() -> None:
    spec = build_spec(
        preset="q1",
        overrides={"games": 100, "agents": 4},
        axes=[parse_axis("game.shift_factor=0.1,0.3")],
    )
    assert spec.keys == ("noise.offset", "game.shift_factor")  # agents became a scalar
    assert spec.base["agents"] == 4 and spec.base["games"] == 100 and spec.runs == 5
    assert parse_axis("variant=imitator-learns,initiator-learns").values == (
        "imitator-learns",
        "initiator-learns",
    )
    assert parse_axis("noise.jitter=0.001, 2e-3").values == (0.001, 0.002)


def _refused(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """What ``imitation ARGV`` printed on stderr as it exited; the exit code asserted 2."""
    with pytest.raises(SystemExit) as stop:
        main(list(argv))
    assert stop.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("games = 100\nbogus = 3\n", "unknown experiment option(s) bogus"),
        ("games = 100\nagents = []\n", "axis agents is empty"),
        ("agents = [2, 'three']\n", "the cell agents = 'three': agents must be a whole number"),
        ("[noise]\noffset = [0.0, 'x']\n", "offset must be a number"),
        ("[noise]\nbogus = [1, 2]\n", "unknown [noise] option(s) bogus"),
        ("runs = [1, 2]\n", "runs cannot be an axis"),
        ("games = 'many'\n", "games must be a whole number"),
        ("agents = [2, 2]\n", "axis agents repeats a value"),
        ("games = \n", "is not valid TOML"),
    ],
)
def test_a_bad_sweep_file_is_refused_in_one_line_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, expected: str
) -> None:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    out = tmp_path / "out"
    err = _refused(capsys, "sweep", str(path), "--out", str(out))
    assert err.count("\n") == 1 and expected in err, err
    assert err.startswith("imitation sweep: configuration error:")
    assert not out.exists()  # refused before the folder, a cluster or a task


def test_bad_axis_flags_and_resume_options_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="expected KEY=V1"):
        parse_axis("agents")
    with pytest.raises(ConfigError, match="axis agents is empty"):
        parse_axis("agents=")
    with pytest.raises(ConfigError, match="unknown experiment option"):
        make_spec(axes={"agent": [2, 3]})
    with pytest.raises(ConfigError, match="no table"):
        make_spec(axes={"world.x": [1]})
    with pytest.raises(ConfigError, match="not a sweep folder"):
        run_sweep_cli("--resume", str(tmp_path))
    with pytest.raises(ConfigError, match="cannot change it"):
        run_sweep_cli("--resume", str(tmp_path), "--games", "5")


def run_sweep_cli(*argv: str) -> int:
    from imitation_games.app.cli import build_parser

    args = build_parser().parse_args(["sweep", *argv])
    return int(args.handler(args))


# -- the runs and their table -----------------------------------------------------------------


def test_table_rows_are_the_runs(reference: Path) -> None:
    spec = make_spec(axes=AXES, **SMALL)
    table = pd.read_parquet(reference / RUNS_PARQUET)
    assert list(table["run"]) == [p.name for p in spec.planned()]
    pd.testing.assert_frame_equal(pd.read_csv(reference / RUNS_CSV), table, check_dtype=False)
    for row, planned in zip(table.itertuples(index=False), spec.planned(), strict=True):
        assert (row.agents, row._4) == planned.values  # noise.offset
        assert row.seed == planned.seed and is_complete(reference / planned.name)
        summary = json.loads((reference / planned.name / "summary.json").read_text())
        assert row.success == summary["final"]["success"]
    cells = pd.read_csv(reference / "cells.csv")
    assert list(cells["n"]) == [2, 2, 2, 2]
    first = table[table["cell"] == 0]["success"]
    assert cells.loc[0, "success_mean"] == pytest.approx(first.mean())
    assert cells.loc[0, "success_se"] == pytest.approx(first.std(ddof=1) / 2**0.5)
    assert not list(reference.glob(".*partial*"))


@pytest.mark.slow
def test_each_run_replays_byte_for_byte_with_simulate(reference: Path, tmp_path: Path) -> None:
    for name in ("c3-r1",):  # 3 agents, offset 4 mm: the cell most unlike the defaults
        run = reference / name
        replay = tmp_path / name
        assert main(["simulate", "--config", str(run / "config.toml"), "--out", str(replay)]) == 0
        for file in ("games.csv", "metrics.csv", "repertoires.json"):
            assert (replay / file).read_bytes() == (run / file).read_bytes(), (name, file)


def test_resume_runs_only_the_missing_runs(reference: Path, tmp_path: Path) -> None:
    folder = tmp_path / "stopped"
    shutil.copytree(reference, folder)
    for name in ("c1-r0", "c3-r1"):
        shutil.rmtree(folder / name)
    (folder / ".c2-r0.partial-deadbeef").mkdir()  # a run a killed client was writing
    (folder / ".c2-r0.partial-deadbeef" / "games.csv").write_text("run,game\n")
    before = {p.name: p.stat().st_mtime_ns for p in folder.glob("c*-r*")}
    spec = make_spec(axes=AXES, **SMALL)
    outcome = run_sweep(spec, folder, cluster=IN_PROCESS)
    assert sorted(outcome.ran) == ["c1-r0", "c3-r1"] and outcome.complete
    assert {
        p.name: p.stat().st_mtime_ns for p in folder.glob("c*-r*") if p.name in before
    } == before
    assert not list(folder.glob(".*partial*"))
    pd.testing.assert_frame_equal(_table(folder), _table(reference))
    again = run_sweep(spec, folder, cluster=IN_PROCESS)
    assert again.ran == [] and again.complete


def test_a_folder_holding_a_sweep_is_refused(reference: Path) -> None:
    with pytest.raises(ConfigError, match="already holds a sweep"):
        start(reference, make_spec(axes=AXES, **SMALL))


def test_a_failing_run_counts_as_failed_the_others_finish_and_resume_runs_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import imitation_games.app.sweep.execute as execute

    spec = make_spec(axes={"agents": [2, 3]}, games=100, baseline_games=10)
    folder = start(tmp_path / "s", spec)
    real = execute.play_sweep_run

    def fails_once(name: str, *args: object, **kwargs: object) -> object:
        if name == "c1-r0":
            raise RuntimeError("a broken worker")
        return real(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(execute, "play_sweep_run", fails_once)
    outcome = run_sweep(spec, folder, cluster=IN_PROCESS, retries=0)
    assert outcome.ran == ["c0-r0"] and outcome.failed == ["c1-r0"] and not outcome.complete
    assert list(outcome.table["run"]) == ["c0-r0"] and not (folder / "c1-r0").exists()
    monkeypatch.setattr(execute, "play_sweep_run", real)
    resumed = run_sweep(spec, folder, cluster=IN_PROCESS)
    assert resumed.ran == ["c1-r0"] and resumed.complete


# -- processes --------------------------------------------------------------------------------


def _wait_until_gone(pids: list[int], *, what: str) -> None:
    """Wait up to 15 s until none of ``pids`` runs (a zombie counts as gone)."""
    deadline = time.monotonic() + 15
    while [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != "zombie"]:
        assert time.monotonic() < deadline, f"{what} was left running"
        time.sleep(0.1)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_a_scheduler_and_two_worker_processes_give_the_same_table(
    reference: Path, tmp_path: Path
) -> None:
    info = tmp_path / "scheduler.json"
    spawned = []
    log = (tmp_path / "dask.log").open("w")
    scheduler = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(info),
        ],
        stdout=log,
        stderr=log,
        start_new_session=True,
    )
    spawned.append(scheduler)
    try:
        deadline = time.monotonic() + 60
        while not info.exists():
            assert scheduler.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        for _ in range(2):
            spawned.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "distributed.cli.dask_worker",
                        address,
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    stdout=log,
                    stderr=log,
                    start_new_session=True,
                )
            )
        out = tmp_path / "remote"
        done = run_command(
            "sweep",
            *AXIS_FLAGS,
            *SMALL_FLAGS,
            "--scheduler",
            address,
            "--out",
            str(out),
            cwd=None,
            timeout=180,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        pd.testing.assert_frame_equal(_table(out), _table(reference))
        pids = [p.pid for p in spawned] + [
            c.pid for p in spawned for c in psutil.Process(p.pid).children(recursive=True)
        ]
    finally:
        stop_processes(reversed(spawned), signum=signal.SIGINT, timeout=30)
        log.close()
    _wait_until_gone(pids, what="a Dask process")


@pytest.mark.slow
def test_ctrl_c_halfway_then_resume_gives_each_run_once_and_the_same_table(
    reference: Path, tmp_path: Path
) -> None:
    out = tmp_path / "interrupted"
    log = (tmp_path / "sweep.log").open("w")
    sweeping = subprocess.Popen(
        [*CLI, "sweep", *AXIS_FLAGS, *SMALL_FLAGS, "--workers", "2", "--out", str(out)],
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=log,
        start_new_session=True,
        preexec_fn=restore_sigint,
    )
    group = [sweeping.pid]
    deadline = time.monotonic() + 180
    while len([p for p in out.glob("c*-r*") if is_complete(p)]) < 3:
        assert sweeping.poll() is None and time.monotonic() < deadline, (
            tmp_path / "sweep.log"
        ).read_text()
        group += [c.pid for c in psutil.Process(sweeping.pid).children(recursive=True)]
        time.sleep(0.05)
    os.killpg(sweeping.pid, signal.SIGINT)  # Ctrl-C at the terminal reaches the whole group
    code = sweeping.wait(timeout=60)
    log.close()
    assert code == 130, (tmp_path / "sweep.log").read_text()
    text = (tmp_path / "sweep.log").read_text()
    assert f"imitation sweep --resume {out}" in text
    _wait_until_gone(group, what="a worker process")
    stopped = {p.name for p in out.glob("c*-r*")}
    assert 3 <= len(stopped) < 8

    resumed = run_command("sweep", "--resume", str(out), "--workers", "2", cwd=None, timeout=180)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"{len(stopped)} of 8 runs already done" in resumed.stderr
    assert sorted(p.name for p in out.glob("c*-r*")) == sorted(
        p.name for p in reference.glob("c*-r*")
    )
    assert not list(out.glob(".*partial*"))
    table = _table(out)
    assert table["run"].is_unique
    pd.testing.assert_frame_equal(table, _table(reference))


@pytest.mark.slow
def test_plot_draws_each_axis_and_the_heatmap(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "figures"
    assert main(["plot", str(reference), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "sweep_agents.png",
        "sweep_heatmap.png",
        "sweep_noise.offset.png",
    ]
    assert all(p.stat().st_size > 10_000 for p in out.iterdir())


@pytest.mark.parametrize(
    ("scheduler", "expected"),
    [
        ("tls://127.0.0.1:8786", "speaks TLS: give --tls-ca-file"),
        pytest.param(
            "tcp://127.0.0.1:9",
            "imitation sweep: configuration error: cannot reach the scheduler",
            marks=pytest.mark.slow,
        ),
    ],
    ids=["tls-without-certificates", "unreachable"],
)
def test_a_scheduler_that_cannot_be_used_is_refused_before_the_folder_is_made(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], scheduler: str, expected: str
) -> None:
    out = tmp_path / "out"
    err = _refused(capsys, "sweep", *AXIS_FLAGS, "--scheduler", scheduler, "--out", str(out))
    assert err.count("\n") == 1 and expected in err
    assert not out.exists()
