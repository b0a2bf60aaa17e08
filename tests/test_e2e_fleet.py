"""Two vehicles in the console, end to end in headless Chromium: choose a vehicle, arm the thesis'
two-vehicle exchange on both, take each off, watch both follow their plans with their separation, land
both; the choice of vehicle survives a reload.  Every wait is for a condition, with a bounded timeout."""
import re
from pathlib import Path

import pytest

from test_e2e_console import CHROMIUM, TOKEN, browser, light_context, release_control, start_server  # noqa: F401  browser: the same fixture

pytestmark = [pytest.mark.e2e, pytest.mark.slow,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed")]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    state, url, stop = start_server(tmp_path_factory.mktemp("e2e-fleet"), speed=8.0, view=True, vehicles=2)
    yield state, url
    stop()


def test_operator_flies_the_two_vehicle_exchange(browser, server):
    from playwright.sync_api import expect

    state, url = server
    ctx = light_context(browser, server, viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(url + "/")
        expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=30000)
        expect(page.locator("#vehicle-select option")).to_have_count(2)
        expect(page.locator("#fleet-rows tr")).to_have_count(2)
        expect(page.locator("#separation")).to_contain_text("separation qb1-qb2: 1.00 m", timeout=30000)
        assert page.locator("#takeoff").bounding_box()["y"] < 800          # the commands stay above the fold
        page.fill("#token", TOKEN)
        page.fill("#operator", "e2e")
        page.click("#acquire")
        expect(page.locator("#control-status")).to_contain_text("control held by e2e")

        page.select_option("#mission-list", "idvd_exchange")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text(
            "Armed idvd_exchange on qb1 (qball_a) and qb2 (qball_b): plans ready", timeout=180000)
        for name in ("qb1", "qb2"):
            expect(page.locator(f"#fleet-rows tr[data-vehicle={name}] td").nth(2)).to_have_text("idvd_exchange")
        page.click("#takeoff")
        expect(page.locator("#command-status")).to_contain_text("qb1: Taking off")

        page.select_option("#vehicle-select", "qb2")
        expect(page.locator("#vehicle-kind")).to_contain_text("qb2: simulator / idvd_exchange")
        expect(page.locator("#progress-text")).to_contain_text("idvd_exchange: planned")
        expect(page.locator("#fleet-rows tr.selected")).to_have_attribute("data-vehicle", "qb2")
        # qb1 waits at its start for qb2: its plan has not begun
        expect(page.locator("#fleet-rows tr[data-vehicle=qb1] .state")).to_have_text("hovering", timeout=180000)
        page.click("#takeoff")
        expect(page.locator("#command-status")).to_contain_text("qb2: Taking off")
        expect(page.locator("#progress-text")).to_contain_text("plan time", timeout=180000)
        for name in ("qb1", "qb2"):
            expect(page.locator(f"#fleet-rows tr[data-vehicle={name}] .state")).to_contain_text("following the plan",
                                                                                             timeout=60000)
        # the map draws the other vehicle, and its plan, beside the one shown
        page.wait_for_function("otherVehicles().length === 1 && otherVehicles()[0].plan !== null", timeout=30000)
        assert page.evaluate("otherVehicles()[0].name") == "qb1"
        expect(page.locator("#progress-text")).to_contain_text("plan flown, arrived", timeout=180000)
        sep = page.locator("#separation")
        now, least = float(sep.get_attribute("data-now-m")), float(sep.get_attribute("data-min-m"))
        assert least < 2.0 < now          # they passed each other (3.2 m apart at the ends) and are apart again
        page.click("#land-all")
        # each one lands, or, when the station's mission-end landing already brought it down, is disarmed
        expect(page.locator("#fleet-status")).to_contain_text(re.compile(r"(Landing|[Dd]isarmed) qb1"))
        for name in ("qb1", "qb2"):
            expect(page.locator(f"#fleet-rows tr[data-vehicle={name}] .state")).to_have_text("landed", timeout=120000)
        names = sorted(p.name for p in state.recordings_dir.iterdir() if "idvd_exchange" in p.name)
        assert [n.split("_")[-1].split(".")[0] for n in names] == ["qb1", "qb2"]

        page.reload()
        expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=30000)
        assert page.locator("#vehicle-select").input_value() == "qb2"
        expect(page.locator("#vehicle-kind")).to_contain_text("qb2:")
        # Land all on two vehicles armed on the ground disarms both: the recordings close, nothing is armed
        for name in ("qb1", "qb2"):
            page.select_option("#vehicle-select", name)
            expect(page.locator("#vehicle-kind")).to_contain_text(f"{name}:")
            page.select_option("#mission-list", "hover")
            page.click("#arm")
            expect(page.locator("#command-status")).to_contain_text(f"{name}: Armed hover", timeout=60000)
        assert all(state.sessions[n].recording_name for n in ("qb1", "qb2"))
        page.click("#land-all")
        expect(page.locator("#fleet-status")).to_contain_text("Disarmed qb1 and qb2 (on the ground).")
        assert all(state.sessions[n].mission_name is None and state.sessions[n].recording_name is None
                   for n in ("qb1", "qb2"))
        expect(page.locator("#messages")).to_contain_text("qb2: disarmed on the ground (Land)")
    finally:
        release_control(page, server)
        ctx.close()
    assert not errors, errors
