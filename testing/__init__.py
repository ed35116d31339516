"""Test a population, or one participant, against a real Zenoh router: pytest fixtures (the
``pytest11`` plugin :mod:`imitation_games.testing.plugin`), builders of in-process and
process populations, a short run with the arbiter, and the conformance checks of
docs/protocol.md (:func:`check_agent`, :func:`check_world`).

The names below are imported when first used, so that loading the pytest plugin (which every
``pytest`` run of an environment with this package does) costs nothing until a fixture runs.
"""

from __future__ import annotations

import importlib
from typing import Any

# The folder is mapped into the package (pyproject.toml); imported by its folder name from the
# checkout's root it would be a second copy of every module, with state of its own.
if __name__ != "imitation_games.testing":
    raise ImportError(
        f"{__name__!r} is the folder of imitation_games.testing: import imitation_games.testing"
    )

#: public name -> the module of this package that defines it
_EXPORTS = {
    "zenoh_router": "router",
    "client": "router",
    "opened": "router",
    "wait_until": "router",
    "wait_alive": "router",
    "Population": "population",
    "started_population": "population",
    "small_config": "population",
    "ProcessPopulation": "processes",
    "Processes": "processes",
    "RunTables": "run",
    "play_run": "run",
    "check_agent": "conformance",
    "check_world": "conformance",
    "Report": "report",
    "Rule": "report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
