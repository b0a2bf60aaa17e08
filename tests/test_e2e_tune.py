"""Tune from this flight, in the console in headless Chromium: open the proposal, tick values, apply, and return to
the known-good gains; a recording's step responses and the gains it flew with.  Every wait is for a condition."""
import shutil
import sys
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.e2e, pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed")]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "docs"))
from screenshots import operator_login, start_server  # noqa: E402

NAME = "20260101-000000_tune_scenario1.csv"


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission

    tmp = tmp_path_factory.mktemp("e2e_tune")
    rec = tmp / NAME
    fly_mission(load_waypoint_mission("scenario1"), seed=1, out_csv=rec)
    state, url, stop = start_server(tmp / "station", speed=8.0, view=False)
    shutil.copy(rec, state.recordings_dir / NAME)
    yield state, url
    stop()


def test_tune_from_a_flight_pick_values_apply_and_return(station):
    from playwright.sync_api import expect, sync_playwright

    state, url = station
    expect.set_options(timeout=60_000)          # a loaded machine: every wait is still for a condition
    before = state.session.gains
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            ctx = b.new_context(viewport={"width": 1280, "height": 900})
            ctx.set_default_timeout(180_000)
            page = ctx.new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            operator_login(page, url, "e2e")
            page.click("[data-tab=recordings]")
            row = page.locator("#recordings tr", has_text=NAME).first
            row.locator("button", has_text="Tune from this flight").click()
            page.click("#tune-save-good")                                 # keep the shipped gains as known-good
            expect(page.locator("#tune-status")).to_contain_text("known-good", timeout=30_000)
            expect(page.locator("#tune-panel")).to_have_attribute("data-status", "done", timeout=600_000)
            expect(page.locator("#tune-decisions, .tune-decisions")).to_contain_text("heading kept")
            expect(page.locator("#tune-steps")).to_be_visible()
            kd = page.locator("#tune-changes tr.diff[data-path='position.kd']")
            expect(kd).to_have_count(1)
            proposed = float(kd.locator("td.proposed").inner_text())
            assert state.session.gains == before                         # nothing applied before the operator's choice
            kd.locator("input").check()
            page.click("#tune-apply")
            expect(page.locator("#tune-status")).to_contain_text("applied, in force now: position.kd")
            assert state.session.gains.position.kd == pytest.approx(proposed, rel=1e-4)
            assert state.session.gains.position.kp == before.position.kp     # only the ticked value
            expect(page.locator("#tune-changes tr[data-path='position.kd']")).to_have_count(0)   # no longer differs
            page.click("#tune-return-good")
            expect(page.locator("#tune-status")).to_contain_text("known-good gains are in force again")
            assert state.session.gains.position.kd == before.position.kd
            # the flight's own gains and its step responses
            row.locator(".name").click()
            expect(page.locator("#rec-title")).to_contain_text(NAME, timeout=60_000)
            page.click(".rec-gains")
            expect(page.locator(".rec-tune-out")).to_contain_text("The same gains as in force")
            page.click(".rec-steps")
            page.wait_for_function("() => { const i = document.querySelector('.rec-steps-img'); "
                                   "return i && i.complete && i.naturalWidth > 0; }", timeout=120_000)
            assert not errors, errors
        finally:
            b.close()
