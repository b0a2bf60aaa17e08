"""The operator console end to end in a real headless Chromium (Debian's /usr/bin/chromium, driven by Playwright).

One server (embedded simulator at 8 x real time) for the module; each test is one operator flow:
layout at 1280 x 800 and 390 px, a flight with its progress and messages, gains, recordings,
diagnosis jobs, health lights, an IDVD flight's plan progress, QGroundControl plans, /docs offline,
and what a reload keeps.  Every wait is for a condition, with a bounded timeout.
"""
import json
import sys
from pathlib import Path

import pytest
import yaml

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed (.ci/run installs it)")]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]
ROOT = Path(__file__).resolve().parent.parent
ACTION_TIMEOUT_MS = 180_000
sys.path.insert(0, str(ROOT / "docs"))
from screenshots import TOKEN, operator_login, start_server  # noqa: E402  the same in-process server the README's screenshots use


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    state, url, stop = start_server(tmp_path_factory.mktemp("e2e"), speed=8.0, view=True)
    yield state, url
    stop()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def light_context(browser, server, **kw):
    """A browser context without the 3D view's WebGL app, which software rendering makes the costliest
    part of every page; the iframe keeps its place in the layout, and the view has its own tests."""
    state, _ = server
    ctx = browser.new_context(**kw)
    if state.view:
        ctx.route(f"**:{state.view.port}/**", lambda route: route.abort())
    return ctx


@pytest.fixture
def page(browser, server):
    ctx = light_context(browser, server, viewport={"width": 1280, "height": 800})
    # a click waits for its element to be actionable; on a loaded machine that can take longer than
    # Playwright's 30 s default, so every action gets a generous bound (each wait is still for a condition)
    ctx.set_default_timeout(ACTION_TIMEOUT_MS)
    pg = ctx.new_page()
    errors = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    release_control(pg, server)
    ctx.close()
    assert not errors, errors


def release_control(pg, server):
    """Give back the lease this tab holds (a lease is never re-issued by name: the next test's tab needs it free)."""
    state, _ = server
    try:
        lease = pg.evaluate("sessionStorage.getItem('qball.lease')")
    except Exception:  # noqa: BLE001 - a closed page holds nothing
        lease = None
    if lease:
        state.authority.release(lease)


def login(page, url):
    operator_login(page, url, "e2e")


def wait_landed_or_idle(state, page):
    from playwright.sync_api import expect
    if page.locator("#fsm").get_attribute("data-state") not in ("landed", "aborted", "initialize"):
        page.click("#land")
        expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=120000)


def test_layout_fits_desktop_and_phone_and_the_view_grows(browser, server):
    _, url = server
    ctx = light_context(browser, server, viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    page.goto(url + "/")
    page.wait_for_selector("#gains details", state="attached")
    assert page.evaluate("document.documentElement.scrollWidth") <= 1280
    box = page.locator("#viser").bounding_box()
    assert box["width"] >= 600 and box["height"] >= 400           # not a 310 px strip
    for sel in ("#adi", "#map", "#mission-list", "#takeoff"):
        b = page.locator(sel).bounding_box()
        assert b["x"] + b["width"] <= 1280 and b["y"] < 800, sel    # instruments and commands above the fold
    page.select_option("#view-size", "max")
    box = page.locator("#viser").bounding_box()
    assert box["width"] >= 1240 and box["height"] >= 700
    page.reload()                                                 # the choice survives a reload
    page.wait_for_selector("#gains details", state="attached")
    assert page.locator("#view-size").input_value() == "max" and page.locator("#viser").bounding_box()["width"] >= 1240
    page.click("#view-close")
    assert page.locator("#viser").bounding_box()["width"] < 1000
    ctx.close()
    phone = light_context(browser, server, viewport={"width": 390, "height": 844})
    p = phone.new_page()
    p.goto(url + "/")
    p.wait_for_selector("#gains details", state="attached")
    for tab in ("telemetry", "gains", "recordings", "diagnosis", "files"):
        p.click(f"[data-tab={tab}]")
        assert p.evaluate("document.documentElement.scrollWidth") <= 390, tab
    assert p.locator("#viser").bounding_box()["width"] >= 340
    phone.close()


def test_operator_flies_a_mission_sees_progress_and_the_console_remembers(page, server):
    from playwright.sync_api import expect
    from sim.mission import MISSION_DIR

    state, url = server
    login(page, url)
    mission = yaml.safe_load((MISSION_DIR / "scenario1.yaml").read_text())
    mission["name"] = "e2e_scenario1"
    mission["land_at_end"] = False            # hover on at the end (the station would land it otherwise)
    page.click("[data-tab=files]")
    page.fill("#mission-text", yaml.safe_dump(mission, sort_keys=False))
    page.click("#upload")
    expect(page.locator("#upload-status")).to_have_text("stored e2e_scenario1")
    expect(page.locator("#mission-list")).to_have_value("e2e_scenario1")
    # a bad mission is refused naming the field, in words
    bad = dict(mission, name="e2e_bad", waypoints=[{"x_m": 9.0, "y_m": 0.0, "height_m": 0.5}])
    page.fill("#mission-text", yaml.safe_dump(bad))
    page.click("#upload")
    expect(page.locator("#upload-status")).to_contain_text("waypoints[0].x_m")
    expect(page.locator("#upload-status")).to_contain_text("9.0 m is outside the flyable zone")
    page.click("#arm")
    expect(page.locator("#command-status")).to_contain_text("Armed e2e_scenario1", timeout=20000)
    page.click("#takeoff")
    expect(page.locator("#command-status")).to_contain_text("Taking off: throttle stick at 60 %")
    # the station's log has it, with who sent it (every console shows it)
    expect(page.locator("#messages")).to_contain_text("qb1: take off (e2e_scenario1) (e2e)")
    expect(page.locator("#command-status")).not_to_contain_text("{")          # no raw JSON
    expect(page.locator("#progress-text")).to_contain_text("waypoint 1 of 3", timeout=90000)
    expect(page.locator("#wp")).to_have_text("waypoint 1 of 3")
    expect(page.locator("#wp")).to_have_attribute("data-wp", "2", timeout=90000)
    expect(page.locator("#fsm")).to_have_attribute("data-state", "continuous_hover", timeout=60000)
    expect(page.locator("#progress-text")).to_contain_text("mission done")
    expect(page.locator("#fsm")).to_have_text("state: hovering")
    # the map has drawn the track: pixels other than the background along the first leg
    inked = page.evaluate("""() => { const c = document.getElementById('map'); const d = c.getContext('2d')
        .getImageData(0, 0, c.width, c.height).data; let n = 0;
        for (let i = 0; i < d.length; i += 4) if (d[i] < 60 && d[i + 1] < 60 && d[i + 2] < 60) n++; return n; }""")
    assert inked > 50
    # a reload keeps the token (this tab's session), the mission, the tab and the lease
    page.click("[data-tab=gains]")
    page.reload()
    expect(page.locator("#conn")).to_have_text("telemetry: live", timeout=30000)
    assert page.locator("#token").input_value() == TOKEN
    expect(page.locator("#mission-list")).to_have_value("e2e_scenario1")
    expect(page.locator("#tab-gains")).to_be_visible()
    page.click("#land")
    expect(page.locator("#command-status")).to_have_text("Landing at the current position.")
    expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=120000)


def test_gains_by_loop_with_units_bounds_sliders_and_apply_at_hand(page, server):
    from playwright.sync_api import expect
    from sim.control import gains as G

    state, url = server
    login(page, url)
    page.click("[data-tab=gains]")
    groups = page.locator("#gains details summary").all_inner_texts()
    assert any(t.startswith("Height loop") for t in groups) and any(t.startswith("Position loop") for t in groups)
    row = page.locator(".gain", has=page.locator("input[name='limits.vlimit']"))
    expect(row.locator(".bounds")).to_have_text("m/s · > 0, ≤ 5")
    apply_box = page.locator("#apply-gains").bounding_box()
    assert apply_box["y"] + apply_box["height"] < 800                   # Apply without scrolling
    # the slider drives the number
    row.locator("input[type=range]").evaluate("(r) => { r.value = '0.45'; r.dispatchEvent(new Event('input')); }")
    expect(page.locator("input[name='limits.vlimit']")).to_have_value("0.45")
    expect(page.locator("#gains-changes")).to_have_text("1 change not applied yet")
    page.fill("input[name='limits.vlimit']", "0.55")
    page.dispatch_event("input[name='limits.vlimit']", "input")
    page.click("#apply-gains")
    expect(page.locator("#gains-status")).to_contain_text("applied, in force now: limits.vlimit = 0.55")
    assert state.session.vehicle.g[G.G_VLIMIT] == 0.55
    expect(page.locator("#gains-changes")).to_have_text("no changes")
    # the live response is plotted beside the gains
    expect(page.locator("#response-height canvas")).to_be_visible()
    # out of bounds: marked on the page, refused by the server naming the field
    page.fill("input[name='limits.tlimit']", "-3")
    page.dispatch_event("input[name='limits.tlimit']", "input")
    expect(page.locator("#gains-changes")).to_contain_text("limits.tlimit must be > 0")
    page.click("#apply-gains")
    expect(page.locator("#gains-status")).to_contain_text("rejected, the old gains stay in force:\nlimits.tlimit")
    assert state.session.gains.limits.tlimit > 0
    page.click("#revert-gains")
    expect(page.locator("input[name='limits.tlimit']")).to_have_value(str(state.session.gains.limits.tlimit))


def test_recordings_browser_plots_a_flight_and_exports_mcap(page, server):
    from playwright.sync_api import expect

    state, url = server
    login(page, url)
    page.click("[data-tab=recordings]")
    row = page.locator("#recordings tr", has_text="e2e_scenario1").first
    expect(row.locator(".badge")).to_have_count(0, timeout=30000)      # finished
    row.locator(".name").click()
    expect(page.locator("#rec-title")).to_contain_text("e2e_scenario1", timeout=60000)
    expect(page.locator("#rec-detail .rec-summary")).to_contain_text("mission e2e_scenario1")
    assert page.locator("#rec-charts .chart").count() == 6
    head = row.locator("a", has_text="MCAP").get_attribute("href")
    # the export needs the operator token: fetched with the console's own headers, as its download link does
    magic = page.evaluate("async (u) => { const b = new Uint8Array(await (await fetch(u, { headers: headers(false) }))"
                          ".arrayBuffer()); return Array.from(b.slice(0, 8)); }", head)
    assert bytes(magic) == b"\x89MCAP0\r\n"
    page.reload()                                                       # the chosen flight is shown again
    expect(page.locator("#rec-title")).to_contain_text("e2e_scenario1", timeout=60000)


def test_two_diagnosis_jobs_each_with_its_own_panel_and_report(page, server, tmp_path):
    from playwright.sync_api import expect

    state, url = server
    login(page, url)
    page.click("[data-tab=diagnosis]")
    bad = tmp_path / "bad_flight.csv"
    bad.write_text("t,pwm1\n0,0.05\n")
    page.set_input_files("#diag-file", str(bad))
    page.click("#diag-upload")
    page.click("[data-tab=recordings]")
    row = page.locator("#recordings tr", has_text="e2e_scenario1").first
    row.locator("button", has_text="diagnose").click()
    failed = page.locator(".job", has_text="bad_flight.csv")
    expect(failed).to_have_attribute("data-status", "failed", timeout=120000)
    expect(failed.locator(".state")).to_contain_text("bad_flight.csv: missing required column")
    good = page.locator(".job", has_text="e2e_scenario1")
    expect(good).to_have_attribute("data-status", "done", timeout=300000)
    expect(failed).to_have_attribute("data-status", "failed")         # not hidden by the other's "done"
    good.locator(".open-report").click()
    frame = good.locator("iframe")
    expect(frame).to_be_visible()
    expect(page.frame_locator(".job iframe").locator("body")).to_contain_text("e2e_scenario1", timeout=30000)
    page.reload()                                                       # the jobs come back after a reload
    page.click("[data-tab=diagnosis]")
    expect(page.locator(".job")).to_have_count(2, timeout=30000)


def test_health_lights_mean_something(page, server):
    from playwright.sync_api import expect

    state, url = server
    ticks = {"n": 0}

    def console_config(route):
        cfg = json.loads(route.fetch().text())
        cfg["battery"].update(warn_v=20.0, critical_v=19.0)          # every voltage is now critically low
        route.fulfill(json=cfg)

    def status(route):
        body = json.loads(route.fetch().text())
        ticks["n"] += 1
        body["loop"]["deadline_misses"] = 1000 * ticks["n"]          # 1000 late ticks a second: red
        body["loop"]["ticks"] = 2000 * ticks["n"]
        route.fulfill(json=body)
    page.route("**/api/console/config", console_config)
    page.route("**/api/status", status)
    page.goto(url + "/")
    expect(page.locator("#battery")).to_have_class("pill bad blink", timeout=30000)
    expect(page.locator("#battery")).to_contain_text("LAND NOW")
    expect(page.locator("#messages")).to_contain_text("Battery critical")
    expect(page.locator("#loop")).to_have_class("pill bad", timeout=30000)
    expect(page.locator("#mocap")).to_have_class("pill ok")
    expect(page.locator("#link")).to_have_text("link: ok (embedded simulator)")


def test_idvd_flight_shows_plan_progress_on_map_and_progress_line(page, server):
    from playwright.sync_api import expect

    state, url = server
    login(page, url)
    wait_landed_or_idle(state, page)
    page.select_option("#mission-list", "idvd_obstacle")
    page.click("#arm")
    expect(page.locator("#command-status")).to_contain_text("Armed idvd_obstacle: plan ready", timeout=180000)
    expect(page.locator("#progress-text")).to_contain_text("planned")
    page.click("#takeoff")
    expect(page.locator("#progress-text")).to_contain_text("plan time", timeout=180000)
    expect(page.locator("#progress-text")).to_contain_text("arrival in")
    expect(page.locator("#progress-text")).to_contain_text("plan flown, arrived", timeout=180000)
    ov = page.evaluate("async () => (await fetch('/api/mission/overview')).json()")
    assert len(ov["plan"]["path"]) > 10 and ov["obstacles"]
    page.click("#land")
    expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=120000)


def test_qgroundcontrol_plans_in_and_out(page, server, tmp_path):
    from playwright.sync_api import expect

    state, url = server
    login(page, url)
    page.click("[data-tab=files]")
    page.select_option("#mission-list", "scenario1")
    href = page.locator("#plan-export").get_attribute("href")
    plan = page.evaluate("async (u) => (await fetch(u)).json()", href)
    # take-off, three waypoints; no end item: scenario1 ends as the station's settings say (land_at_end null)
    assert plan["fileType"] == "Plan" and [i["command"] for i in plan["mission"]["items"]] == [22, 16, 16, 16]
    f = tmp_path / "lab square.plan"
    f.write_text(json.dumps(plan))
    page.set_input_files("#plan-file", str(f))
    page.click("#plan-import")
    expect(page.locator("#plan-status")).to_contain_text("imported lab square.plan as mission lab_square (3 waypoints, "
                                                         "ends as the station's settings say)")
    expect(page.locator("#mission-list")).to_have_value("lab_square")
    # the round trip keeps what the mission does: null land_at_end ("land at mission end", the station's
    # setting) and the holds (issue 24: it came back false and the copy hovered on after its end)
    back, orig = state.missions.load("lab_square"), state.missions.load("scenario1")
    assert back["land_at_end"] is None and [w["wait_s"] for w in back["waypoints"]] == [w["wait_s"] for w in orig["waypoints"]]
    # what the station does not act on is dropped and named
    cam = json.loads(json.dumps(plan))
    cam["mission"]["items"].insert(2, {"type": "SimpleItem", "command": 206, "frame": 2, "params": [1, 0, 0, 0, 0, 0, 0]})
    c = tmp_path / "camera.plan"
    c.write_text(json.dumps(cam))
    page.set_input_files("#plan-file", str(c))
    page.click("#plan-import")
    expect(page.locator("#plan-status")).to_contain_text("dropped, not flown:\nmission.items[2]: command 206 (DO_SET_CAM_TRIGG_DIST)")
    plan["mission"]["items"][1]["frame"] = 3
    g = tmp_path / "gps.plan"
    g.write_text(json.dumps(plan))
    page.set_input_files("#plan-file", str(g))
    page.click("#plan-import")
    expect(page.locator("#plan-status")).to_contain_text("gps.plan refused: mission.items[1].frame: 3 (MAV_FRAME_GLOBAL_RELATIVE_ALT)")


def test_docs_render_with_no_network(browser, server):
    from playwright.sync_api import expect

    _, url = server
    ctx = browser.new_context()
    outside = []

    def only_local(route):
        if route.request.url.startswith(url):
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()
    ctx.route("**/*", only_local)
    page = ctx.new_page()
    page.goto(url + "/docs")
    expect(page.locator(".swagger-ui .info .title")).to_contain_text("Qball-X4 ground control station", timeout=30000)
    expect(page.locator(".opblock").first).to_be_visible()
    ctx.close()
    assert not outside, outside


def test_interlocks_confirm_abort_shortcuts_heartbeat_and_lease_lost_banner(page, server):
    """Abort asks first (key A, Esc cancels), L lands, a refused guidance switch says why and shows what flies,
    the page's heartbeat keeps the lease, and when another operator takes control the banner says so while
    Land still works (the token alone)."""
    from playwright.sync_api import expect

    state, url = server
    auth = state.authority
    lease_s = auth.lease_s
    auth.lease_s = 8.0                   # the page reads it at start: a heartbeat every 2 s
    thief = None
    try:
        login(page, url)
        wait_landed_or_idle(state, page)
        page.select_option("#mission-list", "hover")
        page.click("#arm")
        expect(page.locator("#command-status")).to_contain_text("Armed hover", timeout=60000)
        page.select_option("#guidance", "1")
        expect(page.locator("#command-status")).to_contain_text("guidance refused: no trajectory to follow")
        expect(page.locator("#guidance")).to_have_value("0")
        # the heartbeat renews the lease with no command sent
        for _ in range(2):
            with page.expect_request("**/api/control/heartbeat", timeout=60000):
                pass
        assert auth.holder()["operator"] == "e2e"
        # Abort: key A opens the confirmation, Esc closes it and nothing is sent
        page.evaluate("document.activeElement && document.activeElement.blur()")     # not typing in a field
        page.keyboard.press("a")
        expect(page.locator("#abort-confirm")).to_be_visible()
        page.keyboard.press("Escape")
        expect(page.locator("#abort-confirm")).to_be_hidden()
        expect(page.locator("#messages")).not_to_contain_text("abort, motors off")
        assert page.locator("#fsm").get_attribute("data-state") != "aborted"
        page.click("#abort")
        expect(page.locator("#abort-confirm")).to_be_visible()
        page.click("#abort-yes")
        expect(page.locator("#command-status")).to_have_text("Abort: motors stopped.")
        expect(page.locator("#fsm")).to_have_attribute("data-state", "aborted", timeout=60000)
        # another operator takes control: the banner says so
        auth.release(page.evaluate("sessionStorage.getItem('qball.lease')"))
        thief = auth.acquire("thief")
        expect(page.locator("#lease-banner")).to_be_visible(timeout=60000)
        expect(page.locator("#lease-banner")).to_contain_text("Control lost")
        expect(page.locator("#lease-banner")).to_contain_text("thief")
        # and Land still goes through, from the keyboard
        page.evaluate("document.activeElement && document.activeElement.blur()")
        page.keyboard.press("l")
        # aborted, it is on the ground: Land disarms it (the recording closes, no mission armed)
        expect(page.locator("#command-status")).to_contain_text("On the ground: disarmed")
    finally:
        if thief is not None:
            auth.release(thief.id)
        auth.lease_s = lease_s
