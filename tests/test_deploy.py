"""The shipped Zenoh configs load, name their endpoints and keep multicast scouting off; the
deploy guide's commands serve the agents its arbiter waits for."""

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from imitation_games.app.net import free_loopback_port, wait_for_port
from imitation_games.transport.connection import Connection
from tests.processes import stop_processes

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"


@pytest.mark.parametrize(("name", "mode"), [("router.json5", "router"), ("client.json5", "client")])
def test_deploy_configs_load_with_scouting_off(name: str, mode: str) -> None:
    config = Connection(mode=mode, config_file=DEPLOY / name).zenoh_config()
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("mode")) == mode
    endpoints = "listen/endpoints" if mode == "router" else "connect/endpoints"
    assert json.loads(config.get_json(endpoints)) == ["tcp/127.0.0.1:7447"]


def test_built_configs_never_enable_multicast() -> None:
    for mode in ("client", "peer", "router"):
        config = Connection(mode=mode).zenoh_config()
        assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert isinstance(zenoh.Config(), zenoh.Config)


def _guide_tables() -> list[list[list[str]]]:
    """The command tables of deploy/README.md: each a list of ``imitation`` commands' argv,
    expanded by bash as a user's shell would (``$(...)`` loops included)."""
    text = (DEPLOY / "README.md").read_text()
    tables = []
    for block in re.split(r"\n(?=\| machine \| command \|)", text)[1:]:
        rows = re.findall(r"^\| [\w-]+ \| `imitation ([^`]+)` \|$", block.split("\n\n")[0], re.M)
        argvs = []
        for row in rows:
            done = subprocess.run(
                ["bash", "-c", f"printf '%s\\n' {row}"], capture_output=True, text=True, check=True
            )
            argvs.append(done.stdout.splitlines())
        tables.append(argvs)
    return tables


def test_the_guide_serves_exactly_the_agents_the_arbiter_waits_for(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from imitation_games.app.cli import build_parser
    from imitation_games.app.commands.agent import agent_ids_from_args
    from imitation_games.app.options import experiment_from_args
    from imitation_games.app.population import agent_ids

    guide = (DEPLOY / "README.md").read_text()
    (experiment,) = re.findall(r"```toml\n(.*?)```", guide, re.S)  # the guide's exp1.toml
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exp1.toml").write_text(experiment)
    parser = build_parser()
    tables = _guide_tables()
    assert len(tables) == 2, "the plain and the secured lab's tables"
    for table in tables:
        commands: dict[str, list] = {argv[0]: [] for argv in table}
        for argv in table:
            commands[argv[0]].append(parser.parse_args(argv))
        assert set(commands) == {"router", "world", "agent", "arbiter"}
        (arbiter,) = commands["arbiter"]
        awaited = agent_ids(experiment_from_args(arbiter).agents)
        served = []
        for args in commands["agent"]:
            population = args.population or experiment_from_args(args).agents
            served += agent_ids_from_args(args, population=population)
        assert sorted(served) == awaited and len(set(served)) == len(served)
        # Every process of the experiment reads the same experiment file.
        for command in ("world", "agent", "arbiter"):
            assert all(args.config == Path("exp1.toml") for args in commands[command])


needs_openssl = pytest.mark.skipif(
    shutil.which("openssl") is None, reason="the openssl command makes the test certificates"
)


def _generator_argv() -> list[str]:
    """The guide's command that generates a secured lab, as a shell splits it."""
    text = (DEPLOY / "README.md").read_text()
    (command,) = re.findall(r"```\n(python -m deploy\.make_lab_configs .*?)```", text, re.S)
    return shlex.split(command.replace("\\\n", " "))


def _generate(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run the generator as the guide does (with this venv's python, from the checkout's
    root), its output folder (the first argument) under ``cwd``."""
    assert argv[:3] == ["python", "-m", "deploy.make_lab_configs"]
    return subprocess.run(
        [sys.executable, "-m", "deploy.make_lab_configs", str(cwd / argv[3]), *argv[4:]],
        cwd=DEPLOY.parent,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )


def _generated_commands(folder: Path) -> list[str]:
    """The command lines of a generated COMMANDS.txt (its comments left out)."""
    lines = (folder / "COMMANDS.txt").read_text().splitlines()
    return [line for line in lines if line.startswith("imitation ")]


@needs_openssl
def test_the_guide_says_what_the_generated_commands_say(tmp_path: Path) -> None:
    argv = _generator_argv()
    _generate(argv, tmp_path)
    folder = tmp_path / argv[3]
    generated = _generated_commands(folder)
    guide = [" ".join(["imitation", *row]) for row in _guide_tables()[1]]
    assert guide == generated
    assert all("--memory-dir" in line for line in generated if line.startswith("imitation agent"))
    # every file the generator writes is in the guide's table of files
    text = (DEPLOY / "README.md").read_text()
    for path in folder.iterdir():
        name = path.name + ("/" if path.is_dir() else "")
        assert f"`{name}`" in text, f"the guide's table of generated files lacks {name}"
    header = (folder / "COMMANDS.txt").read_text().split("\nimitation ")[0]
    assert "activate" in header and "Between two experiments" in header


@pytest.mark.slow
@needs_openssl
def test_the_generated_commands_run_an_experiment_on_loopback(tmp_path: Path) -> None:
    """COMMANDS.txt run line by line as written, in the lab folder, with the venv on the PATH
    (what the guide's activation gives): the experiment completes, the agents save their
    memories, and the router logs the endpoint it listens on."""
    port = free_loopback_port()
    prefix = f"cmd{os.getpid()}"
    _generate(
        [
            "python",
            "-m",
            "deploy.make_lab_configs",
            "lab",
            "--router",
            f"tls/127.0.0.1:{port}",
            "--prefix",
            prefix,
            "--agents",
            "4",
            "--agents-per-user",
            "2",
            "--experiment",
            "exp.toml",
        ],
        tmp_path,
    )
    lab = tmp_path / "lab"
    (lab / "exp.toml").write_text("agents = 4\ngames = 60\nbaseline_games = 10\nseed = 5\n")
    environment = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "VIRTUAL_ENV": sys.prefix,
    }
    started: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for n, line in enumerate(_generated_commands(lab)):
            name = f"{n}-{line.split()[1]}"
            started[name] = subprocess.Popen(
                ["bash", "-c", f"exec {line}"],
                cwd=lab,
                env=environment,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=(tmp_path / f"{name}.log").open("w"),
            )
            if line.startswith("imitation router"):
                wait_for_port(port, timeout=60, process=started[name])
        (arbiter,) = [p for name, p in started.items() if name.endswith("arbiter")]
        assert arbiter.wait(timeout=200) == 0, _logs(tmp_path)
    finally:
        stop_processes(started.values(), timeout=30)
    summary = json.loads((lab / "runs" / prefix / "summary.json").read_text())
    assert summary["complete"] is True and summary["voided_games"] == 0
    saved = {p.name for p in (lab / f"memory-{prefix}").iterdir()}
    assert {f"agent-{i}.msgpack" for i in range(4)} <= saved, saved  # (and kept snapshots)
    router_log = (tmp_path / "0-router.log").read_text()
    assert f"router listening on tls/127.0.0.1:{port}" in router_log, router_log


def _logs(folder: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(folder.glob("*.log")))
