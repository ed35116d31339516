"""Run a sweep's missing runs on a Dask cluster and keep its folder's tables current.

Each run is one Dask future (:func:`imitation_games.app.sweep.run.play_sweep_run`); the client
writes each run's subfolder as its future completes, so a sweep stopped at any point (Ctrl-C, a
lost client) keeps every run finished so far, and ``--resume`` submits only the others. Failures:
a task that raises is retried ``retries`` times (a deterministic error fails again, so the
default is one retry, for a transient one such as a full scratch disk); a worker that dies
mid-run has its runs rescheduled by the scheduler up to ``allowed-failures`` times
(:data:`imitation_games.app.sweep.cluster.ALLOWED_FAILURES`), after which they count as failed.
"""

from __future__ import annotations

import logging
import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from imitation_games.app.config import as_dict
from imitation_games.app.sweep.cluster import ClusterOptions, dashboard_link, open_client
from imitation_games.app.sweep.progress import SweepProgress
from imitation_games.app.sweep.run import (
    STARTED_TOPIC,
    RunOutput,
    is_complete,
    play_sweep_run,
    remove_partials,
    write_run,
)
from imitation_games.app.sweep.spec import SweepSpec
from imitation_games.app.sweep.table import write_sweep_tables
from imitation_games.arbiter.output import package_version

if TYPE_CHECKING:
    import pandas as pd

logger = logging.getLogger(__name__)

#: seconds between two looks at the futures when none has finished (the bar's running count)
_POLL = 0.5


@dataclass(frozen=True, kw_only=True)
class SweepOutcome:
    """How a sweep (or a resumed part of one) ended."""

    folder: Path
    #: the tidy table of every complete run (runs.parquet)
    table: pd.DataFrame
    planned: int
    #: runs this call ran and wrote
    ran: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    interrupted: bool = False

    @property
    def complete(self) -> bool:
        """Whether every run of the sweep has its results."""
        return len(self.table) == self.planned


def run_sweep(
    spec: SweepSpec,
    folder: Path,
    *,
    cluster: ClusterOptions,
    stream: TextIO | None = None,
    figures: bool = False,
    retries: int = 1,
) -> SweepOutcome:
    """Run every run of ``spec`` that ``folder`` has no complete result of; write the tables."""
    # the tables need pandas and pyarrow, whose import takes seconds (minutes on a loaded
    # machine): done while the runs run, not after the last one
    threading.Thread(target=_import_tables, name="import-pandas", daemon=True).start()
    removed = remove_partials(folder)
    if removed:
        logger.info("removed %d half-written run folder(s) of a stopped sweep", removed)
    planned = spec.planned()
    todo = [run for run in planned if not is_complete(folder / run.name)]
    if len(todo) < len(planned):
        logger.info(
            "%d of %d runs already done; running %d",
            len(planned) - len(todo),
            len(planned),
            len(todo),
        )
    ran: list[str] = []
    failed: list[str] = []
    interrupted = False
    if todo:
        progress = SweepProgress(len(planned), already=len(planned) - len(todo), stream=stream)
        try:
            interrupted = _submit_and_collect(
                todo,
                folder,
                cluster=cluster,
                progress=progress,
                figures=figures,
                retries=retries,
                ran=ran,
                failed=failed,
            )
        finally:
            progress.finish()
    table = write_sweep_tables(spec, folder)
    return SweepOutcome(
        folder=folder,
        table=table,
        planned=len(planned),
        ran=ran,
        failed=failed,
        interrupted=interrupted,
    )


def _submit_and_collect(
    todo: list[Any],
    folder: Path,
    *,
    cluster: ClusterOptions,
    progress: SweepProgress,
    figures: bool,
    retries: int,
    ran: list[str],
    failed: list[str],
) -> bool:
    """Submit ``todo``, write each run as it completes; True if interrupted by Ctrl-C.

    Breadth first: every cell's first run, then every cell's second, ... (the longer runs
    first within a round), so a sweep stopped early has every cell with about as many runs,
    a coarse but complete grid rather than a fine half of one. The runs are submitted in that
    order too, since the first tasks go to idle workers before any priority is compared.
    """
    from distributed import wait

    token = uuid.uuid4().hex[:12]
    with open_client(cluster) as client:
        link = dashboard_link(client)
        if link:
            logger.info("Dask dashboard at %s", link)
        todo = sorted(todo, key=lambda run: (run.repeat, -run.config.games, run.cell))
        names = {f"imitation-run-{run.name}-{token}": run.name for run in todo}

        def on_started(event: tuple[float, dict[str, Any]]) -> None:
            name = names.get(event[1].get("key", ""))
            if name is not None:
                progress.started(name)

        client.subscribe_topic(STARTED_TOPIC, on_started)  # type: ignore[attr-defined]
        futures = {
            client.submit(  # type: ignore[attr-defined]
                play_sweep_run,
                run.name,
                as_dict(run.config),
                figures=figures,
                announce=key,
                key=key,
                pure=False,
                retries=retries,
                priority=len(todo) - order,
            ): run.name
            for order, (key, run) in enumerate(zip(names, todo, strict=True))
        }
        pending = set(futures)
        ours = package_version()
        try:
            while pending:
                try:
                    done, pending = wait(pending, timeout=_POLL, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    continue
                for future in done:
                    name = futures.pop(future)
                    if future.status == "finished":
                        output: RunOutput = future.result()
                        if output.version != ours:
                            logger.warning(
                                "run %s ran with imitation-games %s on %s, not %s",
                                name,
                                output.version,
                                output.host,
                                ours,
                            )
                        write_run(folder, output)
                        ran.append(name)
                        progress.finished(name, ok=True)
                    else:
                        note = _reason(future)
                        logger.error("run %s failed: %s", name, note)
                        failed.append(name)
                        progress.finished(name, ok=False, note=note)
                    future.release()
        except KeyboardInterrupt:
            logger.warning(
                "interrupted: %d run(s) not finished; the finished ones are kept", len(pending)
            )
            client.cancel(list(pending))  # type: ignore[attr-defined]
            return True
    return False


def _import_tables() -> None:
    import pandas  # noqa: F401
    import pyarrow.parquet  # noqa: F401


def _reason(future: Any) -> str:
    """A failed future's error in one line."""
    try:
        error = future.exception()
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
    text = f"{type(error).__name__}: {error}"
    return text.splitlines()[0] if text else "unknown error"
