"""The console with the 3D view loaded: the loops' late ticks and the console's click-to-feedback per view mode.

    python bench/bench_console_view.py [--seconds 20] [--vehicles 2] [--chromium /usr/bin/chromium]

A station on the embedded simulator at real speed (in this process, as docs/screenshots.py starts it, with the
loops' deadlines kept as `qball serve` keeps them: backend/deadlines.py), two
vehicles hovering on a long mission, and a console page in headless Chromium with software WebGL
(SwiftShader: no GPU) that loads the 3D view.  For each view mode (off, low rate, full), after a settling
second: every loop's deadline misses over `--seconds`, and the click-to-feedback of a tab switch and of a
REST command (Disarm on an unarmed vehicle: the first change on the page, and the station's answer).
Asserts nothing; loopback only.  Numbers on a shared machine are noisy: compare the modes within one run.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs"))
sys.path.insert(0, str(ROOT / "tests"))

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def post(url, path, body, token, lease=None, vehicle=None):
    q = f"?vehicle={vehicle}" if vehicle else ""
    req = urllib.request.Request(url + path + q, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json", "Authorization": f"Bearer {token}",
                                          **({"X-Control-Lease": lease} if lease else {})})
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--vehicles", type=int, default=2)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from screenshots import TOKEN, start_server
    from test_e2e_console_day import CLICK_TO_FEEDBACK

    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        state, url, stop = start_server(Path(tmp), speed=1.0, view=True, vehicles=args.vehicles, served=True)
        try:
            state.missions.save("bench_hover", {"name": "bench_hover", "kind": "waypoints", "duration_s": 3600.0,
                                                "land_at_end": False, "waypoints": [
                                                    {"x_m": 0.0, "y_m": 0.0, "height_m": 0.5, "wait_s": 3000.0}]})
            lease = post(url, "/api/control/acquire", {"operator": "bench"}, TOKEN)["lease"]
            for name in state.sessions:
                post(url, "/api/vehicle/arm", {"mission": "bench_hover"}, TOKEN, lease, name)
                post(url, "/api/vehicle/takeoff", {}, TOKEN, lease, name)
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=args.chromium, args=ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.set_default_timeout(180_000)
                page.goto(url + "/")
                page.wait_for_selector("#gains details", state="attached", timeout=120000)
                page.fill("#token", TOKEN)
                rows = []
                for mode in ("off", "low", "full"):
                    print(f"mode {mode} ...", file=sys.stderr, flush=True)
                    page.evaluate("(m) => { const s = document.getElementById('view-mode'); s.value = m; "
                                  "s.dispatchEvent(new Event('change')); }", mode)
                    end = time.monotonic() + 60
                    while time.monotonic() < end and (state.view.clients() == 0) != (mode == "off"):
                        time.sleep(0.2)
                    time.sleep(1.0)
                    before = {n: (s.timing.deadline_misses, s.timing.ticks) for n, s in state.sessions.items()}
                    u0 = state.view.updates
                    t_end = time.monotonic() + args.seconds
                    clicks = []
                    while time.monotonic() < t_end:
                        tab, _ = page.evaluate(CLICK_TO_FEEDBACK, ["[data-tab=gains]", "#tab-gains", None])
                        page.evaluate("document.querySelector('[data-tab=telemetry]').click()")
                        ack, answer = page.evaluate(CLICK_TO_FEEDBACK, ["#disarm", "#command-status", "refused"])
                        clicks.append((tab, ack, answer))
                        time.sleep(1.0)
                    misses = {n: (s.timing.deadline_misses - before[n][0], s.timing.ticks - before[n][1])
                              for n, s in state.sessions.items()}
                    med = [sorted(c[i] for c in clicks)[len(clicks) // 2] for i in range(3)]
                    rows.append((mode, misses, state.view.updates - u0, med, len(clicks)))
                browser.close()
            print("loops: " + "; ".join(f"{n} {s.priority}" for n, s in state.sessions.items()))
            print(f"{'mode':5} {'late ticks per vehicle':34} {'scene updates':>13} {'tab ms':>7} {'ack ms':>7} "
                  f"{'answer ms':>9} (medians of n clicks)")
            for mode, misses, updates, med, n in rows:
                late = ", ".join(f"{k} {m}/{t} ({100 * m / max(t, 1):.2f} %)" for k, (m, t) in misses.items())
                print(f"{mode:5} {late:34} {updates:13d} {med[0]:7.0f} {med[1]:7.0f} {med[2]:9.0f} (n={n})")
        finally:
            stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
