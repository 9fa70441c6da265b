"""scene.html in a real browser: Debian's Chromium, headless, offline, driven over DevTools.

What a person sees is checked on the screen itself: hiding the structure, a base disc or a camera
frustum changes the pixels where it was drawn; the legend stands over the view with a swatch per
coverage count and per base in the colours the scene uses; the page logs no error and loads nothing
from the network. Locally the test is skipped when Chromium is missing (``apt-get install -y
chromium``); in CI (environment variable ``CI`` set) a missing Chromium fails it.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from browser import Browser, find_chromium
from test_scene import box_mesh, hand_plan

from optcover.outputs import scene as sc
from optcover.outputs import scene_export as sx

CHROMIUM = find_chromium()
SIZE = (1200, 900)

LOADED = (
    "typeof camera !== 'undefined' && camera !== undefined && "
    "scene.getObjectByName('structure') !== undefined"
)
NEXT_FRAMES = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))"


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail(
                "chromium is not installed; CI must install it (apt-get install -y chromium)"
            )
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    with Browser(CHROMIUM, tmp_path_factory.mktemp("chromium"), size=SIZE) as b:
        yield b


@pytest.fixture(scope="module")
def page(browser, tmp_path_factory):
    """The hand-made box plan's scene.html, loaded and drawn: (browser, plan, first screenshot)."""
    plan = hand_plan(box_mesh())
    _, html = sx.write_scene(plan, box_mesh(), tmp_path_factory.mktemp("scene"))
    browser.open(html.resolve().as_uri())
    browser.wait_for(LOADED)
    browser.evaluate(f"render(), {NEXT_FRAMES}")
    return browser, plan, browser.screenshot()


def _changed_when_hidden(browser, name: str, full: np.ndarray) -> int:
    """Pixels that change when the object ``name`` is hidden."""
    found = browser.evaluate(
        f"(() => {{ const o = scene.getObjectByName({name!r}); if (!o) return false; "
        f"o.visible = false; render(); return true; }})()"
    )
    assert found, f"the page has no object {name!r}"
    browser.evaluate(NEXT_FRAMES)
    hidden = browser.screenshot()
    browser.evaluate(f"scene.getObjectByName({name!r}).visible = true, render(), {NEXT_FRAMES}")
    return int((np.abs(full.astype(int) - hidden.astype(int)).sum(axis=2) > 40).sum())


def test_the_page_draws_without_errors_or_network(page):
    browser, _, full = page
    assert full.shape == (SIZE[1], SIZE[0], 3)
    assert browser.console_errors() == []
    requests = browser.requests()
    assert requests and all(url.startswith(("file:", "data:")) for url in requests), requests
    assert len(np.unique(full.reshape(-1, 3) // 16, axis=0)) > 30  # shaded, not a flat picture
    assert (full.min(axis=2) > 245).mean() > 0.2  # the white background around the scene


def test_the_structure_every_base_and_every_camera_are_drawn(page):
    browser, plan, full = page
    n_pixels = full.shape[0] * full.shape[1]
    assert _changed_when_hidden(browser, "structure", full) > 0.02 * n_pixels
    for k in range(len(plan["bases"])):
        assert _changed_when_hidden(browser, f"base_{k}", full) > 500, f"base {k} not drawn"
    for i in range(len(plan["viewpoints"])):
        assert _changed_when_hidden(browser, f"frustum_{i}", full) > 20, f"viewpoint {i} not drawn"
    # the box's unseen faces show up red
    r, g, b = (full[..., c].astype(int) for c in range(3))
    assert ((r > 150) & (g < 90) & (b < 90)).mean() > 0.002


def test_the_legend_stands_over_the_view_in_the_scene_colours(page):
    browser, plan, full = page
    legend = browser.evaluate(
        """(() => {
        const el = document.getElementById('optcover-legend');
        if (!el) return null;
        const r = el.getBoundingClientRect(), st = getComputedStyle(el);
        const swatch = (row) => {
            const s = row.querySelector('.ocl-sw').getBoundingClientRect();
            const x = s.left + s.width / 2, y = s.top + s.height / 2;
            return {key: row.dataset.legend || row.dataset.base, text: row.textContent,
                    x: x, y: y, top: document.elementFromPoint(x, y) === row.querySelector('.ocl-sw')};
        };
        return {box: [r.left, r.top, r.right, r.bottom],
                shown: st.display !== 'none' && st.visibility === 'visible' && +st.opacity > 0.5,
                rows: [...el.querySelectorAll('[data-legend]')].map(swatch),
                bases: [...el.querySelectorAll('[data-base]')].map(swatch)};
    })()"""
    )
    assert legend is not None, "scene.html has no legend"
    left, top, right, bottom = legend["box"]
    assert legend["shown"] and 0 <= left < right <= SIZE[0] and 0 <= top < bottom <= SIZE[1]
    assert right - left > 100 and bottom - top > 100
    rows = {row["key"]: row for row in legend["rows"]}
    for k in range(len(sc.COVERAGE_COLORS)):
        assert f"coverage-{k}" in rows
    assert "no-points" in rows and "route" in rows
    assert "0: not seen (3 faces)" in rows["coverage-0"]["text"]
    assert [int(b["key"]) for b in legend["bases"]] == list(range(len(plan["bases"])))
    # each swatch is on top at its centre, and shows the colour the scene uses for it
    expected = [(rows[f"coverage-{k}"], c) for k, c in enumerate(sc.COVERAGE_COLORS)]
    expected += [(b, sc.base_color(int(b["key"]))) for b in legend["bases"]]
    for item, color in expected:
        assert item["top"], f"legend swatch {item['key']} is covered"
        pixel = full[int(item["y"]), int(item["x"])].astype(int)
        assert np.abs(pixel - np.asarray(color[:3], dtype=int)).max() <= 8, (item["key"], pixel)


def test_without_a_mission_the_page_has_no_player(page):
    browser, _, _ = page
    assert browser.evaluate("document.getElementById('optcover-player') === null")
    assert browser.evaluate("typeof window.optcoverMission === 'undefined'")
    assert browser.console_errors() == []


# ---------------------------------------------------------------------------------------------
# the mission played (its own browser: the page above stays open for the tests that use it)

CLOCK = "document.getElementById('optcover-clock').textContent"
STATE = "JSON.parse(JSON.stringify(window.optcoverMission))"


@pytest.fixture(scope="module")
def mission_page(tmp_path_factory):
    """The box plan with the bundled robot and a synthetic mission, its scene.html loaded."""
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install -y chromium)")
    from test_scene_robot import mission_plan

    from optcover.robot import RobotModel

    plan = mission_plan(RobotModel.from_spec())
    _, html = sx.write_scene(plan, box_mesh(), tmp_path_factory.mktemp("mission_scene"))
    with Browser(CHROMIUM, tmp_path_factory.mktemp("chromium_mission"), size=SIZE) as b:
        b.open(html.resolve().as_uri())
        b.wait_for("window.optcoverMission !== undefined && window.optcoverMission.ready")
        b.evaluate(NEXT_FRAMES)
        yield b, plan


def test_the_robot_is_drawn_and_the_mission_plays_and_seeks(mission_page):
    browser, plan = mission_page
    state = browser.evaluate(STATE)
    total = plan["mission"]["measured"]["total_s"]
    assert state["frame"] == 0 and state["time"] == 0 and not state["playing"]
    assert state["duration"] == pytest.approx(total) and state["frames"] > 100
    assert browser.evaluate("scene.getObjectByName('robot').children.length") >= 2
    full = browser.screenshot()
    assert _changed_when_hidden(browser, "robot", full) > 1000  # the robot is on the screen
    first_clock = browser.evaluate(CLOCK)
    assert first_clock.startswith("t = 0.0 / ")

    # play at 2x: the frames advance, the readout and the slider follow
    browser.evaluate(
        "(() => { const s = document.getElementById('optcover-speed'); s.value = '2';"
        " s.dispatchEvent(new Event('change')); document.getElementById('optcover-play').click();"
        " })()"
    )
    browser.wait_for("window.optcoverMission.drawn > 3 && window.optcoverMission.frame > 3", 20)
    playing = browser.evaluate(STATE)
    assert playing["playing"] and playing["time"] > 0
    assert browser.evaluate("document.getElementById('optcover-play').textContent") == "Pause"
    browser.evaluate("document.getElementById('optcover-play').click()")  # pause
    paused = browser.evaluate(STATE)
    assert not paused["playing"] and paused["frame"] >= playing["frame"]
    assert browser.evaluate(CLOCK) != first_clock
    browser.evaluate(NEXT_FRAMES)
    assert browser.evaluate(STATE)["time"] == paused["time"]  # paused: time stands still
    moved = browser.screenshot()
    assert np.abs(moved.astype(int) - full.astype(int)).sum(axis=2).max() > 40

    # the slider seeks: to the middle of the mission, then back to the start
    dt = total / (state["frames"] - 1)
    for target in (total / 2, 0.0):
        browser.evaluate(
            "(() => { const s = document.getElementById('optcover-time');"
            f" s.value = {target!r}; s.dispatchEvent(new Event('input')); }})()"
        )
        seek = browser.evaluate(STATE)
        assert abs(seek["time"] - target) <= dt + 1e-9 and not seek["playing"]
        assert abs(seek["frame"] - target / dt) <= 1.0
        assert browser.evaluate(CLOCK).startswith(f"t = {seek['time']:.1f} / {total:.1f} s")
    assert browser.console_errors() == []
    requests = browser.requests()
    assert all(url.startswith(("file:", "data:")) for url in requests), requests
