"""A sweep folder's tidy table (one row per complete run) and its summary per cell.

``runs.parquet`` and ``runs.csv`` hold the same rows: the run's folder, cell and repeat, the
value of each axis (a column named by its key, ``agents``, ``noise.offset``), the seed, the
final measures (summary.json's ``final``: the run's last 1,000 games), the random baseline,
games per second and wall time. ``cells.csv`` holds, per cell, the mean, standard deviation,
standard error and number of runs of each measure.

pandas, not polars: the notebook API (app/api.py) already returns pandas DataFrames, so a
sweep's table joins the windows and games tables without a conversion; pyarrow writes parquet.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from imitation_games.app.sweep.run import is_complete
from imitation_games.app.sweep.spec import PlannedRun, SweepSpec

if TYPE_CHECKING:
    import pandas as pd

RUNS_PARQUET = "runs.parquet"
RUNS_CSV = "runs.csv"
CELLS_CSV = "cells.csv"
#: the measures of a run, from its summary.json's ``final``
MEASURES = ("success", "categories", "category_variance", "random_baseline_success")
#: what a run's execution cost; they differ between two executions of the same run, so two
#: sweeps' tables are compared without them
TIMINGS = ("games_per_second", "wall_seconds")


def run_row(spec: SweepSpec, run: PlannedRun, folder: Path) -> dict[str, Any]:
    """One row of the table, from the run's subfolder."""
    summary = json.loads((folder / run.name / "summary.json").read_text())
    final = summary.get("final", {})
    row: dict[str, Any] = {"run": run.name, "cell": run.cell, "repeat": run.repeat}
    row.update(zip(spec.keys, run.values, strict=True))
    row["seed"] = run.seed
    for name in MEASURES:
        value = final.get(name)
        row[name] = math.nan if value is None else float(value)
    row["games"] = run.config.games
    for name in TIMINGS:
        value = summary.get(name)
        row[name] = math.nan if value is None else float(value)
    return row


def runs_table(spec: SweepSpec, folder: Path) -> pd.DataFrame:
    """The tidy table of every complete run in ``folder``, in the sweep's order."""
    import pandas as pd

    columns = ["run", "cell", "repeat", *spec.keys, "seed", *MEASURES, "games", *TIMINGS]
    rows = [run_row(spec, run, folder) for run in spec.planned() if is_complete(folder / run.name)]
    return pd.DataFrame(rows, columns=columns)


def cells_table(spec: SweepSpec, runs: pd.DataFrame) -> pd.DataFrame:
    """Per cell: the axis values, n, and each measure's mean, sd (n - 1) and standard error."""
    import pandas as pd

    rows = []
    for cell, values in enumerate(spec.cells()):
        of_cell = runs[runs["cell"] == cell]
        row: dict[str, Any] = {"cell": cell, **dict(zip(spec.keys, values, strict=True))}
        row["n"] = len(of_cell)
        for name in MEASURES:
            kept = of_cell[name].dropna()
            n = len(kept)
            sd = float(kept.std(ddof=1)) if n > 1 else math.nan
            row[f"{name}_mean"] = float(kept.mean()) if n else math.nan
            row[f"{name}_sd"] = sd
            row[f"{name}_se"] = sd / math.sqrt(n) if n > 1 else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def write_sweep_tables(spec: SweepSpec, folder: Path) -> pd.DataFrame:
    """runs.parquet, runs.csv and cells.csv of ``folder``'s complete runs (each replaced
    whole); returns the runs table."""
    runs = runs_table(spec, folder)
    _replace(folder / RUNS_PARQUET, lambda path: runs.to_parquet(path, index=False))
    _replace(folder / RUNS_CSV, lambda path: runs.to_csv(path, index=False))
    cells = cells_table(spec, runs)
    _replace(folder / CELLS_CSV, lambda path: cells.to_csv(path, index=False))
    return runs


def results_only(runs: pd.DataFrame, drop: Sequence[str] = TIMINGS) -> pd.DataFrame:
    """The table without what depends on the machine's speed (to compare two sweeps)."""
    return runs.drop(columns=[c for c in drop if c in runs.columns])


def _replace(path: Path, write: Any) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    write(temporary)
    os.replace(temporary, path)
