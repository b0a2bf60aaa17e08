"""The compiled tick frees what it is handed: no memory growth per tick, and the same flight bit for bit.

Issue 21: RSS grew ~0.4 MB/s in the server.  The cause was numba's non-atomic reference counts (sim/__init__.py
`plain_refcounts`), whose decrement returns the old count so no meminfo was ever freed: 19 per `Flight.tick`
(one per array), ~2 kB with the fresh log row.  bench/numba_nonatomic_leak.py reproduces it standalone.
"""
import hashlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from sim.flight import Flight
from sim.guidance.waypoints import Waypoint

# sha256 of a seeded flight's log rows and final state (seeded_flight_digest below), recorded from main at
# 75a13bc, before the reference counts were mended: the mend changes when memory is freed, never a number
MAIN_DIGEST = "b3a7798a0f8c780f78abf39599e686e0693f81b8c0e98e92d921c439b41f2296"
MAIN_X0_HEX = "0x1.568f604d854b1p-2"      # its final x position, m (the same, readable)


def seeded_flight_digest():
    f = Flight(waypoints=[Waypoint(0, 0, 0.5, 0, 2.0), Waypoint(1.0, 0.5, 0.7, 0.3, 1.0)], seed=11)
    f.set_input("throttle", 0.6)
    h = hashlib.sha256()
    h.update(np.array([f.tick() for _ in range(400)]).tobytes())        # the server's path, one tick a call
    h.update(f.run(6.0).tobytes())                                       # compiled loop
    refs = np.zeros((300, 10))
    refs[:, 0] = np.linspace(0, 0.3, 300)
    refs[:, 2] = 0.7
    f.set_input("guidance", 1)
    h.update(f.run_reference(refs).tobytes())
    h.update(np.array([f.tick() for _ in range(200)]).tobytes())
    h.update(f.x.tobytes())
    return h.hexdigest(), float(f.x[0])


def test_seeded_flight_is_bit_identical_to_main():
    digest, x0 = seeded_flight_digest()
    assert x0.hex() == MAIN_X0_HEX
    assert digest == MAIN_DIGEST


PROBE = textwrap.dedent("""
    import gc, os, sim
    import numpy as np
    from numba.core.runtime import rtsys
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    assert sim.plain_refcounts()                  # the configuration the server runs
    def rss():
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    def live():
        s = rtsys.get_allocation_stats()
        return s.mi_alloc - s.mi_free
    f = Flight(waypoints=[Waypoint(0, 0, 0.5, 0, 2.0)], seed=3)
    f.set_input("throttle", 0.6)
    f.run(5.0)
    for _ in range(2000):
        f.tick()
    gc.collect()
    r0, m0 = rss(), live()
    N = 20000
    for _ in range(N):
        f.tick()
    gc.collect()
    print((live() - m0) / N, (rss() - r0) / N)
""")


@pytest.mark.slow
def test_tick_frees_its_meminfos_and_rss_stays_flat():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "NUMBA_NRT_STATS": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    meminfos_per_tick, rss_per_tick = map(float, out.stdout.split())
    assert meminfos_per_tick == 0.0          # numba's own count: every meminfo allocated was freed (was 19)
    assert rss_per_tick < 100.0              # bytes per tick over 20,000 ticks (was ~2,100: 42 MB)
