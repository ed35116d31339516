"""Reading a journal back, every record checked (the format is :mod:`arbiter.journal`'s).

A resume continues only what it can trust: the header's settings must match their
fingerprint, every record its check (so an edited line, or a line of another run folder, is
refused), the records must be numbered 1, 2, 3, ... (a duplicated, moved or removed line is
refused), a game is decided once and never voided after it, and a run's records come after
the run before it finished. Only a last line cut short is dropped, and reported. Every refusal
is one line naming the file and the line.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imitation_games.arbiter import journal_format
from imitation_games.arbiter.game import GameRecord
from imitation_games.arbiter.measures import WindowRow
from imitation_games.protocol.messages import GameId

logger = logging.getLogger(__name__)


class JournalDamaged(ValueError):
    """A journal that cannot be trusted; the message names the file, the line and why."""


@dataclass
class JournalFile:
    """A journal as read: its header and the runs its records tell of."""

    path: Path
    runs: dict[int, journal_format.RunLog] = field(default_factory=dict)
    #: the run folder's identity (empty for a version-1 journal)
    identity: str = ""
    #: the settings the header records, and whether they match their fingerprint
    settings: dict[str, Any] = field(default_factory=dict)
    #: whole records read
    records: int = 0
    #: a version-1 journal (no header of version 2): read unchecked
    legacy: bool = False
    #: the line number of a last line cut short, dropped (None if there was none)
    torn: int | None = None
    #: each part of the run that ended: (wall seconds, games decided)
    parts: list[tuple[float, int]] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """Whether every run the settings ask for is finished."""
        runs = self.settings.get("config", {}).get("runs")
        return isinstance(runs, int) and sum(log.finished for log in self.runs.values()) >= runs

    def last_game_of(self, agent: str, run: int) -> int:
        """The last game (number) of ``run`` in which ``agent`` took part; 0 if none."""
        log = self.runs.get(run)
        if log is None:
            return 0
        return max(
            (r.game.game for r in log.games if agent in (r.initiator, r.imitator)), default=0
        )


def read_checked(path: Path) -> JournalFile:
    """Read and check the journal at ``path``; JournalDamaged on the first record that cannot
    be trusted."""
    data = path.read_bytes()
    found = JournalFile(path)
    whole = data.rfind(b"\n") + 1
    if whole < len(data):
        found.torn = data.count(b"\n") + 1
        logger.warning("%s line %d was cut short (a crash mid-write): dropped", path, found.torn)
    try:
        text = data[:whole].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JournalDamaged(f"{path} is not text: {exc}") from None
    lines = text.splitlines()
    if not lines:
        return found
    if lines[0].startswith(f"{journal_format.MAGIC},"):
        _read_header(found, lines[0])
        _read_records(found, lines[1:])
    else:
        found.legacy = True
        _read_legacy(found, lines)
    return found


def _read_header(found: JournalFile, line: str) -> None:
    row = next(csv.reader([line]))
    if len(row) != 5 or row[1] != str(journal_format.VERSION):
        raise JournalDamaged(
            f"{found.path} line 1 is not a journal header of version {journal_format.VERSION}"
        )
    _magic, _version, found.identity, recorded, settings = row
    try:
        found.settings = json.loads(settings)
    except ValueError as exc:
        raise JournalDamaged(f"{found.path} line 1: its settings are not JSON: {exc}") from None
    if journal_format.fingerprint(found.settings) != recorded:
        raise JournalDamaged(
            f"{found.path} line 1: the settings do not match their fingerprint (edited)"
        )


def _read_records(found: JournalFile, lines: list[str]) -> None:
    current: int | None = None
    decided: dict[int, set[int]] = {}
    for number, line in enumerate(lines, start=2):
        where = f"{found.path} line {number}"
        fields = line.split(",")
        if len(fields) < 4:
            raise JournalDamaged(f"{where} is not a journal record")
        body = line[: line.rfind(",")]
        if journal_format.record_check(found.identity, body) != fields[-1]:
            raise JournalDamaged(
                f"{where} fails its check: it was edited, or comes from another run folder"
            )
        expected = found.records + 1
        if fields[-2] != str(expected):
            raise JournalDamaged(
                f"{where} is record {fields[-2]}, where record {expected} should be: a line was "
                "duplicated, moved or removed"
            )
        found.records = expected
        kind, values = fields[0], fields[1:-2]
        try:
            run = int(values[0])
            if kind != "part" and run != current:
                previous = found.runs.get(current) if current is not None else None
                if run in found.runs or (previous is not None and not previous.finished):
                    raise JournalDamaged(f"{where}: a record of run {run} out of place")
                current = run
            log = found.runs.setdefault(run, journal_format.RunLog(run))
            if log.finished and kind != "part":
                raise JournalDamaged(f"{where}: a {kind} record after run {run} finished")
            _apply(found, log, kind, values, decided.setdefault(run, set()), where)
        except (IndexError, ValueError) as exc:
            if isinstance(exc, JournalDamaged):
                raise
            raise JournalDamaged(f"{where} is not a journal record: {exc}") from None


def _game_record(run: int, fields: list[str]) -> tuple[GameRecord, int]:
    """A game line's record and draw count, from its fields after the kind (and, in version 1,
    the run): game, initiator, imitator, success, and both repertoire sizes after it."""
    game, initiator, imitator, success, initiator_size, imitator_size, draws = fields[:7]
    record = GameRecord(
        GameId(run, int(game)),
        initiator,
        imitator,
        bool(int(success)),
        int(initiator_size),
        int(imitator_size) if imitator_size else None,
    )
    return record, int(draws)


def _apply(
    found: JournalFile,
    log: journal_format.RunLog,
    kind: str,
    v: list[str],
    decided: set[int],
    where: str,
) -> None:
    run = log.run
    if kind == "game":
        game = int(v[1])
        if game in decided:
            raise JournalDamaged(f"{where}: game {game} of run {run} is decided a second time")
        decided.add(game)
        record, draws = _game_record(run, v[1:])
        log.games.append(record)
        log.draw_counts.append(draws)
    elif kind == "void":
        game = int(v[1])
        if game in decided:
            raise JournalDamaged(
                f"{where}: game {game} of run {run} is voided after it was decided"
            )
        log.voids += 1
        log.voided.append((game, v[2], v[3]))
        log.draw_counts.append(int(v[4]))
    elif kind == "window":
        log.windows.append(
            WindowRow(run, int(v[1]), float(v[2]), float(v[3]), float(v[4]), float(v[5]))
        )
    elif kind == "finished":
        log.finished = True
        log.baseline_success, log.wall_seconds = float(v[1]), float(v[2])
    elif kind == "part":
        found.parts.append((float(v[1]), int(v[2])))
    elif kind == "lapse":
        log.lapses.append((v[1], int(v[2]), int(v[3])))
    else:
        raise ValueError(f"unknown kind {kind!r}")


def _read_legacy(found: JournalFile, lines: list[str]) -> None:
    """A version-1 journal, read as before: no check, no sequence."""
    for number, row in enumerate(csv.reader(lines), start=1):
        if number == 1 and tuple(row) == journal_format.HEADER:
            continue
        try:
            kind, run = row[0], int(row[1])
            log = found.runs.setdefault(run, journal_format.RunLog(run))
            if kind == "game":
                record, draws = _game_record(run, row[2:])
                log.games.append(record)
                log.draw_counts.append(draws)
            elif kind == "void":
                log.voids += 1
                log.voided.append((int(row[2]), row[3], row[4]))
                log.draw_counts.append(int(row[5]))
            elif kind == "window":
                stderr = float(row[6]) if len(row) > 6 else 0.0
                log.windows.append(
                    WindowRow(run, int(row[2]), float(row[3]), float(row[4]), float(row[5]), stderr)
                )
            elif kind == "finished":
                log.finished = True
                log.baseline_success = float(row[2])
                log.wall_seconds = float(row[3])
            else:
                raise ValueError(f"unknown kind {kind!r}")
        except (IndexError, ValueError) as exc:
            raise JournalDamaged(
                f"{found.path} line {number} is not a journal line: {exc}"
            ) from None
        found.records += 1


__all__ = ["JournalDamaged", "JournalFile", "read_checked"]
