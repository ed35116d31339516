"""``imitation up`` is locked by default: only the processes it started can join its router.

An outsider on this machine, with no credentials, with another run's credentials, or with the
run's own read-only observer credential, tries what an attacker would (reset an agent, grant a
lease and move the arm, abort a game, publish results) while the run goes on; nothing gets
through, and the attacked run writes the same games.csv as ``simulate``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from imitation_games.app.security import make_run_credentials
from imitation_games.arbiter.game import new_lease
from imitation_games.protocol.codec import encode
from imitation_games.protocol.errors import PeerGone
from imitation_games.protocol.keys import Keys
from imitation_games.protocol.messages import GameId
from imitation_games.protocol.wire import game_id_to_wire, lease_to_wire
from imitation_games.transport.connection import Connection
from imitation_games.transport.rpc import call
from tests.processes import CLI, journal_games

ROOT = Path(__file__).resolve().parent.parent
PREFIX = "locked"
#: a query the router refuses gets no reply at once; one that reached a participant would be
#: answered well within this
REFUSED_WITHIN = 2.0


def _session(config: dict[str, Any], tmp: Path) -> zenoh.Session:
    path = tmp / f"attacker-{time.monotonic_ns()}.json5"
    path.write_text(json.dumps(config))
    return Connection(mode="client", config_file=path, prefix=PREFIX).open()


def _refused(session: zenoh.Session, key: str, body: dict[str, Any]) -> None:
    began = time.monotonic()
    with pytest.raises(PeerGone):
        call(session, key, body, timeout=REFUSED_WITHIN)
    assert time.monotonic() - began <= REFUSED_WITHIN + 1


def _attacks(session: zenoh.Session, keys: Keys) -> None:
    """Every operation an outsider would try; each must get no answer at all."""
    lease = new_lease(
        world_id="world-0", game=GameId(0, 999), agents=("agent-0", "agent-1"), duration=5
    )
    action = np.array([[0.18, 0.0, 0.2], [0.2, 0.05, 0.2]])
    for agent in ("agent-0", "agent-1"):
        _refused(session, keys.agent(agent, "reset"), {"run": 0})
        _refused(session, keys.agent(agent, "abort"), {"id": game_id_to_wire(GameId(0, 1))})
        _refused(session, keys.agent(agent, "status"), {})
    _refused(session, keys.world("world-0", "grant"), {"lease": lease_to_wire(lease)})
    # a batch of games granted to the world process, a step asked of an agent host, and the
    # world process's executions for a step: the arbiter's, the world's and the agents' alone
    _refused(
        session,
        keys.lane("world-0", "play"),
        {"run_seed": 1, "variant": "imitator-learns", "space": "cartesian", "games": []},
    )
    _refused(session, keys.agent("agent-0", "step"), {"items": []})
    _refused(session, keys.arms("world-0", "execute"), {"executions": []})
    _refused(session, keys.world("world-0", "revoke"), {})
    _refused(
        session,
        keys.world("world-0", "execute"),
        {"action": action, "space": "cartesian", "lease": lease.token, "performer": "agent-0"},
    )


@pytest.mark.slow
def test_an_outsider_cannot_touch_a_running_up(tmp_path: Path) -> None:
    # the experiment, the same under up and simulate
    experiment = ["--games", "1200", "--seed", "21", "--baseline-games", "10"]
    out = tmp_path / "run"
    log = (tmp_path / "up.log").open("w")
    up = subprocess.Popen(
        [*CLI, "up", *experiment, "--prefix", PREFIX, "--out", str(out)],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=log,
    )
    try:
        observer_file = tmp_path / "run.observer.json5"
        deadline = time.monotonic() + 120
        while journal_games(out) < 50:
            assert up.poll() is None and time.monotonic() < deadline, (
                tmp_path / "up.log"
            ).read_text()
            time.sleep(0.05)
        assert observer_file.exists() and observer_file.stat().st_mode & 0o077 == 0
        observer = json.loads(observer_file.read_text())
        endpoint = observer["connect"]["endpoints"][0]
        assert endpoint.startswith("tcp/127.0.0.1:")
        keys = Keys(PREFIX)

        # No credentials, and another run's credentials: no session at all.
        anonymous = {
            "mode": "client",
            "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}},
        }
        with pytest.raises(zenoh.ZError):
            _session(anonymous, tmp_path).close()
        other = make_run_credentials(
            out=tmp_path / "other",
            endpoint=endpoint,
            prefix=PREFIX,
            worlds=["world-0"],
            agent_groups={"agents-0": ["agent-0"], "agents-1": ["agent-1"]},
            lease_ms=1000,
        )
        try:
            for name in ("arbiter", "world-0", "agents-0", "launcher"):
                with pytest.raises(zenoh.ZError):
                    _session(json.loads(other.clients[name].read_text()), tmp_path).close()
        finally:
            other.remove()

        # The observer: a session that may follow the results and nothing else.
        watcher, forger = _session(observer, tmp_path), _session(observer, tmp_path)
        try:
            heard: list[bytes] = []
            subscriber = watcher.declare_subscriber(
                f"{PREFIX}/results/**", lambda s: heard.append(s.payload.to_bytes())
            )
            _attacks(forger, keys)
            forged = encode({"event": "forged"})
            forger.put(keys.events, forged)
            forger.put(keys.windows, forged)
            deadline = time.monotonic() + 60
            while not heard and time.monotonic() < deadline:
                time.sleep(0.05)  # the arbiter publishes a window every 100 games
            assert heard, "the observer never heard the arbiter"
            assert forged not in heard
            subscriber.undeclare()
        finally:
            watcher.close()
            forger.close()
        assert up.wait(timeout=240) == 0, (tmp_path / "up.log").read_text()[-3000:]
    finally:
        if up.poll() is None:
            up.kill()
    assert not observer_file.exists(), "the run's credentials outlived it"
    reference = tmp_path / "simulate"
    done = subprocess.run(
        [*CLI, "simulate", *experiment, "--out", str(reference)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert (out / "games.csv").read_bytes() == (reference / "games.csv").read_bytes()
    assert (out / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()


def test_credentials_a_killed_run_left_are_swept_at_the_next_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import tempfile

    from imitation_games.app.security import CREDENTIALS_PREFIX, sweep_stale

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    stale = tmp_path / f"{CREDENTIALS_PREFIX}{gone.pid}-abc"
    live = tmp_path / f"{CREDENTIALS_PREFIX}{os.getpid()}-def"
    other = tmp_path / f"{CREDENTIALS_PREFIX}notapid"
    for folder in (stale, live, other):
        folder.mkdir()
        (folder / "credentials.txt").write_text("arbiter:secret\n")
    sweep_stale(CREDENTIALS_PREFIX)
    assert not stale.exists() and live.exists() and other.exists()
