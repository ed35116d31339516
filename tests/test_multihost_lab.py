"""An experiment across hosts: the router, the world, the agents and the arbiter each on its own
host (a network namespace of :mod:`tests.netns`), over TLS, with a user and password per process
and the router's access control, configured by ``deploy/make_lab_configs.py`` exactly as the
guide (deploy/README.md) tells a lab to do it.

Network rule: the processes talk only over the lab's private bridge (10.200.0.0/24, inside
namespaces this test makes and deletes) and loopback; multicast scouting is off in every config.
"""

from __future__ import annotations

import json
import secrets
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy import make_lab_configs as make_lab
from tests import netns
from tests.processes import CLI

ROOT = Path(__file__).resolve().parents[1]
PORT = 7447  # inside the lab's own namespaces: nothing else can hold it

pytestmark = pytest.mark.slow


#: run on a lab host: try the observer's config spoilt two ways, then as it is
PROBE = """
import json, sys, threading
import zenoh
from imitation_games.transport.connection import Connection

path, prefix = sys.argv[1], sys.argv[2]
lines = [line for line in open(path).read().splitlines() if not line.startswith("//")]
good = json.loads("\\n".join(lines))
result = {}

def attempt(name, config):
    try:
        zenoh.open(zenoh.Config.from_json5(json.dumps(config))).close()
        result[name] = "opened"
    except zenoh.ZError:
        result[name] = "refused"

wrong = json.loads(json.dumps(good))
wrong["transport"]["auth"]["usrpwd"]["password"] = "wrong"
attempt("wrong-password", wrong)
plain = json.loads(json.dumps(good))
plain["connect"]["endpoints"] = [e.replace("tls/", "tcp/") for e in plain["connect"]["endpoints"]]
attempt("plain-tcp", plain)
seen, changed = set(), threading.Condition()

def on_token(sample):
    with changed:
        seen.add(str(sample.key_expr))
        changed.notify_all()

with Connection(mode="client", config_file=path, prefix=prefix).open() as session:
    follow = session.liveliness().declare_subscriber(f"{prefix}/alive/**", on_token, history=True)
    with changed:
        changed.wait_for(lambda: len(seen) >= 4, timeout=20)
    follow.undeclare()
result["observer"] = sorted(seen)
print(json.dumps(result))
"""


@pytest.fixture
def lab() -> Iterator[netns.Lab]:
    reason = netns.unavailable_reason()
    if reason is not None:
        pytest.skip(f"cannot make network namespaces as test hosts: {reason}")
    if shutil.which("openssl") is None:
        pytest.skip("the openssl command, which makes the test certificates, is not installed")
    made = netns.Lab(["router", "world", "agents", "arbiter"])
    with made:
        yield made
    assert made.leftovers() == [], "the lab's namespaces outlived it"


def _without_variance(metrics: Path) -> list[list[str]]:
    rows = [line.split(",") for line in metrics.read_text().splitlines()]
    drop = rows[0].index("category_variance")
    return [row[:drop] + row[drop + 1 :] for row in rows]


def _logs(folder: Path) -> str:
    return "\n".join(
        f"--- {path.name}\n{path.read_text(errors='replace')[-3000:]}"
        for path in sorted(folder.glob("*.log"))
    )


def test_experiment_across_four_hosts_over_tls_with_users_and_acl(
    lab: netns.Lab, tmp_path: Path
) -> None:
    prefix = f"mh{secrets.token_hex(3)}"
    agents = make_lab.agent_names(3)
    configs = tmp_path / "lab"
    logs = tmp_path / "logs"
    logs.mkdir()
    make_lab.make_lab(
        configs,
        router=f"tls/{lab.address('router')}:{PORT}",
        prefix=prefix,
        agents=agents,
        worlds=["world-0"],
        groups={"agent-host": agents},  # one process serves the three agents, one user
    )
    experiment = ["--games", "200", "--baseline-games", "20", "--seed", "11"]

    def start(host: str, name: str, argv: list[str]) -> subprocess.Popen[bytes]:
        return lab.popen(host, [*CLI, *argv], name=name, log=logs / f"{name}.log", cwd=ROOT)

    router = start("router", "router", ["router", "--zenoh-config", str(configs / "router.json5")])
    lab.wait_listening("router", PORT, process=router)
    joined = ["--prefix", prefix, "--zenoh-config"]
    # The world reads the experiment's seed from its own configuration.
    (tmp_path / "world.toml").write_text("seed = 11\n")
    world_argv = ["world", "--id", "world-0", "--config", str(tmp_path / "world.toml"), *joined]
    start("world", "world", [*world_argv, str(configs / "world-0.json5")])
    ids = [arg for agent in agents for arg in ("--id", agent)]
    start("agents", "agents", ["agent", *ids, *joined, str(configs / "agent-host.json5")])
    out = tmp_path / "run"
    arbiter = start(
        "arbiter",
        "arbiter",
        [
            "arbiter",
            "--agents",
            "3",
            *experiment,
            "--out",
            str(out),
            "--join-timeout",
            "120",
            *joined,
            str(configs / "arbiter.json5"),
        ],
    )
    try:
        code = arbiter.wait(timeout=200)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the arbiter did not finish in time\n{_logs(logs)}")
    assert code == 0, _logs(logs)

    # The world and the agents reached the router from their own hosts, over its TLS port,
    # and the router listens on its lab address only.
    sockets = lab.tcp_sockets("router")
    listening = {(s[0], s[1]) for s in sockets if s[4] == "LISTEN"}
    assert listening == {(lab.address("router"), PORT)}, sockets
    peers = {s[2] for s in sockets if s[1] == PORT and s[4] == "ESTABLISHED"}
    assert {lab.address("world"), lab.address("agents")} <= peers, sockets

    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True
    assert summary["mode"] == "distributed"
    assert summary["voided_games"] == 0
    games = (out / "games.csv").read_text().splitlines()
    assert len(games) == 1 + 200

    # The same experiment played in one process without Zenoh gives the same games and
    # measures: security changed nothing of the experiment.
    reference = tmp_path / "simulate"
    done = subprocess.run(
        [*CLI, "simulate", "--agents", "3", *experiment, "--out", str(reference)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert (reference / "games.csv").read_text().splitlines() == games
    # Success and categories per window too; the category variance is left out: the arbiter
    # may sample repertoires after the next game began (a known race, xfailed in
    # tests/test_zenoh_equivalence.py), which is no matter of this test.
    assert _without_variance(reference / "metrics.csv") == _without_variance(out / "metrics.csv")

    # From another host, across the bridge: a session with a wrong password or over plain TCP
    # is refused; the observer's own config joins and sees the world and the agents.
    done = lab.run(
        "arbiter",
        [sys.executable, "-c", PROBE, str(configs / "observer.json5"), prefix],
        cwd=ROOT,
        timeout=60,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {
        "wrong-password": "refused",
        "plain-tcp": "refused",
        "observer": sorted(
            [f"{prefix}/alive/agent/{a}" for a in agents] + [f"{prefix}/alive/world/world-0"]
        ),
    }

    codes = lab.stop_all()
    assert all(c == 0 for c in codes.values()), (codes, _logs(logs))
