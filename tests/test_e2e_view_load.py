"""Opening the console with its 3D view logs no error: no uncaught exception and no failed resource in the page
or in the viser frame, whether or not the operator has entered the token yet.

Once (issue 24): every load logged "Failed to load resource: net::ERR_FILE_NOT_FOUND" for a blob: viser's client
showed the DOP layer's legend (a PNG panel image) through a blob URL and revoked it when the minimized panel
unmounted the image before it loaded (the legend is HTML now, backend/dop_layer.py legend_html); and a page
without the token asked the station for its 3D rate (a 401).  The 3D view is not blocked here, unlike the other
browser tests.  Every wait is for a condition, with a bounded timeout.
"""
from pathlib import Path
import sys
import time

import pytest

CHROMIUM = "/usr/bin/chromium"
pytestmark = [pytest.mark.e2e,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian chromium not installed (.ci/run installs it)")]
ARGS = ["--headless", "--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
        "--disable-component-update", "--disable-sync"]
ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_MS = 180_000
sys.path.insert(0, str(ROOT / "docs"))
from screenshots import TOKEN, start_server  # noqa: E402


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    state, url, stop = start_server(tmp_path_factory.mktemp("view-load"), view=True)
    yield state, url
    stop()


@pytest.mark.parametrize("with_token", [False, True], ids=["no token", "token"])
def test_console_and_3d_view_load_without_errors(server, with_token):
    from playwright.sync_api import sync_playwright

    state, url = server
    problems, connected = [], []
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            ctx = b.new_context(viewport={"width": 1280, "height": 800})
            ctx.set_default_timeout(TIMEOUT_MS)
            if with_token:
                ctx.add_init_script(f"sessionStorage.setItem('qball.token', {TOKEN!r})")
            pg = ctx.new_page()
            pg.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            pg.on("console", lambda m: problems.append(f"console {m.type}: {m.text} ({m.location.get('url')})")
                  if m.type == "error" else None)
            pg.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} ({r.failure})"))
            # the 3D view's frame connects to viser (its worker logs it), then receives the scene and the panel
            with pg.expect_console_message(lambda m: m.text.startswith("Connected!"), timeout=TIMEOUT_MS):
                pg.goto(url + "/")
            # the console's own start: its missions listed (the telemetry light may say "stalled" on a loaded
            # machine with a software-rendered view, which is no error)
            pg.wait_for_function("document.querySelector('#mission-list').options.length > 0", timeout=TIMEOUT_MS)
            end = time.monotonic() + TIMEOUT_MS / 1000
            while state.view.clients() < 1 and time.monotonic() < end:
                time.sleep(0.1)
            assert state.view.clients() >= 1, "viser never saw the page's 3D view"
            view = next(f for f in pg.frames if f":{state.view.port}" in f.url)
            view.locator("canvas").first.wait_for(state="attached", timeout=TIMEOUT_MS)
            # frames drawn after the scene and panel arrived: whatever they load has been asked for by then
            view.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 1000))))")
            pg.evaluate("fetch('/api/status').then(r => r.json())")      # one more round trip on the page
            ctx.close()
        finally:
            b.close()
    assert not problems, "\n".join(problems)
