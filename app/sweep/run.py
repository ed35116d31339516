"""One run of a sweep as a Dask task, and its subfolder written whole or not at all.

The task runs :func:`imitation_games.app.simulate.simulate` in the worker's process (one run,
the same engine and the same files as ``imitation simulate --config RUN/config.toml``) into a
scratch folder of the worker, and returns the folder's files. The client writes them into the
sweep folder: a worker on another machine needs no access to it, and a worker that dies mid-run
leaves nothing behind.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from imitation_games.app.config import resolve
from imitation_games.arbiter.output import package_version

logger = logging.getLogger(__name__)

#: the topic a task announces its start on (the client counts the runs running)
STARTED_TOPIC = "imitation-sweep-started"
#: the file that a complete run subfolder holds last (simulate writes it after the tables)
COMPLETE_MARK = "summary.json"


@dataclass(frozen=True)
class RunOutput:
    """What one run's task returns: its folder's files and its summary."""

    name: str
    #: path within the run folder -> contents
    files: dict[str, bytes]
    summary: dict[str, Any]
    #: where it ran (host and process), and with which version of imitation-games
    host: str
    version: str


def play_sweep_run(
    name: str, config_values: dict[str, Any], *, figures: bool = False, announce: str = ""
) -> RunOutput:
    """Run one run of a sweep in this process (a Dask task; ``config_values`` in the TOML
    layout with ``runs = 1``); return its run folder's files. ``announce``: the task's key,
    published on :data:`STARTED_TOPIC` as the run starts."""
    from imitation_games.app.simulate import simulate

    if announce:
        _announce(announce)
    config = resolve(file_values=config_values)
    with tempfile.TemporaryDirectory(prefix="imitation-sweep-") as scratch:
        out = Path(scratch)
        summary = simulate(config, out, figures=figures)
        files = {
            str(path.relative_to(out)): path.read_bytes()
            for path in sorted(out.rglob("*"))
            if path.is_file()
        }
    return RunOutput(
        name=name,
        files=files,
        summary=summary,
        host=f"{socket.gethostname()}:{os.getpid()}",
        version=package_version(),
    )


def _announce(key: str) -> None:
    """Tell the client this run has started (for its running count); nothing outside Dask."""
    try:
        from distributed import get_worker

        get_worker().log_event(STARTED_TOPIC, {"key": key})
    except ValueError:  # not in a Dask worker: called directly
        pass


def write_run(folder: Path, output: RunOutput) -> Path:
    """The run's subfolder, written into a hidden folder and renamed into place, so that a
    run folder either holds every file of its run or does not exist. A copy that arrives for
    a run already written (a task Dask ran twice) is dropped: a run's files depend only on its
    config and seed."""
    final = folder / output.name
    partial = folder / f".{output.name}.partial-{uuid.uuid4().hex[:8]}"
    partial.mkdir()
    try:
        for relative, data in output.files.items():
            path = partial / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
        if is_complete(final):
            logger.info("run %s was already written; dropping the second copy", output.name)
        else:
            os.rename(partial, final)
            return final
    finally:
        if partial.exists():
            shutil.rmtree(partial)
    return final


def is_complete(run_folder: Path) -> bool:
    """Whether ``run_folder`` holds a finished run's outputs."""
    return (run_folder / COMPLETE_MARK).is_file()


def remove_partials(folder: Path) -> int:
    """Remove the hidden folders of runs a stopped sweep was writing; how many there were."""
    partials = list(folder.glob(".*.partial-*"))
    for path in partials:
        shutil.rmtree(path, ignore_errors=True)
    return len(partials)
