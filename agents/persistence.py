"""An agent's memory on disk: written atomically, so a file is always a whole, committed memory."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitation_games.agents.category import ActionCategory
from imitation_games.agents.memory import CategoryMemory
from imitation_games.core.atomic import write_atomically
from imitation_games.core.types import ACTION_SPACES, MAX_TARGETS, action_shape
from imitation_games.protocol.codec import Packed, decode, encode_with_packed, pack_value
from imitation_games.protocol.errors import BadRequest
from imitation_games.protocol.messages import GameId
from imitation_games.protocol.wire import (
    array_field,
    field,
    game_id_from_wire,
    game_id_to_wire,
)


@dataclass(frozen=True)
class SavedMemory:
    """What a memory file holds: the run, the committed memory and, when the agent stopped
    while a concluded game waited for its commit, that game and its staged memory (a resumed
    arbiter commits it if its journal decided the game, and aborts it otherwise); the run
    folder's identity it belongs to and the last game it committed (files of older versions
    have neither)."""

    run: int
    memory: CategoryMemory
    concluded: tuple[GameId, CategoryMemory] | None = None
    identity: str | None = None
    last: GameId | None = None


def previous_path(path: Path) -> Path:
    """Where the snapshot before the latest one of the memory file ``path`` is kept (what a
    resume rolls a memory back to when it is one game ahead of the journal)."""
    return path.with_name(f"{path.stem}.previous{path.suffix}")


def _category_to_wire(c: ActionCategory) -> dict[str, Any]:
    return {
        "id": c.id,
        "action": c.action,
        "observation": c.observation,
        "usage": c.usage,
        "success": c.successes,  # the file's key, kept so saved memories still load
    }


def _memory_to_wire(
    memory: CategoryMemory, packed: PackedCategories | None = None
) -> dict[str, Any]:
    categories = [packed(c) if packed is not None else _category_to_wire(c) for c in memory]
    return {"next_id": memory.next_id, "categories": categories}


class PackedCategories:
    """One agent's categories as a memory file holds them, each packed once: a category is
    immutable (an update replaces it), so a save packs only the categories that changed since
    the last, and the file is the same, byte for byte (a save after every game of an agent
    holding a hundred categories packed them all: about 2 ms a save, four times a game's own
    arithmetic). Not shared between agents, whose operations run one at a time."""

    def __init__(self) -> None:
        self._packed: dict[int, tuple[ActionCategory, Packed]] = {}

    def __call__(self, category: ActionCategory) -> Packed:
        """``category`` packed (now, or when it was first saved)."""
        hit = self._packed.get(category.id)
        if hit is not None and hit[0] is category:
            return hit[1]
        packed = pack_value(_category_to_wire(category))
        self._packed[category.id] = (category, packed)
        return packed

    def keep_only(self, *memories: CategoryMemory) -> None:
        """Forget the categories none of ``memories`` holds, once they outnumber those."""
        live = {id(c) for memory in memories for c in memory}
        if len(self._packed) > 2 * len(live) + 16:
            self._packed = {k: v for k, v in self._packed.items() if id(v[0]) in live}


class MemoryFileError(ValueError):
    """A memory file that cannot be this agent's memory; the message names the file and what
    is wrong with it, and the file is left as it is."""


#: the widths of an action's rows in the action spaces
_ACTION_WIDTHS = tuple(action_shape(space)[1] for space in ACTION_SPACES)


def _count(item: dict[str, Any], name: str, where: str) -> int:
    value = field(item, name, "int")
    if value < 0:
        raise BadRequest(f"{where}: {name} is {value}; a count cannot be negative")
    return int(value)


def _category_from_wire(item: object, where: str) -> ActionCategory:
    """One saved category, checked as a wire message would be."""
    if not isinstance(item, dict):
        raise BadRequest(f"{where} is a {type(item).__name__}, not a category")
    action = field(item, "action", "array")
    if not (
        action.ndim == 2
        and action.shape[1] in _ACTION_WIDTHS
        and 2 <= action.shape[0] <= MAX_TARGETS + 1
    ):
        raise BadRequest(
            f"{where}: an action has shape (K + 1, 3) or (K + 1, 6) with 1 <= K <= "
            f"{MAX_TARGETS}, got {action.shape}"
        )
    action = np.asarray(action, dtype=np.float64)
    if not np.all(np.isfinite(action)):
        raise BadRequest(f"{where}: the action has NaN or infinite values")
    try:
        observation = array_field(item, "observation", width=3)
    except BadRequest as exc:
        raise BadRequest(f"{where}: {exc}") from None
    if len(observation) < 1:
        raise BadRequest(f"{where}: the observation is empty")
    usage, successes = _count(item, "usage", where), _count(item, "success", where)
    if successes > usage:
        raise BadRequest(f"{where}: success {successes} is more than its usage {usage}")
    return ActionCategory(
        id=_count(item, "id", where),
        action=action,
        observation=observation,
        usage=usage,
        successes=successes,
    )


def _memory_from_wire(
    body: dict[str, Any], *, action_shape: tuple[int, int] | None
) -> CategoryMemory:
    categories = [
        _category_from_wire(item, f"category {index}")
        for index, item in enumerate(field(body, "categories", "list"))
    ]
    shapes = {c.action.shape for c in categories}
    if len(shapes) > 1:
        raise BadRequest(f"the actions have different shapes: {sorted(shapes)}")
    if action_shape is not None and shapes and shapes != {action_shape}:
        raise BadRequest(
            f"the actions have shape {shapes.pop()}, but this experiment's have {action_shape}"
        )
    ids = [c.id for c in categories]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise BadRequest(f"category ids must be unique; repeated: {repeated}")
    next_id = _count(body, "next_id", "the memory")
    if ids and next_id <= max(ids):
        raise BadRequest(f"next_id {next_id} is not above the largest category id {max(ids)}")
    return CategoryMemory(categories, next_id=next_id)


def save_memory(
    path: Path,
    *,
    agent_id: str,
    run: int,
    memory: CategoryMemory,
    concluded: tuple[GameId, CategoryMemory] | None = None,
    identity: str | None = None,
    last: GameId | None = None,
    keep_previous: bool = False,
    sync: bool = True,
    packed: PackedCategories | None = None,
) -> None:
    """Write ``memory`` (and the concluded game waiting for its commit, if any; the run
    folder's ``identity`` and the ``last`` game committed) to ``path`` via a temporary file
    and an atomic rename. With ``keep_previous``, the file it replaces is kept at
    :func:`previous_path`. Without ``sync`` the data are not forced to the disk (they survive
    the process, not the machine). ``packed``: the agent's categories packed by earlier saves.
    A failure leaves the file as it was and no temporary one."""
    body: dict[str, Any] = {"agent": agent_id, "run": run, **_memory_to_wire(memory, packed)}
    if concluded is not None:
        game, staged = concluded
        body["concluded"] = {"game": game_id_to_wire(game), **_memory_to_wire(staged, packed)}
    if identity is not None:
        body["identity"] = identity
    if last is not None:
        body["last"] = game_id_to_wire(last)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = encode_with_packed(body)
    if packed is not None:
        packed.keep_only(memory, *([concluded[1]] if concluded is not None else []))
    if keep_previous and path.exists():
        # a hard link renamed over the previous snapshot: the file itself is never missing
        link = path.with_name(f".{path.name}.{os.getpid()}.link")
        link.unlink(missing_ok=True)
        os.link(path, link)
        os.replace(link, previous_path(path))
    write_atomically(path, data, sync=sync)


def load_memory(
    path: Path, *, agent_id: str, action_shape: tuple[int, int] | None = None
) -> SavedMemory:
    """What ``path`` holds, every number checked (finite, counts not negative, success not
    above usage, unique ids, one action shape, ``action_shape`` if given); MemoryFileError
    naming the file and the problem otherwise."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MemoryFileError(f"cannot read memory file {path}: {exc.strerror or exc}") from None
    try:
        body = decode(data)
        owner = field(body, "agent", "str")
        if owner != agent_id:
            raise MemoryFileError(f"{path} holds the memory of {owner!r}, not {agent_id!r}")
        run = _count(body, "run", "the memory")
        concluded = None
        if "concluded" in body:
            pending = field(body, "concluded", "map")
            concluded = (
                game_id_from_wire(field(pending, "game", "map")),
                _memory_from_wire(pending, action_shape=action_shape),
            )
        identity = field(body, "identity", "str") if "identity" in body else None
        last = game_id_from_wire(field(body, "last", "map")) if "last" in body else None
        return SavedMemory(
            run,
            _memory_from_wire(body, action_shape=action_shape),
            concluded,
            identity=identity,
            last=last,
        )
    except BadRequest as exc:
        raise MemoryFileError(f"{path} is not a valid memory file: {exc}") from None
