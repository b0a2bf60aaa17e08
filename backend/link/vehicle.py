"""`LinkVehicle`: a real (or emulated) Qball-X4 over its QuaRC stream, a `sim.vehicle_protocol.Vehicle` as `Flight` is.

The server's 200 Hz loop drives a vehicle through `tick()`, `set_input`,
`set_waypoints`, `set_gains`, `set_reference`, `t`, `state`; this class gives
it the same surface for a vehicle at the other end of a TCP stream, so the
server does not care whether it flies the simulator or a Qball.

Design: where the waypoint state machine runs
---------------------------------------------
The ground station runs it.  Every `tick()` it steps `sim.guidance.waypoints.
fsm_step` (the same compiled machine as onboard the simulator) on the latest
measurements: position and heading from the Optitrack (held at the last valid
sample), height from the vehicle's sonar, the Optitrack age.  The Optitrack is
the station's own NatNet client (`mocap`, backend/natnet/client.py: the lab's
Motive, or `qball emulate --natnet-out`), whose pose is also sent up the
stream (`mocap_*`, `mocap_valid`) for the vehicle's estimator; without one
(an emulator that plays the Optitrack onboard) the pose the vehicle reports is
used and echoed back.  Motion-capture loss (no valid pose for the machine's
`mocap_timeout_s`) lands the vehicle: the machine goes to Landing (land
reason `mocap_lost`), the command says `land`, and the vehicle, sent
`mocap_valid = 0`, counts its own Optitrack timeout too.  It sends the result as position/height/heading commands
`cmd_x, cmd_y, cmd_z, cmd_yaw` (W frame, m, rad) plus `throttle_stick`,
`mode` (the guidance source: 0 set-points for the vehicle's waypoint
controllers, 1 a trajectory reference for its follower, with feed-forward
`cmd_vx` ... `cmd_az` when the layout has them), `land`, `abort` and its own
`fsm_state`.
The vehicle keeps only its inner loops, estimator, mixer and its own
failsafes (Optitrack timeout, link watchdog).  Why here: waypoints, gains of
the mission and the operator's land/abort are edited at the station during a
flight; the thesis' onboard model need not be rebuilt for a new mission; and a
lost link is handled twice, independently (station: its state machine lands;
vehicle: its watchdog lands).

The onboard side's contract (what `qball emulate` implements and a real
onboard model must): take off when `throttle_stick` is up and `fsm_state` is
an airborne state (1-4), climbing to `cmd_z`; fly the commands as `mode`
says; land when `land` = 1; stop the
motors when `abort` = 1; land when no valid command arrived for the watchdog
time.

Trusted motion capture: every frame of the station's Optitrack passes the
plausibility gate (backend/natnet/gate.py) before it is flown on, within the
lab's bounds (`mocap_bounds`, the server settings' view.lab_bounds_m) and the
range the layout can carry; refused frames are counted by reason in
`health()['mocap']['gate']`.  A pose that diverges from the prediction (frames
arrive, none plausible, for the gate's window) is a failsafe: the station
treats the motion capture as lost from then on (the machine lands, reason
`mocap_lost`; the vehicle is sent `mocap_valid = 0`) until a new flight.

Commands always encodable; land and abort always sent: a command vector the
layout cannot carry is never refused silently (the endpoint would go on with
nothing, or, before, with the last one).  A pose field it cannot carry goes up
as "not tracked"; any other field that cannot be carried makes it the land
command (values clamped into their fields, the land flag set) and the
station's machine lands too; each is counted and `health()['commands']` says
so (red for `command_refusal_hold_s`).  `set_input('land'|'abort', 1)` also
sends that command at once on the endpoint's safety path (ahead of queued
messages, kept sent even if the loop stops), not at the next tick.

Link loss: no valid telemetry for `timing.watchdog_s` (default 200 ms) sets the
state machine's `link_timeout` input, so an airborne session goes to Landing
(land reason `link_timeout`).  Before take-off the throttle is held down while
the link is down, so the vehicle cannot be launched blind.

Rows and recording
------------------
`tick()` returns a row of the vehicle file's log row (`sim.flight.log_layout`, the Qball's
`LOG_COLUMNS` for the default vehicle): telemetry fields are
mapped by name, the station's own columns (t, commands, throttle, state
machine, link-timeout and land flags) come from the station, NaN for columns
the vehicle does not send.  With `record_path` the station also records, per
tick, that row plus every telemetry field the row does not hold (a field the
station owns, e.g. the vehicle's own `fsm_state`, as `rx_<name>`; unknown
fields under their own name), every command field as `tx_<name>`, and the
link's state (`link_connected`, `link_ok`, `link_rx_age_s`, `link_rx_new`).
Time `t` is station time: one `dt` per tick.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from backend.link.layout import GAINS_VERSION, Codec, LinkConfig, check_vehicle, load_link_config
from backend.recorder import BackgroundRecorder
from backend.link.stream import StreamEndpoint
from backend.link.watchdog import Watchdog
from backend.natnet.gate import PoseGate, attitude_acceleration
from sim.config import ConfigError, SimConfig, load_sim_config
from sim.control.gains import gains_for
from sim.flight import log_layout
from sim.guidance.waypoints import Waypoint
from sim.guidance import waypoints as W
from sim.vehicle_protocol import MachineArrays, Vehicle

# columns of a tick's row that the station computes, whatever the telemetry says
STATION_COLUMNS = ("t", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw", "throttle_stick", "fsm_state", "wp_index",
                   "guidance", "flag_link_timeout", "flag_land", "land_reason")
LINK_COLUMNS = ("link_connected", "link_ok", "link_rx_age_s", "link_rx_new")
INPUTS = W.INPUT_SLOTS
# command fields filled from the state machine's outputs (W frame, m, rad, m/s, m/s^2)
_FO_FIELDS = {"cmd_x": W.FO_CMD_X, "cmd_y": W.FO_CMD_Y, "cmd_z": W.FO_CMD_H, "cmd_yaw": W.FO_CMD_YAW,
              "cmd_vx": W.FO_VX_FF, "cmd_vy": W.FO_VY_FF, "cmd_ax": W.FO_AX_FF, "cmd_ay": W.FO_AY_FF,
              "cmd_az": W.FO_AZ_FF}
_MOCAP = ("mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw")


class LinkVehicle(MachineArrays, Vehicle):
    """A vehicle on a QuaRC stream (see module doc).  All methods are non-blocking.

    A `Vehicle` (sim/vehicle_protocol.py): no simulator truth in its row, one object for the whole
    session (`new_flight` re-arms it), the gains its layout carries (`gain_paths`), a link (`health`).
    """

    simulated = False
    persistent = True

    def __init__(self, role: str = "server", uri: str | None = None, link: LinkConfig | str | Path | None = None,
                 sim: SimConfig | None = None, waypoints: list[Waypoint] | None = None, fsm=None,
                 land_at_end: bool = False, record_path: str | Path | None = None, rate_factor: float = 1.0,
                 byte_order: str | None = None, gains=None, meta: dict | None = None, peer: str | None = None,
                 mocap=None, mocap_bounds=None, zone=None, zone_edge_m: float = 0.0):
        if not rate_factor > 0:
            raise ValueError(f"rate_factor must be > 0 (got {rate_factor})")
        cfg = link if isinstance(link, LinkConfig) else load_link_config(link)
        if byte_order is not None:
            cfg = cfg.with_byte_order(byte_order)
        self.link = cfg
        self.sim = sim or load_sim_config()
        check_vehicle(cfg, self.sim)
        self.gains_cfg = gains
        self.dt = self.sim.settings.dt_s
        # the row the station records: the vehicle file's log row (its rotors), telemetry fields mapped by name
        self.log_layout = log_layout(self.sim.vehicle.n_rotors)
        self.columns = self.log_layout.names()
        self._col = col = {n: i for i, n in enumerate(self.columns)}
        self.rate_factor = float(rate_factor)
        self.rx = Codec(cfg.qball_to_host, cfg.byte_order)
        self.tx = Codec(cfg.host_to_qball, cfg.byte_order)

        # the station's state machine (same arrays as Flight's)
        self.fp = W.fsm_params(fsm or W.load_fsm_config(), land_at_end)
        self.fm = np.zeros(W.NFM)
        self.inp = np.zeros(W.NIN)
        self.fo = np.zeros(W.NFO)
        self.set_waypoints(waypoints or [])
        # load the compiled state machine now: its first call costs ~0.1 s, too long for a 5 ms tick
        W.fsm_step(np.zeros(W.NFM), self.fp, np.zeros((0, 5)), np.zeros(W.NIN), 0.0, 0.0, 0.0, 0.0, 0.0,
                   self.dt, np.zeros(W.NFO))
        self._manual_link_timeout = 0.0
        self._extra = {n: 0.0 for n in self.tx.names}      # operator-set command fields (sticks, ...)
        self._pos = [0.0, 0.0, 0.0, 0.0]                  # x, y, height, yaw the machine reads
        self._mocap_age = math.inf                       # s since the last valid pose (none yet)
        self._vt_valid = None                            # vehicle time of the last valid pose, s
        self._vt_last = 0.0
        self._mocap_valid = False
        self._telemetry = np.full(self.rx.n, math.nan)
        self._have_telemetry = False
        self._seq = 0
        self._ticks = 0
        self._superseded = 0
        self._tx_rejected = 0
        self._gains_ignored = 0
        # the flyable zone (backend.settings.Zone, or None) and how far outside it a set-point is put on its edge
        self.zone, self.zone_edge_m = zone, zone_edge_m
        self._onto_edge = 0
        self._closed = False
        # gains over the link (layout.py): the carried paths, the version sent and the one the vehicle reports
        self.gain_fields = cfg.gain_fields
        self.gain_paths = tuple(self.gain_fields.values())
        self._i_gains_version = self.rx.index.get(GAINS_VERSION)
        self.gains_version = 1 if self.gain_paths else 0      # the station's gains go up from the first command
        self.gains_confirmed = 0
        if self.gain_paths and self.gains_cfg is None:
            self.gains_cfg = gains_for(self.sim.vehicle)
        self._gain_values = self._carried(self.gains_cfg) if self.gain_paths else {}
        self._i_lost = self.rx.index.get("flag_mocap_lost")
        self._i_valid = self.rx.index.get("mocap_valid")
        self._i_mocap = [self.rx.index[n] if n in self.rx.index else None for n in _MOCAP]
        self._i_sonar = self.rx.index["sonar"]
        self._i_t = self.rx.index.get("t")
        self._i_emulated = self.rx.index.get("emulated")
        # the station's Optitrack (a NatNetClient: latest(), health(), cfg), owned and closed by this vehicle
        self.mocap = mocap
        self._mocap_stale_s = mocap.cfg.stale_s if mocap is not None else math.inf
        self._mocap_pose = np.full(6, math.nan)     # what the station measured (NaN: none fresh)
        self._trusted = None                         # the newest sample the gate trusted
        self._gate_t = 0.0                           # the gate's clock (vehicle s): Motive's stamps, else arrival
        self._gate_last = None                       # (stamp, arrival) of the last sample offered
        self.gate = None
        if mocap is not None:
            self.gate = PoseGate(mocap.cfg.plausibility, _carry_bounds(self.tx, mocap_bounds,
                                                                      mocap.cfg.plausibility.bounds_margin_m))
        self._i_est = (self.rx.index.get("est_roll"), self.rx.index.get("est_pitch"))
        # commands: what had to be refused or replaced (health()['commands'])
        self._cmd_pose_withheld = 0
        self._cmd_landed = 0
        self._cmd_refusal = ""
        self._cmd_refusal_t = -math.inf
        self._last_tx = None                          # the last vector handed to the endpoint
        self._safety_sent = 0
        self._i_land, self._i_abort = self.tx.index.get("land"), self.tx.index.get("abort")
        self._i_fsm = self.tx.index.get("fsm_state")
        self._i_pose_tx = [self.tx.index[n] for n in _MOCAP + ("mocap_valid",) if n in self.tx.index]
        if mocap is not None:
            missing = [n for n in _MOCAP + ("mocap_valid",) if n not in self.tx.index]
            if missing:
                raise ConfigError(f"link config '{cfg.name}': host_to_qball lacks {', '.join(missing)}, needed "
                                  f"to send the Optitrack pose to the vehicle")

        self._endpoint = StreamEndpoint(role, uri or cfg.host_uri, self.rx, self.tx, cfg.timing,
                                        tx_rate_hz=cfg.host_to_qball.rate_hz * self.rate_factor,
                                        name=f"link-{role}", peer=peer,
                                        tx_max_age_s=cfg.timing.tx_max_age_s / self.rate_factor)
        self._watchdog = Watchdog(cfg.timing.watchdog_s / self.rate_factor)
        self._recorder = None
        # with its own Optitrack the station measures the pose columns; the vehicle's report of them is recorded
        own = STATION_COLUMNS + ((_MOCAP + ("flag_mocap_lost",)) if mocap is not None else ())
        self._row_map = [(i, col[n]) for i, n in enumerate(self.rx.names) if n in col and n not in own]
        self._record_extra = [(i, n if n not in col else f"rx_{n}") for i, n in enumerate(self.rx.names)
                              if n not in col or n in own]
        try:
            self._open(role, record_path, meta)
        except BaseException:
            self._endpoint.close()
            if self._recorder:
                self._recorder.close()
            raise

    def _open(self, role: str, record_path, meta: dict | None) -> None:
        cfg = self.link
        if record_path is not None:
            names = list(self.columns) + [n for _, n in self._record_extra] + [f"tx_{n}" for n in self.tx.names] \
                + list(LINK_COLUMNS)
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise ConfigError(f"link config '{cfg.name}': recording columns collide: {', '.join(dup)}")
            m = {"vehicle": self.sim.vehicle.name, "source": "link", "rate_hz": f"{1.0 / self.dt:g}",
                 "link_layout": cfg.name, "link_role": role, "link_uri": str(self._endpoint.uri),
                 "byte_order": cfg.byte_order, "rate_factor": f"{self.rate_factor:g}"}
            m.update(meta or {})
            self._recorder = BackgroundRecorder(record_path, names, m)
        self._endpoint.start()

    # ------------------------------------------------------------------ operator side
    def new_flight(self, waypoints: list[Waypoint]) -> None:
        """Arm a new flight: the station's state machine back to Initialize with these waypoints, inputs cleared.

        The vehicle (or `qball emulate`) restarts its onboard side when it sees Initialize after a landing.
        """
        t = self.fm[W.FM_T]
        self.fm[:] = 0.0
        self.fm[W.FM_T] = t          # station time runs on: the link's recording stays one increasing clock
        for k in (W.IN_THROTTLE, W.IN_LAND, W.IN_ABORT, W.IN_GUIDANCE):
            self.inp[k] = 0.0
        self.set_waypoints(waypoints)
        if self.gate is not None and self.gate.diverged:
            self.gate.reset()            # a diverged track is acquired afresh, on the floor
            self._trusted = None

    def _carried(self, gains) -> dict[str, float]:
        """Command field -> value of the gain it carries."""
        out = {}
        for name, path in self.gain_fields.items():
            v = gains
            for k in path.split("."):
                v = getattr(v, k)
            out[name] = float(v)
        return out

    def gain_errors(self, gains) -> list[dict]:
        """Why these gains cannot go up the link: a carried value outside its field's plausibility limits
        (the vehicle would reject every command), as API error items; empty when they can."""
        errors = []
        for name, value in self._carried(gains).items():
            f = self.tx.layout.field(name)
            if (f.min is not None and value < f.min) or (f.max is not None and value > f.max):
                errors.append({"loc": self.gain_fields[name].split("."), "type": "value_error",
                               "msg": f"{value!r} is outside [{f.min}, {f.max}], what link layout "
                                      f"'{self.link.name}' carries in field {name}"})
        return errors

    def set_gains(self, gains) -> None:
        """Send the carried gains with a new `gains_version` (confirmed when the telemetry reports it).

        A layout without gains keeps them onboard: they are kept for the record, not sent
        (health()['warnings'] says so; the API refuses such a change before it gets here)."""
        self.gains_cfg = gains
        if not self.gain_paths:
            self._gains_ignored += 1
            return
        self._gain_values = self._carried(gains)
        self.gains_version += 1

    def gains_in_force(self) -> bool:
        """True once the vehicle reports the last gains sent (always, for a layout without gains)."""
        return self.gains_confirmed >= self.gains_version

    def set_input(self, name: str, value: float) -> None:
        """throttle | land | abort | link_timeout | guidance (as Flight), or any command field of the layout."""
        if name == "link_timeout":
            self._manual_link_timeout = float(value)      # OR-ed with the watchdog
        elif name in INPUTS:
            self.inp[INPUTS[name]] = float(value)
            if name in ("land", "abort") and float(value) > 0.5:
                self._send_safety(name)
        elif name in self._extra:
            self._extra[name] = float(value)
        else:
            raise KeyError(f"unknown input '{name}': use one of {', '.join(INPUTS)} or a command field of "
                           f"layout '{self.link.name}' ({', '.join(self.tx.names)})")

    # ------------------------------------------------------------------ stepping
    @property
    def uri(self) -> str:
        """The link's URI (its bound port when it listens on port 0)."""
        return f"tcpip://{self._endpoint.uri.host}:{self.port}"

    @property
    def port(self) -> int:
        """The bound port (a server given port 0 gets a free one) or the port connected to."""
        return self._endpoint.port

    def _take_telemetry(self) -> tuple[int, bool]:
        """Take the newest telemetry: (messages since the last tick, link healthy)."""
        seq, values, at = self._endpoint.latest()
        ok = self._watchdog.check(at, time.monotonic())
        new = seq - self._seq
        self._seq = seq
        if new > 0 and values is not None:
            self._superseded += new - 1
            tm = self._telemetry = values
            self._have_telemetry = True
            x = tm[self._i_mocap[0]]
            valid = math.isfinite(x)
            if self._i_lost is not None:
                valid = valid and tm[self._i_lost] < 0.5
            elif self._i_valid is not None:
                valid = valid and tm[self._i_valid] > 0.5
            self._mocap_valid = valid
            # Optitrack age on the vehicle's clock: a late message is the link watchdog's business, not
            # a tracking loss (a stalled link must not read as "Optitrack lost")
            vt = tm[self._i_t] if self._i_t is not None else self._vt_last + new * self.dt
            if self.mocap is None:
                if valid:
                    self._pos[0] = x
                    self._pos[1] = tm[self._i_mocap[1]]
                    self._pos[3] = tm[self._i_mocap[5]]
                    self._mocap_age = 0.0
                    self._vt_valid = vt
                elif self._vt_valid is not None:
                    self._mocap_age = max(vt - self._vt_valid, 0.0)
            self._vt_last = vt
            self._pos[2] = tm[self._i_sonar]
            if self._i_gains_version is not None:
                self.gains_confirmed = int(tm[self._i_gains_version])
        if self.mocap is not None:
            self._take_mocap()
        return new, ok

    def _take_mocap(self) -> None:
        """The station's Optitrack: each new frame judged by the gate; the newest trusted pose and its age
        (vehicle seconds: wall age x rate factor)."""
        accel = self._attitude_accel()
        for sample in self.mocap.drain():
            if not sample.valid:
                continue                      # not tracked: nothing to judge, the age grows
            if not self.gate.offer(sample.position_w, sample.euler[2], self._gate_time(sample), accel):
                self._trusted = sample
        now = time.monotonic()
        if self._gate_last is not None:
            self.gate.check(self._gate_t + (now - self._gate_last[1]) * self.rate_factor)
        sample = self._trusted
        if sample is None or self.gate.diverged:
            # none trusted yet, or the pose diverged from the prediction: motion capture lost (the machine
            # lands at once on an infinite age; the vehicle is sent 'not tracked')
            self._mocap_valid = False
            if self.gate.diverged:
                self._mocap_age = math.inf
            return
        age = (now - sample.arrived_s) * self.rate_factor
        self._mocap_age = age
        self._pos[0], self._pos[1] = sample.position_w[0], sample.position_w[1]
        self._pos[3] = sample.euler[2]
        # a pose a few frames old is still the best there is (the vehicle holds it, as between two samples);
        # older, it goes up as 'not tracked' so the vehicle's own Optitrack timeout counts as well
        self._mocap_valid = age <= self._mocap_stale_s
        self._mocap_pose[:3] = sample.position_w
        self._mocap_pose[3:] = sample.euler

    def _gate_time(self, sample) -> float:
        """The sample's time on the gate's clock: Motive's stamps while they advance (frames that arrive in a
        burst are still their frame period apart), else its arrival."""
        last = self._gate_last
        if last is not None:
            # Motive's stamps while they advance no faster than the frames arrive (plus a lead): stamps that
            # leap ahead must not widen the gate's allowances
            d = sample.stamp_s - last[0]
            da = max(sample.arrived_s - last[1], 0.0) * self.rate_factor
            self._gate_t += d if 0.0 < d <= da + self.gate.cfg.stamp_lead_max_s else da
        self._gate_last = (sample.stamp_s, sample.arrived_s)
        return self._gate_t

    def _attitude_accel(self) -> tuple[float, float]:
        """W horizontal acceleration the vehicle's attitude (its telemetry) commands, for the gate's prediction."""
        ir, ip = self._i_est
        if ir is None or ip is None or not self._have_telemetry:
            return 0.0, 0.0
        return attitude_acceleration(self._telemetry[ir], self._telemetry[ip], self._pos[3])

    def tick(self) -> np.ndarray:
        """One station period: read the latest telemetry, step the state machine, queue the commands.

        Returns the row (`columns` order, NaN where the vehicle sends nothing); never blocks.
        """
        new, link_ok = self._take_telemetry()
        inp = self.inp
        throttle = inp[W.IN_THROTTLE]
        if not link_ok and self.state == W.ST_INIT:
            inp[W.IN_THROTTLE] = 0.0                      # no launch without a link
        inp[W.IN_LINK_TIMEOUT] = 1.0 if (not link_ok or self._manual_link_timeout > 0.5) else 0.0
        W.fsm_step(self.fm, self.fp, self.wps, inp, self._pos[0], self._pos[1], self._pos[2], self._pos[3],
                   self._mocap_age, self.dt, self.fo)
        inp[W.IN_THROTTLE] = throttle
        st = self.state
        txv = self._encodable(self._commands(throttle, st))
        safety = self._is_safety(txv)
        if not self._endpoint.set_tx(txv, safety=safety):
            self._tx_rejected += 1        # cannot happen after _encodable; counted, and nothing is sent
        self._last_tx = txv
        self._ticks += 1

        row = np.full(len(self.columns), math.nan)
        col = self._col
        tm = self._telemetry
        for i, j in self._row_map:
            row[j] = tm[i]
        if self.mocap is not None:
            # the station's own measurement, not the vehicle's echo of it (NaN while not tracked)
            for k, name in enumerate(_MOCAP):
                row[col[name]] = self._mocap_pose[k] if self._mocap_valid else math.nan
            row[col["flag_mocap_lost"]] = 0.0 if self._mocap_valid else 1.0
        fo = self.fo
        row[col["t"]] = self.fm[W.FM_T] - self.dt
        row[col["cmd_x"]], row[col["cmd_y"]] = fo[W.FO_CMD_X], fo[W.FO_CMD_Y]
        row[col["cmd_z"]], row[col["cmd_yaw"]] = fo[W.FO_CMD_H], fo[W.FO_CMD_YAW]
        row[col["throttle_stick"]] = throttle
        row[col["fsm_state"]] = st
        row[col["wp_index"]] = self.fm[W.FM_WP]
        row[col["guidance"]] = inp[W.IN_GUIDANCE]
        row[col["flag_link_timeout"]] = inp[W.IN_LINK_TIMEOUT]
        row[col["flag_land"]] = 1.0 if st in (W.ST_LANDING, W.ST_LANDED) else 0.0
        row[col["land_reason"]] = self.fm[W.FM_LAND_REASON]
        if self._recorder is not None:
            seq, _, at = self._endpoint.latest()
            age = time.monotonic() - at if at is not None else math.nan
            extra = [tm[i] for i, _ in self._record_extra]
            link = [1.0 if self._endpoint.connected else 0.0, 1.0 if link_ok else 0.0, age, float(new)]
            self._recorder.put(np.concatenate([row, extra, txv, link]))
        return row

    def _is_safety(self, v: np.ndarray) -> bool:
        return any(i is not None and v[i] > 0.5 for i in (self._i_land, self._i_abort))

    def _refused(self, why: str) -> None:
        self._cmd_refusal = why
        self._cmd_refusal_t = self.t

    def _encodable(self, v: np.ndarray) -> np.ndarray:
        """The command as the layout can carry it (see the module doc): pose fields it cannot carry go up as
        'not tracked'; any other field it cannot carry makes this the land command, and the station lands."""
        tx = self.tx
        bad = tx.bad_mask(v)
        if not bad.any():
            return v
        i = int(np.argmax(bad))
        why = "tx " + tx.describe_bad(v, i)
        pose_bad = [k for k in self._i_pose_tx if bad[k]]
        if pose_bad:
            self._cmd_pose_withheld += 1
            for k in self._i_pose_tx:
                f = tx.layout.fields[k]
                v[k] = 0.0 if f.name == "mocap_valid" else (math.nan if f.nan_ok else v[k])
            bad = tx.bad_mask(v)
            if not bad.any():
                self._refused(f"{why}: the pose went up as not tracked")
                return v
            why = "tx " + tx.describe_bad(v, int(np.argmax(bad)))
        self._cmd_landed += 1
        self._refused(f"{why}: replaced by the land command")
        if self.state not in (W.ST_LANDING, W.ST_LANDED, W.ST_ABORTED):
            self.inp[W.IN_LAND] = 1.0                # the station lands too, at its next step
        return self._land_vector(v, "land")

    def _land_vector(self, v: np.ndarray, what: str) -> np.ndarray:
        """v as a land (or abort) command the layout can always carry: every value made plausible (the last
        sent one where v has none), the flag set, the station's state said as landing (or aborted)."""
        v = v.copy()
        if what == "abort" and self._i_abort is not None:
            v[self._i_abort] = 1.0
        elif self._i_land is not None:
            v[self._i_land] = 1.0
        if self._i_fsm is not None and self.state not in (W.ST_LANDED, W.ST_ABORTED):
            v[self._i_fsm] = W.ST_ABORTED if what == "abort" else W.ST_LANDING
        return self.tx.safe(v, self._last_tx)

    def _send_safety(self, what: str) -> None:
        """Land or abort now, on the endpoint's safety path (not at the next tick, ahead of queued commands)."""
        base = self._last_tx if self._last_tx is not None else np.zeros(self.tx.n)
        v = self._land_vector(base, what)
        if self._endpoint.set_tx(v, safety=True):
            self._safety_sent += 1
            self._last_tx = v

    def _commands(self, throttle: float, st: int) -> np.ndarray:
        tm = self._telemetry
        v = np.empty(self.tx.n)
        for i, name in enumerate(self.tx.names):
            if name in _FO_FIELDS:
                v[i] = self.fo[_FO_FIELDS[name]]
            elif name == "throttle_stick":
                v[i] = throttle
            elif name in _MOCAP:
                if self.mocap is not None:
                    v[i] = self._mocap_pose[_MOCAP.index(name)] if self._mocap_valid else math.nan
                else:
                    # no Optitrack at the station: the vehicle's own report of its pose, echoed
                    k = self._i_mocap[_MOCAP.index(name)]
                    v[i] = tm[k] if k is not None else math.nan
            elif name == "mocap_valid":
                v[i] = 1.0 if self._mocap_valid else 0.0
            elif name == "land":
                v[i] = 1.0 if st in (W.ST_LANDING, W.ST_LANDED) else 0.0
            elif name == "abort":
                v[i] = 1.0 if st == W.ST_ABORTED else 0.0
            elif name == "fsm_state":
                v[i] = st
            elif name in self._gain_values:
                v[i] = self._gain_values[name]
            elif name == GAINS_VERSION:
                v[i] = self.gains_version
            elif name == "mode":
                v[i] = self.inp[W.IN_GUIDANCE]
            elif name == "cmd_vz":
                # the machine has no vertical feed-forward output: the reference's, while it is flown
                following = self.inp[W.IN_GUIDANCE] > 0.5 and st in (W.ST_GOTO, W.ST_HOVER, W.ST_CONT_HOVER)
                v[i] = self.inp[W.IN_REF + 5] if following else 0.0
            else:
                v[i] = self._extra[name]
        self._onto_zone_edge(v)
        return v

    def _onto_zone_edge(self, v: np.ndarray) -> None:
        """A set-point just outside the flyable zone (at most `zone_edge_m`: the measured position of a vehicle
        standing on the edge, noise included, held as its take-off point) goes up on the edge, which the
        vehicle's geofence accepts; farther out it goes as it is (the vehicle refuses it and holds)."""
        z = self.zone
        if z is None:
            return
        changed = False
        for name, (lo, hi) in (("cmd_x", z.x_m), ("cmd_y", z.y_m), ("cmd_z", (-math.inf, z.height_m[1]))):
            i = self.tx.index.get(name)
            if i is None or not math.isfinite(v[i]):
                continue
            x = v[i]
            if lo - self.zone_edge_m <= x < lo or hi < x <= hi + self.zone_edge_m:
                v[i] = min(max(x, lo), hi)
                changed = True
        self._onto_edge += changed

    # ------------------------------------------------------------------ health and lifecycle
    def health(self) -> dict:
        """Counters and state for the operator's console (all JSON-serialisable)."""
        h = self._endpoint.health()
        age = h["last_rx_age_s"]
        h.update(link_ok=age is not None and age <= self._watchdog.timeout_s,
                 watchdog_s=self._watchdog.timeout_s, link_lost_events=self._watchdog.lost_events,
                 ticks=self._ticks, rx_superseded=self._superseded, tx_invalid=self._tx_rejected,
                 setpoints_onto_zone_edge=self._onto_edge,
                 state=self.state, t=self.t, layout=self.link.name, byte_order=self.link.byte_order,
                 emulated=(bool(self._telemetry[self._i_emulated] > 0.5)
                           if self._i_emulated is not None and self._have_telemetry else None),
                 recording=str(self._recorder.path) if self._recorder else None,
                 recording_error=(f"recording to {self._recorder.path} failed: {self._recorder.error}"
                                  if self._recorder and self._recorder.error else ""),
                 warnings=(["set_gains: the link layout carries no gains; the vehicle keeps its own"]
                           if self._gains_ignored else []), gains_ignored=self._gains_ignored)
        h["gains"] = {"carried": list(self.gain_paths), "sent_version": self.gains_version,
                      "confirmed_version": self.gains_confirmed, "in_force": self.gains_in_force()}
        valid = bool(self._mocap_valid)
        if self.mocap is not None:
            m = self.mocap.health()
            gate = self.gate.health()
            feeding = (f"NatNet {m['server']}, rigid body {m['rigid_body']}" if valid else "none")
            problem = m["problem"] or gate["diverged"] or (
                "" if valid or gate["trusted"] else "acquiring: waiting for consistent frames" if m["frames"]
                else "")
            h["mocap"] = {"source": "natnet", "valid": valid, **m, "gate": gate, "feeding": feeding,
                          "problem": problem, "trusted": bool(m["tracked"] and gate["trusted"])}
        else:
            h["mocap"] = {"source": "vehicle", "valid": valid, "feeding": "the vehicle's own report" if valid
                          else "none"}
        refusing = self.t - self._cmd_refusal_t <= self.link.timing.command_refusal_hold_s
        h["commands"] = {"refusing": bool(refusing), "pose_withheld": self._cmd_pose_withheld,
                         "replaced_by_land": self._cmd_landed, "last_refusal": self._cmd_refusal,
                         "safety_sent": self._safety_sent, "stale_withheld": h.get("tx_stale_withheld", 0)}
        return h

    def measured(self) -> None:
        """The vehicle's onboard estimates are not on the link: the planner's update switch uses its own."""
        return None

    def wait_for(self, predicate, timeout_s: float) -> bool:
        """Wait (in a test or a console command, never in the 200 Hz loop) until predicate() holds."""
        return self._endpoint.wait_for(predicate, timeout_s)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._endpoint.close()
        if self.mocap is not None:
            self.mocap.close()
        if self._recorder is not None:
            self._recorder.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _carry_bounds(tx: Codec, lab_bounds, margin_m: float):
    """The W box a trusted pose must lie in: the lab's bounds plus a margin (if given), within what the
    command layout can carry in mocap_x/y/z.  ((lo x, y, z), (hi x, y, z)), m."""
    lo = [tx.lo[tx.index[n]] if n in tx.index else -math.inf for n in _MOCAP[:3]]
    hi = [tx.hi[tx.index[n]] if n in tx.index else math.inf for n in _MOCAP[:3]]
    if lab_bounds is not None:
        for k, axis in enumerate((lab_bounds.x, lab_bounds.y, lab_bounds.z)):
            lo[k] = max(lo[k], axis[0] - margin_m)
            hi[k] = min(hi[k], axis[1] + margin_m)
    return tuple(lo), tuple(hi)
