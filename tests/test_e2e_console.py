"""End to end in a real headless Chromium (Debian's /usr/bin/chromium, driven by Playwright):
open the console, upload scenario 1, fly it, watch the telemetry reach the last waypoint, change a gain."""
import socket
import threading
import time
from pathlib import Path

import pytest
import yaml

CHROMIUM = "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed (.ci/run installs it)")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]
SPEED = 8.0   # the simulator flies 8 x real time so the mission takes a few seconds


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server(tmp_path):
    import uvicorn

    from backend.app import create_app
    from backend.view3d import View3D
    from server_fixtures import make_state

    state = make_state(tmp_path, start=False)
    state.session.period = state.session.dt / SPEED
    state.session.timing.dt = state.session.period
    state.session.start()
    port, vport = free_port(), free_port()
    state.view = View3D(state, port=vport)
    state.view.start()
    srv = uvicorn.Server(uvicorn.Config(create_app(state), host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    end = time.monotonic() + 20
    while not srv.started and time.monotonic() < end:
        time.sleep(0.05)
    yield state, f"http://127.0.0.1:{port}"
    srv.should_exit = True
    th.join(10)
    state.view.stop()
    state.session.stop()


def test_console_flies_scenario1_and_tunes_a_gain(server, tmp_path):
    from playwright.sync_api import expect, sync_playwright

    from sim.mission import MISSION_DIR
    from server_fixtures import TOKEN

    state, url = server
    mission = yaml.safe_load((MISSION_DIR / "scenario1.yaml").read_text())
    mission["name"] = "e2e_scenario1"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(url + "/")
        expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=20000)
        page.fill("#token", TOKEN)
        page.fill("#operator", "e2e")
        page.click("#acquire")
        expect(page.locator("#control-status")).to_contain_text("control held by e2e")
        page.click("summary")
        page.fill("#mission-text", yaml.safe_dump(mission, sort_keys=False))
        page.click("#upload")
        expect(page.locator("#upload-status")).to_have_text("stored e2e_scenario1")
        expect(page.locator("#mission-list")).to_have_value("e2e_scenario1")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text("arm", timeout=10000)
        page.click("#takeoff")
        # the telemetry reaches the last waypoint (index 2) and the vehicle holds it
        expect(page.locator("#wp")).to_have_attribute("data-wp", "2", timeout=90000)
        expect(page.locator("#fsm")).to_have_attribute("data-state", "continuous_hover", timeout=60000)
        # change a gain in the panel; it is in force in the loop's own gains array
        page.fill("input[name='limits.vlimit']", "0.55")
        page.click("#apply-gains")
        expect(page.locator("#gains-status")).to_contain_text("applied, in force now")
        from sim.control import gains as G
        assert state.session.vehicle.g[G.G_VLIMIT] == 0.55
        # a bad value is refused and says why
        page.fill("input[name='limits.tlimit']", "-3")
        page.click("#apply-gains")
        expect(page.locator("#gains-status")).to_contain_text("limits.tlimit")
        page.wait_for_timeout(500)
        page.screenshot(path=str(tmp_path / "console.png"), full_page=True)
        browser.close()
    assert (tmp_path / "console.png").stat().st_size > 10000
