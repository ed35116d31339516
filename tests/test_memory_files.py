"""Memory files are checked on load like a wire message: a bad file is refused in one line
naming the file and the problem, and left as it is."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imitation_games.agents.category import ActionCategory
from imitation_games.agents.memory import CategoryMemory
from imitation_games.agents.persistence import (
    MemoryFileError,
    PackedCategories,
    load_memory,
    save_memory,
)
from imitation_games.core.types import action_shape
from imitation_games.protocol.codec import encode
from tests.processes import run_command

ROOT = Path(__file__).resolve().parent.parent
ACTION = np.array([[0.15, 0.0, 0.2], [0.2, 0.05, 0.18]])
OBSERVATION = np.linspace(ACTION[0], ACTION[1], 12)


def _category(**changes: Any) -> dict[str, Any]:
    item = {"id": 0, "action": ACTION, "observation": OBSERVATION, "usage": 4, "success": 3}
    item.update(changes)
    return item


def _body(categories: list[Any], **changes: Any) -> dict[str, Any]:
    body = {"agent": "agent-0", "run": 0, "next_id": 10, "categories": categories}
    body.update(changes)
    return body


BAD_FILES = {
    "a NaN action": (_body([_category(action=np.array([[np.nan, 0, 0], [0, 0, 0]]))]), "NaN"),
    "an action of shape (7, 1)": (_body([_category(action=np.zeros((7, 1)))]), "shape"),
    "run -1": (_body([_category()], run=-1), "run is -1"),
    "usage -5": (_body([_category(usage=-5, success=0)]), "usage is -5"),
    "success above usage": (_body([_category(usage=2, success=3)]), "more than its usage"),
    "categories [1, 2, 3]": (_body([1, 2, 3]), "not a category"),
    "repeated ids": (_body([_category(), _category()]), "unique"),
    "next_id not above the ids": (_body([_category(id=12)]), "next_id"),
    "an observation of width 2": (_body([_category(observation=np.zeros((5, 2)))]), "shape"),
    "an infinite observation": (
        _body([_category(observation=np.full((5, 3), np.inf))]),
        "NaN or infinite",
    ),
    "mixed action shapes": (
        _body([_category(), _category(id=1, action=np.zeros((2, 6)))]),
        "different shapes",
    ),
    "another agent's memory": (_body([_category()], agent="agent-9"), "agent-9"),
    "not msgpack": (b"this is not a memory file", "not a valid memory file"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_a_bad_memory_file_is_refused_naming_the_file(tmp_path: Path, case: str) -> None:
    body, problem = BAD_FILES[case]
    path = tmp_path / "agent-0.msgpack"
    data = body if isinstance(body, bytes) else encode(body)
    path.write_bytes(data)
    with pytest.raises(MemoryFileError, match=problem) as refused:
        load_memory(path, agent_id="agent-0", action_shape=(2, 3))
    assert str(path) in str(refused.value) and "\n" not in str(refused.value)
    assert path.read_bytes() == data  # left as it is


def test_a_memory_of_the_other_action_space_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "agent-0.msgpack"
    path.write_bytes(encode(_body([_category()])))
    load_memory(path, agent_id="agent-0", action_shape=(2, 3))
    with pytest.raises(MemoryFileError, match=r"this experiment's have \(2, 6\)"):
        load_memory(path, agent_id="agent-0", action_shape=(2, 6))


def test_a_saved_memory_loads_back(tmp_path: Path) -> None:
    path = tmp_path / "agent-0.msgpack"
    memory = CategoryMemory(
        [ActionCategory(id=3, action=ACTION, observation=OBSERVATION, usage=5, successes=1)],
        next_id=4,
    )
    save_memory(path, agent_id="agent-0", run=2, memory=memory)
    saved = load_memory(path, agent_id="agent-0", action_shape=(2, 3))
    assert saved.run == 2 and [c.id for c in saved.memory] == [3] and saved.memory.next_id == 4


@pytest.mark.parametrize("case", ["usage -5", "categories [1, 2, 3]", "a NaN action"])
@pytest.mark.slow
def test_the_agent_command_refuses_a_bad_file_in_one_line(tmp_path: Path, case: str) -> None:
    memory = tmp_path / "memory"
    memory.mkdir()
    (memory / "agent-0.msgpack").write_bytes(encode(BAD_FILES[case][0]))
    done = run_command(
        "agent",
        "--id",
        "agent-0",
        "--memory-dir",
        str(memory),
        "--connect",
        "tcp/127.0.0.1:9",
        cwd=ROOT,
        timeout=60,
    )
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "agent-0.msgpack" in done.stderr


@pytest.mark.parametrize(
    "command",
    [["agent", "--id", "agent-0"], ["world", "--id", "world-0", "--agent", "agent-0"]],
    ids=["agent", "world --agent"],
)
def test_a_trajectory_memory_is_checked_against_the_experiments_via_points(
    tmp_path: Path, command: list[str]
) -> None:
    """Both commands that serve agents check a memory file's actions against the experiment's
    via points (world --agent once checked every file against one target: a colocated
    trajectory run could not resume)."""
    shape = action_shape("cartesian", targets=3)
    memory = CategoryMemory(
        [ActionCategory(id=0, action=np.full(shape, 0.1), observation=OBSERVATION, usage=1)],
        next_id=1,
    )
    save_memory(tmp_path / "agent-0.msgpack", agent_id="agent-0", run=0, memory=memory)

    def served(*options: str) -> subprocess.CompletedProcess[str]:
        argv = [*command, "--memory-dir", str(tmp_path), *options, "--connect", "tcp/127.0.0.1:9"]
        return run_command(*argv, cwd=ROOT, timeout=60)

    refused = served()
    assert refused.returncode == 2 and "have shape (4, 3)" in refused.stderr, refused.stderr
    # accepted: the command goes on to join the network, where nobody listens
    accepted = served("--via-points", "3")
    assert accepted.returncode == 1 and "cannot join the Zenoh network" in accepted.stderr


_numbers = st.one_of(
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.text(max_size=3),
)
_arrays = st.builds(
    lambda rows, cols, fill: np.full((rows, cols), fill),
    st.integers(0, 4),
    st.integers(0, 7),
    st.floats(allow_nan=True, allow_infinity=True),
)
_items = st.one_of(
    st.fixed_dictionaries(
        {
            "id": _numbers,
            "action": st.one_of(_arrays, _numbers),
            "observation": st.one_of(_arrays, _numbers),
            "usage": _numbers,
            "success": _numbers,
        }
    ),
    _numbers,
    st.dictionaries(st.text(max_size=5), _numbers, max_size=3),
)


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    categories=st.one_of(st.lists(_items, max_size=4), _numbers),
    run=_numbers,
    next_id=_numbers,
)
@pytest.mark.slow
def test_fuzzed_memory_files_load_valid_or_are_refused(
    tmp_path: Path, categories: Any, run: Any, next_id: Any
) -> None:
    """Whatever a file holds, loading it gives a memory that satisfies every invariant, or a
    MemoryFileError: never another exception, never a memory with a bad number."""
    path = tmp_path / "agent-0.msgpack"
    path.write_bytes(
        encode({"agent": "agent-0", "run": run, "next_id": next_id, "categories": categories})
    )
    try:
        saved = load_memory(path, agent_id="agent-0")
    except MemoryFileError as exc:
        assert str(path) in str(exc)
        return
    assert saved.run >= 0
    ids = [c.id for c in saved.memory]
    assert len(set(ids)) == len(ids) and all(i < saved.memory.next_id for i in ids)
    for c in saved.memory:
        assert 0 <= c.successes <= c.usage
        assert c.action.shape in ((2, 3), (2, 6)) and np.all(np.isfinite(c.action))
        assert c.observation.ndim == 2 and c.observation.shape[1] == 3 and len(c.observation) >= 1
        assert np.all(np.isfinite(c.observation))


def test_a_save_with_its_categories_packed_before_writes_the_same_file(tmp_path: Path) -> None:
    """Each category is packed once (PackedCategories); the file is the one a save packing
    everything writes, after updates, additions and removals too."""
    memory = CategoryMemory(
        [ActionCategory(i, ACTION + i, OBSERVATION + i, usage=i) for i in range(5)], next_id=5
    )
    packed = PackedCategories()
    changes = [
        lambda m: m.tally(next(iter(m)), uses=1),  # replaces a category: packed anew
        lambda m: m.add(ACTION, OBSERVATION),
        lambda m: m.remove_where(lambda c: c.id == 2),
        lambda m: None,
    ]
    for step, change in enumerate(changes):
        plain, spliced = tmp_path / f"plain-{step}.msgpack", tmp_path / f"spliced-{step}.msgpack"
        save_memory(plain, agent_id="agent-0", run=0, memory=memory)
        save_memory(spliced, agent_id="agent-0", run=0, memory=memory, packed=packed)
        assert spliced.read_bytes() == plain.read_bytes(), step
        memory = memory.copy()
        change(memory)
    loaded = load_memory(spliced, agent_id="agent-0").memory
    assert [(c.id, c.usage) for c in loaded] == [(c.id, c.usage) for c in memory]
