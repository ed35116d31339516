"""``up --outside-agent``: the run's agents that up does not start take the places of its
last own ones, the arbiter waits for them by name, and a secured run writes each its
credentials beside the output folder (the run itself: examples/spec_agent's tests)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from imitation_games.app.config import ConfigError, resolve
from imitation_games.app.launch_settings import LaunchSettings
from imitation_games.app.up import UpProcesses


def _plan(tmp_path: Path, outside: tuple[str, ...], *, insecure: bool = True) -> UpProcesses:
    config = resolve(overrides={"agents": 4, "games": 100})
    launch = LaunchSettings(count=2, insecure=insecure, outside_agents=outside)
    scratch = tmp_path / "scratch"
    scratch.mkdir(exist_ok=True)
    return UpProcesses.plan(config, launch, out=tmp_path / "out", scratch=scratch)


def test_outside_agents_replace_ups_last_agents_and_the_arbiter_names_them(tmp_path: Path) -> None:
    population = _plan(tmp_path, ("spec-0",))
    assert population.groups == {"agents-0": ["agent-0", "agent-1"], "agents-1": ["agent-2"]}
    argv = population.arbiter_argv(resume=False)
    named = [argv[i + 1] for i, arg in enumerate(argv) if arg == "--agent-id"]
    assert named == ["agent-0", "agent-1", "agent-2", "spec-0"]


def test_a_secured_run_writes_the_outside_agents_credentials_beside_the_folder(
    tmp_path: Path,
) -> None:
    population = _plan(tmp_path, ("spec-0",), insecure=False)
    assert population.credentials is not None
    beside = tmp_path / "out.spec-0.json5"
    try:
        assert population.credentials.clients["spec-0"] == beside
        user = json.loads(beside.read_text())["transport"]["auth"]["usrpwd"]
        assert user["user"] == "spec-0" and len(user["password"]) >= 16
        assert beside.stat().st_mode & 0o077 == 0  # readable by its owner only
        router = json.loads(population.credentials.router.read_text())
        policies = {p["id"] for p in router["access_control"]["policies"]}
        assert "spec-0" in policies  # an agent's rules, for its own keys only
    finally:
        population.credentials.remove()
    assert not beside.exists()


@pytest.mark.parametrize(
    ("outside", "refusal"),
    [
        (("a", "b", "c", "d"), "names 4 of the 4 agents"),
        (("agent-0",), "agent-0 is a name up gives its own"),
    ],
)
def test_outside_agents_up_cannot_honour_are_refused_in_one_line(
    tmp_path: Path, outside: tuple[str, ...], refusal: str
) -> None:
    with pytest.raises(ConfigError, match=refusal):
        _plan(tmp_path, outside)


def test_the_outside_agents_are_kept_in_launch_json_for_a_resume(tmp_path: Path) -> None:
    LaunchSettings(outside_agents=("spec-0", "spec-1")).save(tmp_path)
    assert LaunchSettings.load(tmp_path).outside_agents == ("spec-0", "spec-1")
    for bad in (("a/b",), ("x", "x"), "spec-0"):
        with pytest.raises(ConfigError):
            LaunchSettings(outside_agents=bad)  # type: ignore[arg-type]
