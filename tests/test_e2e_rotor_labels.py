"""The console's motor chart in a real headless Chromium: its rotors, their number and labels, come from the vehicle
file the station flies (a Crazyflie's M1..M4, a hexarotor's six), through the log row's declaration
(sim.flight.LOG_ROW) and GET /api/config `motors`; the live telemetry carries one pwm per rotor."""
import json
import sys
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed (.ci/run installs it)")]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]
ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_MS = 120_000
sys.path.insert(0, str(ROOT / "docs"))
from screenshots import start_server  # noqa: E402

# vehicle file -> the labels its console must show, in the file's rotor order
CASES = {
    "crazyflie21.yaml": ["M1 front-right", "M2 back-right", "M3 back-left", "M4 front-left"],
    "hexarotor.yaml": ["R1 front-left", "R2 left", "R3 rear-left", "R4 rear-right", "R5 right", "R6 front-right"],
}


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


MOTOR_LEGEND = """() => {
  const head = [...document.querySelectorAll('#live-charts .chart-head')]
    .find((h) => h.querySelector('b').textContent === 'Motor commands');
  return head ? { keys: [...head.querySelectorAll('.legend .key')].map((k) => k.textContent),
                  unit: head.querySelector('.unit').textContent } : null;
}"""


@pytest.mark.parametrize("vehicle_file", list(CASES))
def test_the_console_shows_the_vehicle_files_rotors(browser, tmp_path, vehicle_file):
    labels = CASES[vehicle_file]
    state, url, stop = start_server(tmp_path, speed=1.0, view=False,
                                     vehicle_file=ROOT / "configs" / "vehicle" / vehicle_file)
    try:
        n = len(labels)
        # the station says them: one entry per rotor, the live telemetry has pwm1..pwmN and no more
        with urllib.request.urlopen(url + "/api/config", timeout=30) as r:
            motors = json.load(r)["motors"][state.session.name]
        assert [m["label"] for m in motors["rotors"]] == labels
        assert [m["column"] for m in motors["rotors"]] == [f"pwm{i + 1}" for i in range(n)]
        snap = state.session.snapshot()
        assert all(f"pwm{i + 1}" in snap for i in range(n)) and f"pwm{n + 1}" not in snap

        ctx = browser.new_context(viewport={"width": 1280, "height": 800})
        ctx.set_default_timeout(TIMEOUT_MS)
        page = ctx.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        page.wait_for_function(f"() => {{ const m = ({MOTOR_LEGEND})(); return m && m.keys.length === {n}; }}",
                               timeout=TIMEOUT_MS)
        legend = page.evaluate(MOTOR_LEGEND)
        assert legend["keys"] == labels
        assert legend["unit"] == f"({motors['unit']})"
        ctx.close()
        assert not errors, errors
    finally:
        stop()
