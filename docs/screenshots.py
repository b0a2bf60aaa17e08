"""Take the docs' console screenshots (docs/img/console*.png: the README and docs/console.md) in headless Chromium.

    .venv/bin/python docs/screenshots.py [--out docs/img] [--chromium /usr/bin/chromium]

Starts the console on the embedded simulator (8 x real time, a temporary data
folder, ports on 127.0.0.1 only), flies scenario 1 and an IDVD mission through
the page as an operator would, and captures the layouts at 1280 x 800 and at
390 px wide, the gains, the recordings browser, a diagnosis and /docs.
"""
from __future__ import annotations

import argparse
import contextlib
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

TOKEN = "screenshot-token"
SPEED = 8.0
FLEET_SPEED = 2.0
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data_dir: Path, speed: float = SPEED, view: bool = True, vehicles: int = 1, served: bool = False,
                 vehicle_file: Path | None = None):
    """The console on the embedded simulator in this process (`vehicles` of configs/server.yaml's): (state, url, stop()).

    vehicle_file: the first vehicle's file (default: the Qball-X4's), with the gains it names.

    served: keep the loops' deadlines as `qball serve` does (real-time priority where permitted, full collections
    between ticks: backend/deadlines.py), for a benchmark standing in for the server (not for a test process:
    backend/deadlines.apply_settings)."""
    import uvicorn

    from backend.app import create_app
    from backend.commands.serve import seed_missions
    from backend.session import VehicleSession, sim_vehicle_factory
    from backend.settings import load_settings
    from backend.state import build_state
    from sim.config import load_sim_config
    from sim.control.gains import gains_for
    from sim.guidance.waypoints import load_fsm_config

    settings = load_settings().model_copy(update={"data_dir": data_dir, "operator_token": TOKEN})
    sim = load_sim_config(vehicle=vehicle_file)
    gains = gains_for(sim.vehicle)
    session = VehicleSession(sim_vehicle_factory(sim, load_fsm_config(), seed=1), gains, data_dir / "recordings",
                             dt=sim.settings.dt_s, record_tail_s=settings.record_tail_s, speed=speed)
    state = build_state(settings, sim=sim, gains=gains, session=session, speed=speed, vehicles=vehicles, seed=1)
    seed_missions(state)
    if served:
        from backend import deadlines
        deadlines.apply_settings(state)
    state.start()
    for s in state.sessions.values():
        if not s.running.wait(120):
            raise RuntimeError(s.error or "the vehicle loop did not start")
    if view:
        from backend.view3d import View3D
        state.view = View3D(state, port=free_port())
        state.view.start()
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(create_app(state), host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    end = time.monotonic() + 30
    while not srv.started and time.monotonic() < end:
        time.sleep(0.05)

    def stop():
        srv.should_exit = True
        th.join(10)
        if state.view:
            state.view.stop()
        state.stop()
    return state, f"http://127.0.0.1:{port}", stop


def operator_login(page, url: str, operator: str = "lab") -> None:
    """Open the console, paste the token, take control as `operator` (the screenshots and the browser tests)."""
    from playwright.sync_api import expect

    page.goto(url + "/")
    expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=30000)
    page.fill("#token", TOKEN)
    page.fill("#operator", operator)
    page.click("#acquire")
    expect(page.locator("#control-status")).to_contain_text(f"control held by {operator}")


@contextlib.contextmanager
def console_page(args, prefix: str, vehicles: int = 1, speed: float = SPEED):
    """A station in a temporary folder and a 1280 x 800 console page with control taken:
    (state, url, browser, page); the browser and the station stop on leaving."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        state, url, stop = start_server(Path(tmp), speed=speed, vehicles=vehicles)
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=args.chromium, args=ARGS)
                try:
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    page.set_default_timeout(180_000)      # a loaded machine renders the 3D view slowly
                    operator_login(page, url)
                    yield state, url, browser, page
                finally:
                    browser.close()
        finally:
            stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "img")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--skip-diagnosis", action="store_true", help="skip the diagnosis screenshot (about a minute)")
    ap.add_argument("--only-fleet", action="store_true", help="only the two-vehicle and 3D view screenshots")
    args = ap.parse_args(argv)
    from playwright.sync_api import expect

    args.out.mkdir(parents=True, exist_ok=True)
    fleet_shots(args)
    if args.only_fleet:
        return _listed(args.out)
    with console_page(args, "qball-shots-") as (state, url, browser, page):
        page.select_option("#mission-list", "scenario1")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text("Armed scenario1", timeout=20000)
        page.click("#takeoff")
        expect(page.locator("#wp")).to_have_attribute("data-wp", "1", timeout=120000)
        page.wait_for_timeout(2500)
        page.screenshot(path=str(args.out / "console.png"))
        page.click("[data-tab=gains]")
        page.fill("input[name='limits.vlimit']", "0.4")
        page.click("#apply-gains")
        expect(page.locator("#gains-status")).to_contain_text("applied")
        page.select_option("#response-loop", "position")
        page.wait_for_timeout(1500)
        page.locator("#tabs").screenshot(path=str(args.out / "console_gains.png"))
        phone = browser.new_page(viewport={"width": 390, "height": 844}, device_scale_factor=2)
        phone.goto(url + "/")
        expect(phone.locator("#conn")).to_have_text("telemetry: live", timeout=30000)
        phone.wait_for_timeout(1500)
        phone.screenshot(path=str(args.out / "console_phone.png"))
        # a finished flight in the recordings browser
        expect(page.locator("#wp")).to_have_attribute("data-wp", "2", timeout=120000)
        page.click("#land")
        expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=120000)
        page.click("[data-tab=recordings]")
        row = page.locator("#recordings tr", has_text="scenario1").first
        expect(row.locator(".badge")).to_have_count(0, timeout=30000)
        row.locator(".name").click()
        expect(page.locator("#rec-title")).to_contain_text("scenario1", timeout=60000)
        page.wait_for_timeout(800)
        page.locator("#tabs").screenshot(path=str(args.out / "console_recordings.png"))
        if not args.skip_diagnosis:
            row.locator("button", has_text="diagnose").click()
            job = page.locator(".job").first
            expect(job).to_have_attribute("data-status", "done", timeout=300000)
            job.locator(".open-report").click()
            page.wait_for_timeout(1500)
            page.locator("#tabs").screenshot(path=str(args.out / "console_diagnosis.png"))
        # an IDVD mission: planned at Arm, the map shows the plan around the obstacle
        page.select_option("#mission-list", "idvd_obstacle")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text("Armed idvd_obstacle", timeout=180000)
        page.click("[data-tab=telemetry]")
        page.click("#takeoff")
        expect(page.locator("#progress-text")).to_contain_text("plan time", timeout=180000)
        page.evaluate("window.scrollTo(0, 0)")
        page.wait_for_timeout(700)       # mid-manoeuvre: the track is on its way round the obstacle
        page.screenshot(path=str(args.out / "console_idvd.png"))
        docs = browser.new_page(viewport={"width": 1280, "height": 800})
        docs.goto(url + "/docs")
        expect(docs.locator(".swagger-ui .info .title")).to_be_visible(timeout=30000)
        docs.screenshot(path=str(args.out / "docs_offline.png"))
    return _listed(args.out)


def _listed(out: Path) -> int:
    for f in sorted(out.glob("console*.png")) + [out / "docs_offline.png", out / "view_dop.png"]:
        if f.exists():
            print(f"{f.relative_to(ROOT) if f.is_relative_to(ROOT) else f}: {f.stat().st_size // 1024} kB")
    return 0


def fleet_shots(args) -> None:
    """Two vehicles flying the exchange (console_fleet.png) and the 3D view with its DOP layer (view_dop.png)."""
    from playwright.sync_api import expect

    # at 2 x real time: the exchange lasts long enough on a loaded machine to be shot mid-flight
    with console_page(args, "qball-shots-fleet-", vehicles=2, speed=FLEET_SPEED) as (state, url, browser, page):
        page.select_option("#mission-list", "idvd_exchange")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text("Armed idvd_exchange on", timeout=180000)
        page.click("#takeoff")
        page.select_option("#vehicle-select", "qb2")
        expect(page.locator("#vehicle-kind")).to_contain_text("qb2:")
        page.click("#takeoff")
        expect(page.locator("#progress-text")).to_contain_text("plan time", timeout=180000)
        # just after the pass (the least separation so far stays; the pass itself is shorter than the console's
        # fleet poll on a loaded machine), both still flying
        page.wait_for_function("Number(document.querySelector('#separation').dataset.minM) < 1.6", timeout=120000)
        page.screenshot(path=str(args.out / "console_fleet.png"))
        state.view.server.gui.main_panel.expand()     # minimised at start; open here to show the legend
        view = browser.new_page(viewport={"width": 1280, "height": 800})
        view.goto(f"http://127.0.0.1:{state.view.port}/")
        view.wait_for_timeout(25000)         # the scene streams in and fades up (slowly in software WebGL)
        view.screenshot(path=str(args.out / "view_dop.png"))


if __name__ == "__main__":
    sys.exit(main())
