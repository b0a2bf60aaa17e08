"""Every transition of the waypoint state machine (gnc.md), the failsafes and their precedence."""
import math

import numpy as np
import pytest

from sim.guidance import waypoints as W

DT = 0.005
WPS = np.array([[0.0, 0.0, 0.5, 0.0, 2.0],
                [1.0, 0.0, 0.5, 0.5, 1.0]])


class Fsm:
    def __init__(self, land_at_end=False, wps=WPS):
        self.fp = W.fsm_params(W.load_fsm_config(), land_at_end)
        self.fm = np.zeros(W.NFM)
        self.inp = np.zeros(W.NIN)
        self.out = np.zeros(W.NFO)
        self.wps = wps
        self.pos = [0.0, 0.0, 0.15, 0.0]
        self.mocap_age = 0.0

    def run(self, seconds):
        for _ in range(int(round(seconds / DT))):
            W.fsm_step(self.fm, self.fp, self.wps, self.inp, *self.pos, self.mocap_age, DT, self.out)
        return int(self.fm[W.FM_STATE])

    def airborne_at_wp0(self):
        self.inp[W.IN_THROTTLE] = 0.5
        self.run(3.1)
        self.pos = [0.0, 0.3, 0.5, 0.0]          # 0.3 m from waypoint 0: stays in "go to waypoint"
        assert self.run(1.1) == W.ST_GOTO
        return self


def test_initialize_waits_3s_and_throttle():
    f = Fsm()
    f.inp[W.IN_THROTTLE] = 0.5
    assert f.run(2.9) == W.ST_INIT
    assert f.out[W.FO_MOTORS] == 0
    assert f.run(0.2) == W.ST_TAKEOFF
    g = Fsm()
    assert g.run(5.0) == W.ST_INIT          # no throttle: stays


def test_takeoff_needs_height_held_1s():
    f = Fsm()
    f.inp[W.IN_THROTTLE] = 0.5
    f.run(3.1)
    assert f.out[W.FO_CMD_H] == 0.5 and f.out[W.FO_PHASE] == 1
    f.pos = [0, 0, 0.45, 0]
    assert f.run(0.9) == W.ST_TAKEOFF
    f.pos = [0, 0, 0.30, 0]                  # leaves the band: the hold restarts
    f.run(0.1)
    f.pos = [0, 0, 0.45, 0]
    assert f.run(0.9) == W.ST_TAKEOFF
    assert f.run(0.2) in (W.ST_GOTO, W.ST_HOVER)


def test_goto_hover_next_waypoint_and_continuous_hover():
    f = Fsm().airborne_at_wp0()
    f.pos = [0.0, 0.05, 0.5, 0.0]
    assert f.run(DT) == W.ST_HOVER           # within 0.1 m of waypoint 0
    assert f.run(1.9) == W.ST_HOVER          # wp_wait_time 2 s
    assert f.run(0.2) == W.ST_GOTO and f.fm[W.FM_WP] == 1
    f.pos = [0.95, 0.0, 0.5, 0.0]            # 5 cm away
    assert f.run(DT) == W.ST_HOVER
    assert f.run(1.1) == W.ST_CONT_HOVER
    assert f.run(10.0) == W.ST_CONT_HOVER    # stays until the operator lands
    assert f.out[W.FO_CMD_YAW] == pytest.approx(0.5)


def test_position_error_over_tolerance_keeps_going():
    f = Fsm().airborne_at_wp0()
    f.pos = [0.0, 0.11, 0.5, 0.0]
    assert f.run(1.0) == W.ST_GOTO


@pytest.mark.parametrize("trigger, reason", [
    (lambda f: f.inp.__setitem__(W.IN_LAND, 1), W.LAND_COMMAND),
    (lambda f: f.inp.__setitem__(W.IN_THROTTLE, 0.05), W.LAND_THROTTLE),
    (lambda f: setattr(f, "mocap_age", 0.6), W.LAND_MOCAP_LOST),
    (lambda f: f.inp.__setitem__(W.IN_LINK_TIMEOUT, 1), W.LAND_LINK_TIMEOUT),
])
def test_landing_triggers(trigger, reason):
    f = Fsm().airborne_at_wp0()
    trigger(f)
    assert f.run(DT) == W.ST_LANDING
    assert f.fm[W.FM_LAND_REASON] == reason
    assert f.out[W.FO_CMD_H] == 0 and f.out[W.FO_MOTORS] == 1 and f.out[W.FO_PHASE] == 2


def test_mocap_lost_landing_descends_level():
    f = Fsm().airborne_at_wp0()
    f.mocap_age = 0.6
    f.run(0.1)
    assert f.out[W.FO_POS_CTRL] == 0


def test_landed_after_hold_stops_motors():
    f = Fsm().airborne_at_wp0()
    f.inp[W.IN_LAND] = 1
    f.run(0.5)
    f.pos = [0, 0, 0.15, 0]
    assert f.run(0.9) == W.ST_LANDING
    assert f.run(0.2) == W.ST_LANDED
    assert f.out[W.FO_MOTORS] == 0


def test_mission_end_lands_when_asked():
    f = Fsm(land_at_end=True).airborne_at_wp0()
    f.pos = [0.0, 0.0, 0.5, 0.0]
    f.run(2.2)
    f.pos = [1.0, 0.0, 0.5, 0.0]
    f.run(1.2)
    assert f.run(DT) == W.ST_LANDING and f.fm[W.FM_LAND_REASON] == W.LAND_MISSION_END


def test_abort_beats_everything():
    f = Fsm().airborne_at_wp0()
    f.inp[W.IN_LAND] = 1
    f.inp[W.IN_LINK_TIMEOUT] = 1
    f.inp[W.IN_ABORT] = 1
    assert f.run(DT) == W.ST_ABORTED
    assert f.out[W.FO_MOTORS] == 0
    f.inp[W.IN_ABORT] = 0
    assert f.run(1.0) == W.ST_ABORTED        # absorbing


def test_link_timeout_outranks_land_command():
    f = Fsm().airborne_at_wp0()
    f.inp[W.IN_LAND] = 1
    f.inp[W.IN_LINK_TIMEOUT] = 1
    f.run(DT)
    assert f.fm[W.FM_LAND_REASON] == W.LAND_LINK_TIMEOUT


def test_failsafes_ignored_on_the_ground():
    f = Fsm()
    f.mocap_age = 10.0
    f.inp[W.IN_LINK_TIMEOUT] = 1
    assert f.run(1.0) == W.ST_INIT


def test_rate_limiter_and_command_limits():
    wps = np.array([[0.0, 0.0, 0.5, 0.0, 0.0], [5.0, -5.0, 3.0, math.radians(179), 0.0]])
    f = Fsm(wps=wps).airborne_at_wp0()
    f.pos = [0.0, 0.0, 0.5, 0.0]
    f.run(DT)                     # -> hover wp0
    f.run(DT)                     # -> goto wp1
    x0 = f.out[W.FO_CMD_X]
    f.run(DT)
    assert f.out[W.FO_CMD_X] - x0 == pytest.approx(10.0 * DT)      # 10 m/s rate limiter
    f.run(6.0)                    # the heading slews at 30 deg/s
    assert f.out[W.FO_CMD_X] == 2.0 and f.out[W.FO_CMD_Y] == -2.0  # x, y within +-2 m
    assert f.out[W.FO_CMD_H] == 2.0                                # height within 0..2 m
    assert f.out[W.FO_CMD_YAW] == pytest.approx(math.radians(170))  # heading within +-170 deg


def test_trajectory_guidance_source():
    f = Fsm().airborne_at_wp0()
    f.inp[W.IN_GUIDANCE] = 1
    f.inp[W.IN_REF:W.IN_REF + 10] = [0.3, -0.2, 0.8, 0.1, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0]
    f.run(1.0)
    assert f.out[W.FO_CMD_X] == pytest.approx(0.3) and f.out[W.FO_CMD_H] == pytest.approx(0.8)
    assert f.out[W.FO_AX_FF] == pytest.approx(0.5) and f.out[W.FO_VX_FF] == pytest.approx(0.1)
