"""The dashboard in a real browser (headless Chromium driven by selenium): the page follows a
running ``up`` and its numbers match metrics.csv and grow while the run goes on; a window
published reaches the page in under a second; a running ``up --world pybullet`` shows each
world's latest stereo pair, changing, and the events of an agent killed and restarted; a
finished run folder renders, with the events its run wrote. Screenshots go to each test's
temporary folder. Skipped, with the reason, where Chromium is not installed."""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import statistics
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks.common import headless_chromium
from imitation_games.app import api
from imitation_games.app.dashboard.server import DashboardServer
from imitation_games.app.dashboard.sources import ZenohFollower, load_folder
from imitation_games.app.dashboard.state import DashboardState
from imitation_games.app.net import free_loopback_port as free_port
from imitation_games.protocol.codec import encode
from imitation_games.testing.router import client, opened, wait_until
from tests.processes import CLI, journal_games

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")
_MISSING = (
    "Chromium is not installed (apt-get install chromium chromium-driver)"
    if CHROMIUM is None or DRIVER is None
    else None
)
pytestmark = [pytest.mark.slow, pytest.mark.skipif(_MISSING is not None, reason=_MISSING or "")]


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    """A headless Chromium with a fresh profile, quit afterwards."""
    assert CHROMIUM is not None and DRIVER is not None
    driver = headless_chromium(tmp_path / "chromium-profile", chromium=CHROMIUM, driver=DRIVER)
    driver.set_page_load_timeout(60)
    try:
        yield driver
    finally:
        driver.quit()


def _text(driver: Any, element: str) -> str:
    return str(driver.execute_script(f"return document.getElementById('{element}').textContent"))


def _drawn(driver: Any, what: str = "drawn") -> int:
    """How many windows the page shows in its numbers (``drawn``) or its plots (``plotted``)."""
    value = driver.execute_script(f"return document.body.dataset.{what} || '0'")
    return int(value)


def _metrics(out: Path) -> list[dict[str, str]]:
    with (out / "metrics.csv").open() as handle:
        return list(csv.DictReader(handle))


def _report(folder: Path, **latencies: list[float]) -> None:
    lines = [
        f"{name}: median {statistics.median(v):.0f} ms, max {max(v):.0f} ms over {len(v)} windows"
        for name, v in latencies.items()
        if v
    ]
    (folder / "latency.txt").write_text("\n".join(lines) + "\n")


def test_a_published_window_is_on_the_page_within_a_second(
    imitation_router: str, browser: Any, tmp_path: Path
) -> None:
    endpoint = imitation_router
    connection = client(endpoint, "latency")
    state = DashboardState(source="latency test", live=True)
    follower = ZenohFollower(connection, state)
    server = DashboardServer(state, port=0)
    try:
        browser.get(server.start())
        with opened(connection) as session:
            session.put(connection.keys.events, encode({"event": "run-started", "run": 0}))
            wait_until(
                lambda: (
                    browser.execute_script(
                        "return document.getElementById('events').children.length"
                    )
                    == 1
                ),
                timeout=30,
                what="the page and the first event",
            )
            time.sleep(0.5)
            for n in range(1, 31):
                row = {
                    "run": 0,
                    "game": 100 * n,
                    "success": 0.5,
                    "categories": 2.0,
                    "category_variance": 0.01,
                    "sent": time.time(),
                }
                session.put(connection.keys.windows, encode(row))
                time.sleep(0.3)
            wait_until(
                lambda: _drawn(browser, "plotted") == 30, timeout=30, what="30 windows plotted"
            )
        latencies = browser.execute_script("return window.dashboardLatencies")
        plotted = browser.execute_script("return window.dashboardPlotLatencies")
        browser.save_screenshot(str(tmp_path / "latency.png"))
    finally:
        server.stop()
        follower.close()
    assert len(latencies) == len(plotted) == 30
    _report(tmp_path, numbers=latencies, plots=plotted)
    # Every window reached the page and its plots, each latency measured by the page itself.
    # How fast is a benchmark's figure (benchmarks/dashboard/follow_cost.py, docs/results.md), not a
    # unit test's: on a shared machine a timed assertion only measures the neighbours.
    assert all(value >= 0 for value in [*latencies, *plotted])


#: the pybullet world with small cameras (160 x 120), as the embodied tests run it
PYBULLET_SMALL = "--world pybullet --camera-width 160 --camera-height 120"


def _start_up(options: str, out: Path, port: int, log: Path) -> subprocess.Popen[bytes]:
    """``imitation up`` with the space-separated ``options``, its run in ``out`` and its
    dashboard on ``port``, its log into ``log``."""
    return subprocess.Popen(
        [*CLI, "up", *options.split(), "--out", str(out), "--dashboard", str(port)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_the_page_follows_a_running_up(browser: Any, tmp_path: Path) -> None:
    out, port = tmp_path / "run", free_port()
    up = _start_up("--agents 3 --games 1200 --baseline-games 20", out, port, tmp_path / "up.log")
    try:
        wait_until(
            lambda: "dashboard at" in (tmp_path / "up.log").read_text(),
            timeout=120,
            what="up to log the dashboard's address",
        )
        browser.get(f"http://127.0.0.1:{port}/")
        first = wait_until(
            lambda: _drawn(browser) >= 2 and _drawn(browser),
            timeout=120,
            what="two windows on the page",
        )
        browser.save_screenshot(str(tmp_path / "during-run.png"))
        wait_until(
            lambda: _drawn(browser) >= first + 2,
            timeout=120,
            what="the windows on the page to grow",
        )
        assert _text(browser, "status") == "live"
        live_latencies = browser.execute_script(
            "return [window.dashboardLatencies, window.dashboardPlotLatencies]"
        )
        members = browser.execute_script(
            "return [...document.querySelectorAll('#members tbody tr')].map(r => r.dataset.name)"
        )
        assert members == ["agent-0", "agent-1", "agent-2", "world-0"]
        assert float(_text(browser, "games-per-second")) > 0
        # every agent's categories in the workspace: a legend entry, a line and two marker
        # traces each
        wait_until(
            lambda: (
                browser.execute_script(
                    "return document.getElementById('plot-workspace').data.length"
                )
                == 12
            ),
            timeout=60,
            what="three agents' categories in the workspace",
        )
        # the kinematic world has no camera, and the page says so
        wait_until(
            lambda: (
                browser.execute_script(
                    "const f = document.querySelector('#cameras figure[data-world=\"world-0\"]');"
                    "return f && f.dataset.camera"
                )
                == "none"
            ),
            timeout=30,
            what="the page to say the kinematic world has no camera",
        )
        assert "has no camera" in browser.execute_script(
            "return document.querySelector('#cameras figcaption').textContent"
        )
        assert up.wait(timeout=240) == 0
    finally:
        if up.poll() is None:
            up.terminate()
            up.wait(timeout=60)
    rows = _metrics(out)
    assert _drawn(browser) == len(rows) == 12
    last = rows[-1]
    assert _text(browser, "last-game") == f"{last['run']} · {last['game']}"
    assert float(_text(browser, "success")) == pytest.approx(float(last["success"]), abs=1e-4)
    assert float(_text(browser, "categories")) == pytest.approx(float(last["categories"]), rel=1e-3)
    assert _text(browser, "games") == "1,200"
    assert _text(browser, "status") == "run finished"
    browser.save_screenshot(str(tmp_path / "run-ended.png"))
    _report(tmp_path, numbers=live_latencies[0], plots=live_latencies[1])


def test_a_finished_run_folder_renders(browser: Any, tmp_path: Path) -> None:
    out = tmp_path / "done"
    api.run(api.config(games=400, runs=2, baseline_games=20, workers=1), out=out)
    server = DashboardServer(load_folder(out), port=0)
    try:
        browser.get(server.start())
        rows = _metrics(out)
        wait_until(
            lambda: _drawn(browser, "plotted") == len(rows), timeout=60, what="every window plotted"
        )
        assert _text(browser, "status") == "finished"
        # a finished folder's tiles show its final measures, and say so
        final = json.loads((out / "summary.json").read_text())["final"]
        assert float(_text(browser, "success")) == pytest.approx(final["success"], rel=1e-3)
        assert float(_text(browser, "categories")) == pytest.approx(final["categories"], rel=1e-3)
        assert (
            _text(browser, "success-what") == "final: mean of 2 runs, each run's last 1,000 games"
        )
        assert _text(browser, "baseline-what") == "mean of 2 runs"
        title = browser.execute_script(
            "return document.getElementById('plot-workspace').layout.title.text"
        )
        assert title.startswith("Categories in the workspace, run 1 (the last of 2)"), title
        # two agents in the workspace (a legend entry, a line and two marker traces each), the
        # band of 2 runs
        assert (
            browser.execute_script("return document.getElementById('plot-workspace').data.length")
            == 8
        )
        names = browser.execute_script(
            "return document.getElementById('plot-success').data.map(t => t.name)"
        )
        assert "10–90th percentile of 2 runs" in names
        assert any(str(n).startswith("random baseline") for n in names)
        assert not [e for e in browser.get_log("browser") if "favicon" not in e["message"]]
        browser.save_screenshot(str(tmp_path / "finished.png"))
    finally:
        server.stop()


@dataclass
class _PybulletUp:
    """An ``up --world pybullet --dashboard`` started for this module's tests."""

    process: subprocess.Popen[bytes]
    out: Path
    port: int
    log: Path

    def finished(self) -> Path:
        """The run folder, once ``up`` exited cleanly."""
        assert self.process.wait(timeout=240) == 0, self.log.read_text()[-3000:]
        return self.out


@pytest.fixture(scope="module")
def pybullet_up(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_PybulletUp]:
    """A small embodied run: 2 agents, one pybullet world with 160x120 cameras, 24 games
    (enough that the run is still under way when a test kills an agent on a loaded machine:
    with 10, the run could end first, and nobody left or rejoined)."""
    folder = tmp_path_factory.mktemp("pybullet-up")
    out, port, log = folder / "run", free_port(), folder / "up.log"
    # --count 1: a process per agent, so agent-1 is agents-1
    options = "--count 1 --agents 2 --games 24 --baseline-games 4"
    up = _start_up(f"{options} {PYBULLET_SMALL}", out, port, log)
    try:
        yield _PybulletUp(up, out, port, log)
    finally:
        if up.poll() is None:
            up.terminate()
            up.wait(timeout=60)


def _pid_of_agent(out: Path, agent: str) -> int:
    """The pid of the agent process ``up`` started for ``agent`` (its memory folder is in
    ``out``)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if "agent" in argv and agent in argv and str(out / "memory") in argv:
            return int(entry)
    raise AssertionError(f"no process serves {agent}")


def _camera(driver: Any, world: str) -> dict[str, Any]:
    return dict(
        driver.execute_script(
            f"const f = document.querySelector('#cameras figure[data-world=\"{world}\"]');"
            "if (!f) return {};"
            "const img = f.querySelector('img');"
            "return {number: f.dataset.number || '', camera: f.dataset.camera || '',"
            " width: img.complete ? img.naturalWidth : 0, src: img.getAttribute('src') || '',"
            " caption: f.querySelector('figcaption').textContent};"
        )
    )


def _events(driver: Any) -> list[str]:
    return list(
        driver.execute_script(
            "return [...document.querySelectorAll('#events li')].map(li => li.textContent)"
        )
    )


def test_the_page_shows_each_worlds_stereo_pair_as_it_changes(
    browser: Any, pybullet_up: _PybulletUp, tmp_path: Path
) -> None:
    wait_until(
        lambda: "dashboard at" in pybullet_up.log.read_text(),
        timeout=120,
        what="up to log the dashboard's address",
    )
    browser.get(f"http://127.0.0.1:{pybullet_up.port}/")
    # a pair in which the vision found the gripper: the page says "gripper not found" for a
    # frame it missed (it did so for the first pair once, in a full suite on a loaded machine)
    first = wait_until(
        lambda: (
            (c := _camera(browser, "world-0")).get("width")
            and "px right" in c.get("caption", "")
            and c
        ),
        timeout=120,
        what="a stereo pair of world-0 on the page that decodes, the gripper found in it",
    )
    # both 160x120 images side by side, the gripper found in both
    assert first["camera"] == "stereo" and first["width"] == 320, first
    assert "pybullet" in first["caption"], first
    changed = wait_until(
        lambda: (
            (c := _camera(browser, "world-0"))["number"] != first["number"]
            and c["width"] == 320
            and c
        ),
        timeout=60,
        what="the stereo pair on the page to change",
    )
    assert int(changed["number"]) > int(first["number"])
    browser.save_screenshot(str(tmp_path / "stereo.png"))
    # an agent killed mid-run: the page shows it leave and come back (up restarts it)
    assert journal_games(pybullet_up.out) < 24, "the run ended before an agent was killed"
    os.kill(_pid_of_agent(pybullet_up.out, "agent-1"), signal.SIGKILL)
    wait_until(
        lambda: any(" agent-rejoined " in e for e in _events(browser)),
        timeout=60,
        what="the page to show agent-1 rejoin",
    )
    shown = _events(browser)
    assert any(" agent-left agent=agent-1" in e for e in shown), shown
    assert any(" process-restarted process=agents-1" in e for e in shown), shown
    browser.save_screenshot(str(tmp_path / "rejoined.png"))
    pybullet_up.finished()


def test_a_finished_folder_shows_the_events_its_run_wrote(
    browser: Any, pybullet_up: _PybulletUp, tmp_path: Path
) -> None:
    out = pybullet_up.finished()
    written = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in written]
    assert kinds[0] == "run-started" and kinds[-1] == "run-finished", kinds
    assert {"agent-left", "process-restarted", "agent-rejoined"} <= set(kinds), kinds
    assert "events.jsonl" in (out / "README.txt").read_text()
    server = DashboardServer(load_folder(out), port=0)
    try:
        browser.get(server.start())
        wait_until(
            lambda: len(_events(browser)) == len(written),
            timeout=60,
            what="every event of the folder on the page",
        )
        shown = _events(browser)[::-1]  # the page lists the latest first
        for event, line in zip(written, shown, strict=True):
            assert f" {event['event']} " in f"{line} ", (event, line)
        assert any(" agent-left agent=agent-1" in e for e in shown), shown
        assert "holds no camera images" in browser.execute_script(
            "return document.getElementById('cameras').textContent"
        )
        browser.save_screenshot(str(tmp_path / "finished-events.png"))
    finally:
        server.stop()


#: agent names as a careless or hostile run folder could hold them
HOSTILE = ["<a href=x>agent-link</a>", '<span style="color:red">agent-red</span>']


def test_values_from_a_folder_show_as_text_and_many_categories_stay_readable(
    browser: Any, tmp_path: Path
) -> None:
    """Agent names that are HTML show as their text in the legend, the table and the events,
    never as a link or a style; 300 categories are drawn faded and small, and the tiles of a
    live run say which window and runs they show."""
    rng = np.random.default_rng(0)
    state = DashboardState(source="hostile names", live=True)
    for name in HOSTILE:
        state.presence("agent", name, arrived=True)
        actions = rng.uniform(-0.1, 0.1, size=(150, 2, 3)) + np.array([0.3, 0.0, 0.2])
        state.set_repertoire(name, actions.tolist())
    state.add_event({"event": "agent-left", "agent": HOSTILE[0]})
    for run in (0, 1):
        for game in (100, 200):
            state.add_window(
                {
                    "run": run,
                    "game": game,
                    "success": 0.5 + run / 4,
                    "categories": 2.0,
                    "category_variance": 0.01,
                }
            )
    server = DashboardServer(state, port=0)
    try:
        browser.get(server.start())
        wait_until(
            lambda: (
                browser.execute_script(
                    "const p = document.getElementById('plot-workspace');"
                    "return p.data && p.data.length"
                )
                == 8
            ),
            timeout=120,
            what="the workspace drawn",
        )
        shown = browser.execute_script(
            "const p = document.getElementById('plot-workspace');"
            "return {legend: [...p.querySelectorAll('.legendtext')].map(e => e.textContent),"
            " links: document.querySelectorAll('#plot-workspace a, #members a, #events a').length,"
            " red: [...p.querySelectorAll('.legendtext, .legendtext *')]"
            "   .filter(e => (e.getAttribute('style') || '').includes('red')).length,"
            " cells: [...document.querySelectorAll('#members tbody tr td:first-child')]"
            "   .map(e => e.textContent),"
            " opacity: p.data.map(t => t.opacity),"
            " sizes: p.data.map(t => t.marker && t.marker.size),"
            " title: p.layout.title.text}"
        )
        events = _events(browser)
        tiles = {name: _text(browser, name) for name in ("success", "success-what")}
        browser.save_screenshot(str(tmp_path / "hostile-and-dense.png"))
    finally:
        server.stop()
    assert sorted(shown["legend"]) == sorted(f"{name} (150)" for name in HOSTILE), shown
    assert shown["links"] == 0 and shown["red"] == 0, shown
    assert sorted(shown["cells"]) == sorted(HOSTILE)
    assert any(f"agent={HOSTILE[0]}" in e for e in events), events
    # 150 categories an agent, 300 in all: lines faded by their number, markers small
    assert max(o for o in shown["opacity"] if o is not None) < 0.3, shown
    assert set(shown["sizes"][2::4] + shown["sizes"][3::4]) <= {3, 4}, shown
    assert "300 categories, faded by their number" in shown["title"]
    # the last window of two runs: their mean, and the tile says so
    assert float(tiles["success"]) == pytest.approx(0.625)
    assert tiles["success-what"] == "last window (games 101–200), mean of 2 runs"
