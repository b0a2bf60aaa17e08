"""The console as a lab uses it every day (issue 24), in a real headless Chromium on a real server:
the 3D view's modes with the view really loaded (software WebGL), Disarm, Release and the closing page's
beacon, and a reload that restores the log, the charts and the ground track, with another operator's
landing in the pilot's log.  Every wait is for a condition; click-to-feedback times are measured and
printed (run with -s), never asserted."""
import json
import sys
from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed")]
# software rendering, as on the lab's machine that showed 3 fps (no GPU)
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync"]
ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_MS = 180_000
sys.path.insert(0, str(ROOT / "docs"))
sys.path.insert(0, str(ROOT / "tests"))
from screenshots import TOKEN, operator_login, start_server  # noqa: E402
from server_fixtures import wait_for  # noqa: E402


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    state, url, stop = start_server(tmp_path_factory.mktemp("e2e-day"), speed=8.0, view=True)
    yield state, url
    stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def new_page(browser, **kw):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, **kw)
    ctx.set_default_timeout(TIMEOUT_MS)
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    return ctx, pg, errors


def free_control(state):
    lease = state.authority._lease
    if lease is not None:
        state.authority.release(lease.id)


def on_the_ground(state, page):
    from playwright.sync_api import expect
    if page.locator("#fsm").get_attribute("data-state") not in ("landed", "aborted", "initialize"):
        page.click("#land")
        expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=TIMEOUT_MS)


CLICK_TO_FEEDBACK = """async ([button, target, answer]) => {
  // from the click to the first frame painted after `target` changed (what the operator sees first), and
  // to the frame after it holds `answer` (the station's reply)
  const el = document.querySelector(target);
  const frame = () => new Promise((res) => requestAnimationFrame(() => res()));
  const t0 = performance.now();
  let first = null;
  const done = new Promise((res) => { const o = new MutationObserver(() => {
      if (first === null) first = performance.now();
      if (!answer || el.textContent.includes(answer)) { o.disconnect(); res(); } });
    o.observe(el, { childList: true, characterData: true, subtree: true, attributes: true }); });
  document.querySelector(button).click();
  await frame();
  const ack = performance.now() - t0;
  await done;
  await frame();
  return [first === null ? ack : Math.max(ack, first - t0), performance.now() - t0];
}"""


def test_view_modes_off_low_full_remembered_and_the_controls_answer(browser, server):
    from playwright.sync_api import expect

    state, url = server
    view = state.view
    ctx, page, errors = new_page(browser)
    operator_login(page, url, "viewer")
    # the default is the low rate; the view is loaded and viser's client connects
    expect(page.locator("#view-mode")).to_have_value("low")
    assert view.mode == "low" and view.rate_hz == state.settings.view.low_rate_hz
    expect(page.locator("#viser")).to_have_attribute("src", f"http://127.0.0.1:{view.port}/")
    wait_for(lambda: view.clients() >= 1, timeout=120)
    measured = {}
    for mode in ("full", "low", "off"):
        page.select_option("#view-mode", mode)
        if mode != "off":
            wait_for(lambda: view.mode == mode, timeout=30)
        else:
            expect(page.locator("#viser")).to_be_hidden()
            assert page.locator("#viser").get_attribute("src") is None
            wait_for(lambda: view.clients() == 0, timeout=60)
        page.wait_for_timeout(1500)          # let the scene run in this mode before measuring
        # a local control (a tab) and one that asks the server (Release, when not holding, is local too:
        # the chart window select stores a choice; Disarm answers from the server)
        tab, _ = page.evaluate(CLICK_TO_FEEDBACK, ["[data-tab=gains]", "#tab-gains", None])
        page.click("[data-tab=telemetry]")
        ack, answer = page.evaluate(CLICK_TO_FEEDBACK, ["#disarm", "#command-status", "Disarmed"])
        # the mechanism: the click is taken at once (the first change says it was sent), the answer follows
        assert "Disarmed" in page.locator("#command-status").inner_text()
        measured[mode] = {"tab_ms": round(tab, 1), "disarm_ack_ms": round(ack, 1), "disarm_answer_ms": round(answer, 1),
                          "view_updates": view.updates}
    # the mechanism: with the view off, no browser shows it and the station sends it nothing
    n = view.updates
    page.wait_for_timeout(1000)
    assert view.clients() == 0 and view.updates == n
    # the choice is this browser's, remembered across a reload (and the view loads again when chosen)
    page.select_option("#view-mode", "full")
    page.reload()
    expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=60000)
    expect(page.locator("#view-mode")).to_have_value("full")
    wait_for(lambda: view.mode == "full" and view.clients() >= 1, timeout=120)
    page.select_option("#view-mode", "low")
    wait_for(lambda: view.mode == "low", timeout=30)
    print("\nclick-to-feedback with the 3D view (software WebGL), ms:", json.dumps(measured))
    free_control(state)
    ctx.close()
    assert not errors, errors


def test_disarm_closes_the_recording_and_leaves_the_vehicle_idle(browser, server):
    from playwright.sync_api import expect

    state, url = server
    ctx, page, errors = new_page(browser)
    page.route(f"**:{state.view.port}/**", lambda route: route.abort())
    operator_login(page, url, "pilot")
    on_the_ground(state, page)
    page.select_option("#mission-list", "hover")
    page.click("#arm")
    expect(page.locator("#command-status")).to_contain_text("Armed hover", timeout=60000)
    rec = state.session.recording_name
    assert rec
    page.click("#disarm")
    expect(page.locator("#command-status")).to_contain_text(f"Disarmed: recording {rec} closed")
    expect(page.locator("#fsm")).to_contain_text("idle, no mission armed", timeout=60000)
    expect(page.locator("#wp")).to_have_text("no mission")
    assert state.session.mission_name is None and state.session.recording_name is None
    expect(page.locator("#messages")).to_contain_text(f"qb1: disarmed, recording {rec} closed (pilot)")
    page.click("#takeoff")
    expect(page.locator("#command-status")).to_contain_text("no mission armed")
    free_control(state)
    ctx.close()
    assert not errors, errors


def test_release_and_a_closing_page_give_control_back(browser, server):
    from playwright.sync_api import expect

    state, url = server
    free_control(state)
    ctx, page, errors = new_page(browser)
    page.route(f"**:{state.view.port}/**", lambda route: route.abort())
    operator_login(page, url, "ann")
    assert state.authority.holder()["operator"] == "ann"
    page.click("#release")
    expect(page.locator("#control-status")).to_contain_text("control released")
    assert state.authority.holder() is None
    page.click("#acquire")
    expect(page.locator("#control-status")).to_contain_text("control held by ann")
    # a new tab of the same operator cannot take it while the first holds it...
    ctx2, tab2, errors2 = new_page(browser)
    tab2.route(f"**:{state.view.port}/**", lambda route: route.abort())
    tab2.goto(url + "/")
    tab2.fill("#token", TOKEN)
    tab2.fill("#operator", "ann")
    tab2.click("#acquire")
    expect(tab2.locator("#control-status")).to_contain_text("control is held by operator 'ann'")
    # ...the first tab closes: its pagehide beacon gives control back at once (no 60 s lapse)
    page.close(run_before_unload=True)
    wait_for(lambda: state.authority.holder() is None, timeout=60)
    tab2.click("#acquire")
    expect(tab2.locator("#control-status")).to_contain_text("control held by ann")
    expect(tab2.locator("#messages")).to_contain_text("ann released control (the console's page closed)")
    free_control(state)
    ctx.close()
    ctx2.close()
    assert not errors and not errors2, errors + errors2


def test_a_reload_restores_log_charts_and_track_and_other_operators_appear(browser, server):
    from playwright.sync_api import expect

    state, url = server
    free_control(state)
    ctx, page, errors = new_page(browser)
    page.route(f"**:{state.view.port}/**", lambda route: route.abort())
    # a hover long enough to reload and land it from another tab (the simulator flies at 8 x)
    state.missions.save("long_hover", {"name": "long_hover", "kind": "waypoints", "duration_s": 3600.0,
                                       "land_at_end": False,
                                       "waypoints": [{"x_m": 0.0, "y_m": 0.0, "height_m": 0.5, "wait_s": 3000.0}]})
    operator_login(page, url, "pilot")
    on_the_ground(state, page)
    page.reload()                                   # the mission list with long_hover
    expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=60000)
    page.select_option("#mission-list", "long_hover")
    page.click("#arm")
    expect(page.locator("#command-status")).to_contain_text("Armed long_hover", timeout=60000)
    page.click("#takeoff")
    expect(page.locator("#fsm")).to_have_attribute("data-state", "hover_at_waypoint", timeout=TIMEOUT_MS)
    wait_for(lambda: page.evaluate("track.length") > 20, timeout=120)
    # the station's memory samples at its own rate (history_rate_hz, below the live frames'): wait until it
    # holds more of this flight than the page will be asked to show, so the check below is the restore's
    remembered = ("api('GET', '/api/telemetry/recent?seconds=300')"
                  ".then((r) => r.recording.filter((x) => x && x === trackRecording).length)")
    wait_for(lambda: page.evaluate(remembered) > 30, timeout=120)
    page.reload()
    expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=60000)
    # the log came back from the station, with who did what; the charts and the track from its memory
    # (the log and the memory are fetched side by side: either may come first)
    expect(page.locator("#messages")).to_contain_text("qb1: take off (long_hover) (pilot)")
    expect(page.locator("#messages")).to_contain_text("qb1: taking off (long_hover)")
    wait_for(lambda: page.evaluate("buf.length") > 20 and page.evaluate("track.length") > 20, timeout=30)
    assert page.evaluate("buf[buf.length - 1].t - buf[0].t") > 1.0
    expect(page.locator("#control-status")).to_contain_text("control held by pilot again")
    # another operator, in another tab, lands it: the pilot's console says so, naming them
    ctx2, other, errors2 = new_page(browser)
    other.route(f"**:{state.view.port}/**", lambda route: route.abort())
    other.goto(url + "/")
    other.fill("#token", TOKEN)
    other.fill("#operator", "bob")
    other.click("#land")
    expect(page.locator("#messages")).to_contain_text("qb1: land (bob)", timeout=60000)
    expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=TIMEOUT_MS)
    expect(page.locator("#messages")).to_contain_text("qb1: landed (a land command)", timeout=60000)
    # the flight ended and its recording closed: the map keeps its ground track
    wait_for(lambda: state.session.recording_name is None or not page.evaluate("lastFrame && lastFrame.recording"),
             timeout=120)
    n = page.evaluate("track.length")
    page.wait_for_timeout(500)
    assert n > 20 and page.evaluate("track.length") >= n
    free_control(state)
    ctx2.close()
    ctx.close()
    assert not errors and not errors2, errors + errors2
