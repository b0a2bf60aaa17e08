"""QGroundControl `.plan` missions <-> this lab's missions: the format, and the waypoint kind's mapping.

Each mission kind declares its own mapping (sim/missions/<kind>.py `to_plan`,
`from_plan`, or why it has none); the registry's `mission_to_plan` and
`convert_plan` (sim/missions/__init__.py) ask the kind of the document (a plan's
`qball.kind`, else the kind that claims one of its commands, else the default
kind: waypoints).  What follows is the format and the waypoint kind's mapping;
it imports no kind and not the registry.

A .plan is JSON (`fileType: "Plan"`) whose `mission.items` are `SimpleItem`s
with a MAVLink command, a frame and seven params
`[p1, p2, p3, yaw_deg, x, y, z]`.  Local frames describe a room under motion
capture and are mapped exactly (a sign change or a swap, no rounding) to W
(x North, y West, z Up):

- MAV_FRAME_LOCAL_NED (1): x North, y East, z Down  -> W (x, -y, -z)
- MAV_FRAME_LOCAL_ENU (4): x East, y North, z Up    -> W (y, -x, z)

A global frame (latitude, longitude, altitude) is only read when the lab's
origin is declared (`origin=(lat_deg, lon_deg, alt_m)`, the CLI's `--origin`):
without it a latitude says nothing about where in the room a point is.

The commands, both ways:

- 22 NAV_TAKEOFF, first: where the vehicle starts (x, y) and the climb height.
  The lab's take-off climbs over the start to the first waypoint's height; a
  take-off to another height is a first waypoint over the start.
- 16 NAV_WAYPOINT: a waypoint; params[0] is its hold (the waypoint's wait_s).
- 19 NAV_LOITER_TIME: a hold of params[0] s, at its position (blank: where the
  previous waypoint is, which then holds that much longer).
- How the mission ends (`land_at_end`), as the last item: 21 NAV_LAND lands
  (true); 17 NAV_LOITER_UNLIM hovers until the operator lands (false); no end
  item leaves it to the station's settings (null, `land_at_mission_end`).
- DO_* commands (camera, speed, servo, ...) do not move the vehicle: they are
  dropped on import, each named in the import's notes.  Any other command
  (return to launch, spline, conditions, ...) would change the path: refused.

The yaw param is a MAVLink heading (degrees clockwise from North, as PX4 and
ArduPilot read it, whatever the frame of the position); our heading is positive
to the left (counter-clockwise), so heading_deg = -yaw.  A refusal is one line
naming the item and the field.  An export imports back to the same mission
(`name`, `description`, `duration_s` and `throttle_up_s` ride in a `qball` key
that QGroundControl ignores), and exports again to the same file.
"""
from __future__ import annotations

import json
import math
from typing import Any

FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_LOCAL_ENU = 4
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAMES = {FRAME_LOCAL_NED: "MAV_FRAME_LOCAL_NED", FRAME_LOCAL_ENU: "MAV_FRAME_LOCAL_ENU"}
# altitude above mean sea level (compared with the origin's) or above home (the origin, on the floor)
GLOBAL_FRAMES = {FRAME_GLOBAL: "amsl", FRAME_GLOBAL_INT: "amsl",
                 FRAME_GLOBAL_RELATIVE_ALT: "relative", FRAME_GLOBAL_RELATIVE_ALT_INT: "relative"}
FRAME_NAMES = {0: "MAV_FRAME_GLOBAL", 2: "MAV_FRAME_MISSION", 3: "MAV_FRAME_GLOBAL_RELATIVE_ALT",
               5: "MAV_FRAME_GLOBAL_INT", 6: "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT", 7: "MAV_FRAME_LOCAL_OFFSET_NED",
               8: "MAV_FRAME_BODY_NED", 9: "MAV_FRAME_BODY_OFFSET_NED", 10: "MAV_FRAME_GLOBAL_TERRAIN_ALT",
               11: "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT", **FRAMES}
CMD_NAV_WAYPOINT = 16
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_LOITER_TIME = 19
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
COMMAND_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
                 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 82: "NAV_SPLINE_WAYPOINT",
                 93: "NAV_DELAY", 112: "CONDITION_DELAY", 114: "CONDITION_DISTANCE", 115: "CONDITION_YAW",
                 177: "DO_JUMP", 178: "DO_CHANGE_SPEED", 183: "DO_SET_SERVO", 189: "DO_LAND_START",
                 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL", 205: "DO_MOUNT_CONTROL",
                 206: "DO_SET_CAM_TRIGG_DIST", 530: "SET_CAMERA_MODE", 2000: "IMAGE_START_CAPTURE",
                 2001: "IMAGE_STOP_CAPTURE", 2500: "VIDEO_START_CAPTURE", 2501: "VIDEO_STOP_CAPTURE"}
# commands that do not move the vehicle: dropped on import, each named (DO_* and camera/video ones)
DROPPABLE = (range(176, 253), range(530, 532), range(2000, 2600))
# ... but these change the order or the path of the mission, so they are refused
NOT_DROPPABLE = {177: "a jump repeats items: unroll the loop into waypoints",
                 189: "a landing sequence is the mission's end: end with 21 NAV_LAND"}
ACCEPTED = "16 NAV_WAYPOINT, 19 NAV_LOITER_TIME, 22 NAV_TAKEOFF first, 21 NAV_LAND or 17 NAV_LOITER_UNLIM last"
# QGC writes these for a multirotor; the numbers do not matter to a local-frame mission
VEHICLE_TYPE_QUADROTOR = 2
FIRMWARE_GENERIC = 0
DEFAULT_TRAVEL_SPEED_M_S = 0.3     # the Table 8 vlimit: used to estimate a mission duration
# WGS84, for a declared origin: the local tangent plane is exact to well under a millimetre over a lab
from sim.missions.base import PlanError  # noqa: F401  (the format's error; declared with the kinds)

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
EXTRA_KEYS = ("name", "description", "duration_s", "throttle_up_s")




def _is_blank(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PlanError(f"{where}: expected a finite number, got {json.dumps(v)}")
    return float(v)


def _wrap_deg(a: float) -> float:
    """Into [-180, 180], keeping an exact value when it is already there."""
    if -180.0 <= a <= 180.0:
        return a
    return (a + 180.0) % 360.0 - 180.0


def _label(table: dict, key) -> str:
    name = table.get(key, "") if isinstance(key, int) and not isinstance(key, bool) else ""
    return f"{json.dumps(key)} ({name})" if name else json.dumps(key)


class Frame:
    """Converts one item's (x, y, z) params into W, for a local frame or a global one with a declared origin."""

    def __init__(self, frame, origin, where: str):
        self.frame = frame
        if frame in FRAMES:
            return
        if frame in GLOBAL_FRAMES:
            if origin is None:
                raise PlanError(f"{where}.frame: {_label(FRAME_NAMES, frame)} is latitude/longitude: declare the "
                                "lab's origin to read it (qball mission import --origin LAT,LON,ALT_M), or export "
                                "the plan in 1 MAV_FRAME_LOCAL_NED or 4 MAV_FRAME_LOCAL_ENU")
            self.origin = origin
            return
        raise PlanError(f"{where}.frame: {_label(FRAME_NAMES, frame)} does not map to the lab's W frame "
                        "(use 1 MAV_FRAME_LOCAL_NED or 4 MAV_FRAME_LOCAL_ENU)")

    def up_word(self) -> str:
        return "z is Down in LOCAL_NED: give a negative z" if self.frame == FRAME_LOCAL_NED else "z is Up"

    def to_w(self, x: float, y: float, z: float) -> tuple[float, float, float]:
        if self.frame == FRAME_LOCAL_NED:
            return x + 0.0, -y + 0.0, -z + 0.0
        if self.frame == FRAME_LOCAL_ENU:
            return y + 0.0, -x + 0.0, z + 0.0
        lat0, lon0, alt0 = self.origin
        s = math.sin(math.radians(lat0))
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        r_north = WGS84_A_M * (1.0 - WGS84_E2) / w ** 3      # meridian radius of curvature
        r_east = WGS84_A_M / w * math.cos(math.radians(lat0))
        north = math.radians(x - lat0) * r_north
        east = math.radians(y - lon0) * r_east
        up = z - alt0 if GLOBAL_FRAMES[self.frame] == "amsl" else z
        return north + 0.0, -east + 0.0, up + 0.0


def from_w(frame: int, x: float, y: float, z: float) -> tuple[float, float, float]:
    if frame == FRAME_LOCAL_NED:
        return x + 0.0, -y + 0.0, -z + 0.0
    return -y + 0.0, x + 0.0, z + 0.0


def position(params: list, fr: Frame, where: str, need_z: bool = True):
    """(x, y, z) in W, or None when the item leaves its position blank (QGC writes null or 0, 0 for 'here')."""
    raw = params[4:7]
    if all(_is_blank(p) for p in raw[:2]):
        return None
    x, y = (number(p, f"{where}.params[{4 + k}] ({'xy'[k]})") for k, p in enumerate(raw[:2]))
    z = 0.0 if (_is_blank(raw[2]) and not need_z) else number(raw[2], f"{where}.params[6] (z)")
    return fr.to_w(x, y, z)


def check_origin(origin) -> tuple[float, float, float] | None:
    """A declared origin (lat_deg, lon_deg, alt_m) checked, or None."""
    if origin is None:
        return None
    if len(origin) not in (2, 3):
        raise PlanError("origin: give LAT,LON or LAT,LON,ALT_M (degrees, degrees, metres)")
    lat, lon, alt = (*[number(v, f"origin[{i}]") for i, v in enumerate(origin)], 0.0)[:3]
    if not -90 < lat < 90 or not -180 <= lon <= 180:
        raise PlanError(f"origin: latitude {lat} must be within (-90, 90) and longitude {lon} within [-180, 180]")
    return lat, lon, alt


def plan_items(plan: Any) -> list:
    """The plan's mission items, checked to be a QGroundControl plan with at least one; raises PlanError."""
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise PlanError("fileType: not a QGroundControl plan (expected \"fileType\": \"Plan\")")
    mission = plan.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise PlanError("mission.items: missing (a .plan lists its mission under mission.items)")
    items = mission["items"]
    if not items:
        raise PlanError("mission.items: empty, a mission needs at least one waypoint")
    return items


def simple_item(it, where: str) -> dict:
    """The item, checked to be a SimpleItem object; raises PlanError."""
    if not isinstance(it, dict):
        raise PlanError(f"{where}: not an object")
    if it.get("type") != "SimpleItem":
        raise PlanError(f"{where}.type: '{it.get('type')}' does not map (only SimpleItem: a survey or "
                        "corridor scan is a pattern over a map, not waypoints in the room)")
    return it


def droppable(cmd) -> bool:
    """A command that does not move the vehicle (DO_*, camera): dropped on import, named in the notes."""
    return isinstance(cmd, int) and any(cmd in r for r in DROPPABLE) and cmd not in NOT_DROPPABLE


def dropped_note(where: str, cmd) -> str:
    return (f"{where}: command {_label(COMMAND_NAMES, cmd)} dropped (it does not move the vehicle, "
            "and the station does not act on it)")


def command_label(cmd) -> str:
    return _label(COMMAND_NAMES, cmd)


def item_params(it: dict, where: str) -> list:
    params = it.get("params")
    if not isinstance(params, list) or len(params) != 7:
        raise PlanError(f"{where}.params: expected 7 values [p1, p2, p3, yaw, x, y, z]")
    return params






def waypoints_from_plan(plan: Any, name: str, duration_s: float | None = None, origin=None) -> tuple[dict, list[str]]:
    """(waypoint-mission document in the configs/missions layout, notes naming each dropped item) of a parsed
    .plan; raises PlanError (one line naming the item and the field) for what the lab cannot fly as written."""
    origin = check_origin(origin)
    items = plan_items(plan)
    mission = plan["mission"]
    waypoints: list[dict] = []
    notes: list[str] = []
    land_at_end = None
    takeoff = None             # (x, y) in W or None, climb height or None
    heading = 0.0
    last = len(items) - 1
    for i, it in enumerate(items):
        where = f"mission.items[{i}]"
        simple_item(it, where)
        cmd = it.get("command")
        if droppable(cmd):
            notes.append(dropped_note(where, cmd))
            continue
        if cmd not in (CMD_NAV_WAYPOINT, CMD_NAV_LOITER_TIME, CMD_NAV_TAKEOFF, CMD_NAV_LAND, CMD_NAV_LOITER_UNLIM):
            why = NOT_DROPPABLE.get(cmd) or ("the lab lands where the mission ends: end with 21 NAV_LAND"
                                             if cmd == CMD_NAV_RETURN_TO_LAUNCH else f"the station flies {ACCEPTED}")
            raise PlanError(f"{where}.command: {_label(COMMAND_NAMES, cmd)} does not map ({why})")
        fr = Frame(it.get("frame"), origin, where)
        params = item_params(it, where)
        if cmd == CMD_NAV_TAKEOFF:
            if waypoints or takeoff is not None:
                raise PlanError(f"{where}.command: 22 (NAV_TAKEOFF) must come before the first waypoint "
                                "(the lab takes off once, at the start)")
            xy = position(params, fr, where, need_z=False)
            climb = None if _is_blank(params[6]) else position([0, 0, 0, 0, 0, 0, params[6]], fr, where)[2]
            if climb is not None and not climb > 0:
                raise PlanError(f"{where}.params[6] (z): take-off height {climb} m in W is not above the floor "
                                f"({fr.up_word()})")
            if not _is_blank(params[3]):
                heading = _wrap_deg(-number(params[3], f"{where}.params[3] (yaw)")) + 0.0
            takeoff = (None if xy is None else xy[:2], climb)
            continue
        if cmd in (CMD_NAV_LAND, CMD_NAV_LOITER_UNLIM):
            what = "21 (NAV_LAND)" if cmd == CMD_NAV_LAND else "17 (NAV_LOITER_UNLIM)"
            if i != last:
                raise PlanError(f"{where}.command: {what} must be the last item (it is how the mission ends)")
            if not waypoints and takeoff is None:
                raise PlanError(f"{where}.command: {what} needs a waypoint before it")
            pos = position(params, fr, where, need_z=False)
            ref = waypoints[-1] if waypoints else None
            if pos is not None and not (pos[0] == 0.0 and pos[1] == 0.0 and fr.frame in FRAMES) and ref is not None \
                    and (pos[0], pos[1]) != (ref["x_m"], ref["y_m"]):
                raise PlanError(f"{where}.params[4:6]: {'landing' if cmd == CMD_NAV_LAND else 'holding'} at "
                                f"({pos[0]}, {pos[1]}) m in W, away from the last waypoint ({ref['x_m']}, "
                                f"{ref['y_m']}) m: the lab {'lands' if cmd == CMD_NAV_LAND else 'holds'} where the "
                                "mission ends (add a waypoint there first)")
            land_at_end = cmd == CMD_NAV_LAND
            continue
        hold = 0.0 if _is_blank(params[0]) else number(params[0], f"{where}.params[0] (hold)")
        if hold < 0:
            raise PlanError(f"{where}.params[0] (hold): {hold} s is negative")
        checks = ((1, "acceptance radius"), (2, "pass radius")) if cmd == CMD_NAV_WAYPOINT else ((2, "loiter radius"),)
        for k, what in checks:
            if not _is_blank(params[k]) and number(params[k], f"{where}.params[{k}] ({what})") != 0.0:
                raise PlanError(f"{where}.params[{k}] ({what}): {params[k]} m does not map: the state machine's "
                                "radius is the lab's (configs/guidance/waypoint_fsm.yaml) and it holds at a point; set 0")
        if not _is_blank(params[3]):
            heading = _wrap_deg(-number(params[3], f"{where}.params[3] (yaw)")) + 0.0   # + 0.0: no -0.0 in files
        pos = position(params, fr, where)
        if pos is None and cmd == CMD_NAV_LOITER_TIME and waypoints:
            waypoints[-1]["wait_s"] += hold           # a hold where the vehicle is: the last waypoint holds longer
            continue
        if pos is None:
            raise PlanError(f"{where}.params[4:6]: no position (a waypoint needs x and y)")
        xw, yw, zw = pos
        if not zw > 0:
            raise PlanError(f"{where}.params[6] (z): height {zw} m in W is not above the floor ({fr.up_word()})")
        waypoints.append({"x_m": xw, "y_m": yw, "height_m": zw, "heading_deg": heading, "wait_s": hold})
    start = [0.0, 0.0, 0.0]
    if takeoff is not None:
        xy, climb = takeoff
        if xy is not None:
            start = [xy[0], xy[1], 0.0]
        if climb is not None and (not waypoints or waypoints[0]["height_m"] != climb):
            # the lab climbs to the first waypoint's height: a take-off elsewhere is a waypoint over the start
            waypoints.insert(0, {"x_m": start[0], "y_m": start[1], "height_m": climb, "heading_deg": heading,
                                 "wait_s": 0.0})
    if not waypoints:
        raise PlanError("mission.items: no waypoint (a take-off needs a height, or a waypoint after it)")
    extra = plan.get("qball") if isinstance(plan.get("qball"), dict) else {}
    if duration_s is None:
        duration_s = extra.get("duration_s") or estimate_duration(waypoints, mission.get("hoverSpeed"))
    doc = {"name": name, "kind": "waypoints",
           "description": extra["description"] if isinstance(extra.get("description"), str) else f"imported from a QGroundControl plan ({len(waypoints)} waypoints)",
           "duration_s": float(duration_s), "land_at_end": land_at_end, "waypoints": waypoints}
    if start != [0.0, 0.0, 0.0]:
        doc["start_position_m"] = start
    if "throttle_up_s" in extra:
        doc["throttle_up_s"] = extra["throttle_up_s"]
    return doc, notes




def estimate_duration(waypoints: list[dict], speed=None) -> float:
    """Enough time to climb, fly every leg at the travel speed, hold at each waypoint, and settle."""
    v = speed if isinstance(speed, (int, float)) and 0 < speed <= 2.0 else DEFAULT_TRAVEL_SPEED_M_S
    legs = sum(math.dist((a["x_m"], a["y_m"], a["height_m"]), (b["x_m"], b["y_m"], b["height_m"]))
               for a, b in zip(waypoints, waypoints[1:]))
    total = 5.0 + waypoints[0]["height_m"] / v + legs / v + sum(w["wait_s"] for w in waypoints) + 10.0
    return float(math.ceil(total))


def plan_item(cmd: int, frame: int, n: int, params: list, height: float) -> dict:
    return {"type": "SimpleItem", "command": cmd, "frame": frame, "autoContinue": True, "doJumpId": n,
            "params": params, "Altitude": height, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}




def plan_document(items: list[dict], extra: dict, cruise_speed_m_s: float = None) -> dict:
    """The .plan around mission items; `extra` rides in the `qball` key (QGC ignores it) for an exact round trip."""
    speed = DEFAULT_TRAVEL_SPEED_M_S if cruise_speed_m_s is None else cruise_speed_m_s
    return {"fileType": "Plan", "version": 1, "groundStation": "qball",
            "mission": {"version": 2, "firmwareType": FIRMWARE_GENERIC, "vehicleType": VEHICLE_TYPE_QUADROTOR,
                        "cruiseSpeed": speed, "hoverSpeed": speed,
                        "plannedHomePosition": [0, 0, 0], "items": items},
            "geoFence": {"version": 2, "circles": [], "polygons": []},
            "rallyPoints": {"version": 2, "points": []},
            # QGC ignores keys it does not know; these make an export -> import round trip exact
            "qball": extra}


def waypoints_to_plan(mission: dict, frame: int = FRAME_LOCAL_NED) -> dict:
    """A QGroundControl plan of a waypoint mission document (the inverse of plan_to_mission): a take-off
    over the start to the first waypoint's height, the waypoints with their holds, and the mission's end
    (21 NAV_LAND for land_at_end true, 17 NAV_LOITER_UNLIM for false, nothing for null)."""
    if frame not in FRAMES:
        raise PlanError(f"frame: {frame} is not a local frame (1 LOCAL_NED or 4 LOCAL_ENU)")
    wps = mission["waypoints"]
    sx, sy, _ = (float(v) for v in mission.get("start_position_m") or (0.0, 0.0, 0.0))
    first = wps[0]
    h0 = float(first["height_m"])
    tx, ty, tz = from_w(frame, sx, sy, h0)
    items = [plan_item(CMD_NAV_TAKEOFF, frame, 1, [0, 0, 0, -float(first.get("heading_deg", 0.0)) + 0.0, tx, ty, tz], h0)]
    for w in wps:
        x, y, z = from_w(frame, float(w["x_m"]), float(w["y_m"]), float(w["height_m"]))
        yaw = -float(w.get("heading_deg", 0.0)) + 0.0
        items.append(plan_item(CMD_NAV_WAYPOINT, frame, len(items) + 1, [float(w.get("wait_s", 0.0)), 0, 0, yaw, x, y, z],
                           float(w["height_m"])))
    end = mission.get("land_at_end")
    if end is not None:
        lw = wps[-1]
        x, y, _ = from_w(frame, float(lw["x_m"]), float(lw["y_m"]), 0.0)
        if end:
            items.append(plan_item(CMD_NAV_LAND, frame, len(items) + 1, [0, 0, 0, None, x, y, 0.0], 0.0))
        else:
            x, y, z = from_w(frame, float(lw["x_m"]), float(lw["y_m"]), float(lw["height_m"]))
            items.append(plan_item(CMD_NAV_LOITER_UNLIM, frame, len(items) + 1, [0, 0, 0, None, x, y, z],
                               float(lw["height_m"])))
    return plan_document(items, {k: mission[k] for k in EXTRA_KEYS if k in mission})


def parse_plan_text(text: str) -> Any:
    """The parsed JSON of a .plan; PlanError 'not JSON (line, column: why)' (the caller names the file once)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise PlanError(f"not JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
