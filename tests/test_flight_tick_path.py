"""The per-tick path (`Flight.tick`: tick_next's entry point on arguments bound once) flies as the compiled loop.

No timing here: docs/experiments/speed.md, "The per-tick path (issue 25 item 4)", has the figures.
"""
import numpy as np

from sim.flight import Flight
from sim.guidance import waypoints as W
from sim.guidance.waypoints import Waypoint
from sim.sensors import NoiseSource


def _flight(block=None):
    f = Flight(waypoints=[Waypoint(0.2, -0.1, 0.6)], seed=4)
    if block is not None:
        f.noise = NoiseSource(4, block=block)
    f.set_input("throttle", 0.8)
    return f


def test_single_ticks_fly_the_compiled_loop_bit_for_bit_across_noise_blocks():
    a, b = _flight(block=50), _flight()
    rows = np.array([a.tick() for _ in range(400)])   # eight noise blocks used up on the per-tick path
    assert np.array_equal(rows, b.run(2.0), equal_nan=True)
    assert np.array_equal(a.x, b.x)


def test_ticks_and_runs_mixed_take_the_noise_stream_in_order():
    a, b = _flight(block=64), _flight()
    rows = []
    for k in range(60):
        rows.append(a.tick()[None, :] if k % 3 else a.run(0.005 * (k % 5 + 1)))   # run() draws new blocks
    rows = np.vstack(rows)
    assert np.array_equal(rows, b.run(0.005 * len(rows)), equal_nan=True)


def test_an_array_replaced_between_ticks_is_flown_at_the_next_tick():
    a, b = _flight(), _flight()
    a.run(1.0)
    b.run(1.0)
    a.tick()
    b.tick()
    g = a.gains_cfg.model_copy(deep=True)
    a.set_gains(g)                                    # a new gains array: the bound arguments are dropped
    a.set_waypoints([Waypoint(0.0, 0.3, 0.9)])
    b.set_gains(g)
    b.set_waypoints([Waypoint(0.0, 0.3, 0.9)])
    a.inp = a.inp.copy()                              # any of the tick's arrays, by plain assignment
    b.inp = b.inp.copy()
    rows = np.array([a.tick() for _ in range(300)])
    assert np.array_equal(rows, b.run(1.5), equal_nan=True)
    assert a.fm[W.FM_WP] == b.fm[W.FM_WP] and np.array_equal(a.x, b.x)


def test_a_new_block_retires_the_old_cursor():
    src = NoiseSource(1, block=8)
    src.take(6)
    old = src.at
    src.take(5)                                       # past the block: a fresh one
    assert old[0] == NoiseSource.RETIRED and src.at is not old and src.i == 5
