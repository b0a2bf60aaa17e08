"""NatNet packets (OptiTrack Motive's streaming protocol), decoded and encoded: pure functions, bytes in and out.

Layout as published by OptiTrack in the NatNet SDK (PacketClient.cpp and the
NatNetClient.py sample, SDK 3.x/4.x).  Every packet is a 4-byte header,
`uint16 message id, uint16 payload bytes`, then the payload, little-endian:

- NAT_CONNECT (0), client -> server command port: 270 bytes, "Ping" then zeros,
  the requested NatNet version in bytes 265..268.
- NAT_SERVERINFO (1), the answer: application name (256 bytes, NUL padded),
  application version (4 bytes), NatNet version (4 bytes) and, from 3.0,
  `uint64` high-resolution clock frequency (ticks/s), `uint16` data port,
  `uint8` multicast flag, multicast group (4 bytes).
- NAT_REQUEST_MODELDEF (4) / NAT_MODELDEF (5): `int32` count of descriptions,
  each `int32` type (0 marker set, 1 rigid body, 2 skeleton, ...; from 4.1 an
  `int32` size in bytes follows); a rigid body is `name\\0, int32 id, int32
  parent id, 3 x float32 offset` and, from 3.0, its markers (`int32` n, n x 3
  float32 offsets, n x `int32` active labels, from 4.0 n names).
- NAT_FRAMEOFDATA (7): `int32` frame number, then the sections marker sets,
  legacy markers, rigid bodies, skeletons, (4.1: assets), labeled markers,
  force plates, devices, each an `int32` count (from 4.1 followed by an `int32`
  size in bytes of the section), then the suffix: timecode, sub-timecode
  (`uint32` each), timestamp (float64 s), from 3.0 three `uint64` clock stamps
  (camera mid-exposure, data received, transmit), from 4.0 a precision
  timestamp (`uint32` s, `uint32` fraction), `int16` flags.  A rigid body is
  `int32 id, 3 x float32 position (m), 4 x float32 quaternion (qx, qy, qz,
  qw)`, from 2.0 `float32` mean marker error (m), from 2.6 `int16` flags (bit 0:
  tracking valid).
- NAT_KEEPALIVE (10): empty; a unicast client sends it so the server keeps
  streaming to it.

Positions and quaternions are in Motive's frame (see backend/natnet/frames.py).
Decoding never trusts a count: a packet that ends early, or claims more items
than its bytes can hold, raises NatNetDecodeError naming what was cut.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_REQUEST_FRAMEOFDATA, NAT_FRAMEOFDATA = 4, 5, 6, 7
NAT_MESSAGESTRING, NAT_DISCONNECT, NAT_KEEPALIVE, NAT_UNRECOGNIZED_REQUEST = 8, 9, 10, 100

HEADER = struct.Struct("<HH")
MAX_PAYLOAD = 65503                 # a UDP datagram less the NatNet header
RB_TRACKING_VALID = 0x01            # rigid-body flags, bit 0
DESC_MARKER_SET, DESC_RIGID_BODY, DESC_SKELETON = 0, 1, 2
CONNECT_PAYLOAD = 270               # "Ping", zeros, the requested version at 265..268
SERVER_NAME_BYTES = 256

_I32, _U32, _U64, _I16, _U16 = struct.Struct("<i"), struct.Struct("<I"), struct.Struct("<Q"), struct.Struct("<h"), \
    struct.Struct("<H")
_F32, _F64, _V3, _Q4 = struct.Struct("<f"), struct.Struct("<d"), struct.Struct("<3f"), struct.Struct("<4f")
_RB_CORE = struct.Struct("<i3f4f")          # id, position, quaternion


class NatNetDecodeError(ValueError):
    """A packet that is not a well-formed NatNet message of the version in use."""


Version = tuple[int, int]


def _at_least(version: Version, major: int, minor: int = 0) -> bool:
    return tuple(version[:2]) >= (major, minor)


def _has_section_sizes(version: Version) -> bool:
    return _at_least(version, 4, 1)


@dataclass(frozen=True)
class RigidBodySample:
    """One rigid body of a frame, in Motive's frame: position m, quaternion (qx, qy, qz, qw)."""

    id: int
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    mean_error_m: float = 0.0
    tracking_valid: bool = True


@dataclass(frozen=True)
class FrameOfData:
    frame: int
    rigid_bodies: list[RigidBodySample]
    timestamp_s: float = 0.0
    stamp_mid_exposure: int = 0       # server's high-resolution clock ticks (3.0 and later), 0 if unknown
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    flags: int = 0


@dataclass(frozen=True)
class ServerInfo:
    name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_hz: int = 0                 # 0: before NatNet 3.0 (no clock stamps)
    data_port: int = 0
    multicast: bool = False
    multicast_group: str = ""


@dataclass(frozen=True)
class RigidBodyDescription:
    name: str
    id: int
    parent_id: int = -1
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class ModelDefinitions:
    rigid_bodies: list[RigidBodyDescription] = field(default_factory=list)
    complete: bool = True             # False: stopped at a description it cannot skip (before 4.1)


# --------------------------------------------------------------------------- reading
class _Reader:
    def __init__(self, data, what: str):
        self.b = memoryview(data)
        self.o = 0
        self.what = what

    def need(self, n: int, item: str) -> None:
        if n < 0 or self.o + n > len(self.b):
            raise NatNetDecodeError(f"{self.what}: ends inside {item} (needs {n} bytes at offset {self.o}, "
                                    f"{len(self.b) - self.o} left)")

    def unpack(self, s: struct.Struct, item: str):
        self.need(s.size, item)
        v = s.unpack_from(self.b, self.o)
        self.o += s.size
        return v

    def one(self, s: struct.Struct, item: str):
        return self.unpack(s, item)[0]

    def count(self, item: str, min_item_bytes: int) -> int:
        n = self.one(_I32, f"{item} count")
        if n < 0 or n * min_item_bytes > len(self.b) - self.o:
            raise NatNetDecodeError(f"{self.what}: {item} count {n} does not fit the {len(self.b) - self.o} "
                                    f"bytes left")
        return n

    def skip(self, n: int, item: str) -> None:
        self.need(n, item)
        self.o += n

    def string(self, item: str) -> str:
        end = bytes(self.b[self.o:]).find(b"\0")
        if end < 0:
            raise NatNetDecodeError(f"{self.what}: {item} has no terminating NUL")
        s = bytes(self.b[self.o:self.o + end]).decode("utf-8", "replace")
        self.o += end + 1
        return s


def split_header(packet: bytes) -> tuple[int, memoryview]:
    """(message id, payload) of a packet; NatNetDecodeError if the header's size disagrees with the datagram."""
    if len(packet) < HEADER.size:
        raise NatNetDecodeError(f"packet of {len(packet)} bytes is shorter than the 4-byte header")
    msg, size = HEADER.unpack_from(packet, 0)
    if size > len(packet) - HEADER.size:
        raise NatNetDecodeError(f"message {msg}: header says {size} payload bytes, the datagram has "
                                f"{len(packet) - HEADER.size}")
    return msg, memoryview(packet)[HEADER.size:HEADER.size + size]


def _rigid_body(r: _Reader, version: Version) -> RigidBodySample:
    rid, px, py, pz, qx, qy, qz, qw = r.unpack(_RB_CORE, "a rigid body")
    if version[0] < 3:
        # before 3.0 the body's markers travel in every frame: positions, then (2.0+) ids and sizes
        n = r.count("rigid-body marker", 12)
        r.skip(n * (12 + (8 if version[0] >= 2 else 0)), "rigid-body markers")
    err = r.one(_F32, "mean marker error") if version[0] >= 2 else 0.0
    flags = r.one(_I16, "rigid-body flags") if _at_least(version, 2, 6) else RB_TRACKING_VALID
    return RigidBodySample(rid, (px, py, pz), (qx, qy, qz, qw), err, bool(flags & RB_TRACKING_VALID))


def _section(r: _Reader, version: Version, item: str, min_item_bytes: int) -> tuple[int, int | None]:
    """(count, size in bytes or None) at the head of a frame section."""
    n = r.count(item, min_item_bytes)
    size = None
    if _has_section_sizes(version):
        size = r.one(_I32, f"{item} section size")
        r.need(size, f"the {item} section")
    return n, size


def _skip_channels(r: _Reader, item: str) -> None:
    """Force plates and devices: id, channel count, per channel a frame count and float32 values."""
    r.skip(4, f"{item} id")
    for _ in range(r.count(f"{item} channel", 4)):
        r.skip(4 * r.count(f"{item} channel value", 4), f"{item} channel values")


def decode_frame(payload, version: Version = (4, 1)) -> FrameOfData:
    """A NAT_FRAMEOFDATA payload (after the header) of the given NatNet version (major, minor)."""
    r = _Reader(payload, f"frame of data (NatNet {version[0]}.{version[1]})")
    frame = r.one(_I32, "the frame number")
    # marker sets (name, markers) and legacy unlabeled markers: not used, skipped
    n, size = _section(r, version, "marker set", 5)
    if size is not None:
        r.skip(size, "marker sets")
    else:
        for _ in range(n):
            r.string("marker-set name")
            r.skip(12 * r.count("marker", 12), "marker positions")
    n, size = _section(r, version, "legacy marker", 12)
    r.skip(size if size is not None else 12 * n, "legacy markers")
    n, size = _section(r, version, "rigid body", _RB_CORE.size)
    start = r.o
    bodies = [_rigid_body(r, version) for _ in range(n)]
    if size is not None:
        r.o = start + size       # a newer server may append fields to each body: the size says where it ends
    # everything after the rigid bodies only matters to reach the suffix (the clock stamps for the latency)
    if _at_least(version, 2, 1):
        n, size = _section(r, version, "skeleton", 8)
        if size is not None:
            r.skip(size, "skeletons")
        else:
            for _ in range(n):
                r.skip(4, "skeleton id")
                for _ in range(r.count("skeleton rigid body", _RB_CORE.size)):
                    _rigid_body(r, version)
    if _has_section_sizes(version):
        _, size = _section(r, version, "asset", 8)
        r.skip(size, "assets")
    if _at_least(version, 2, 3):
        # id, position, size (20 bytes), from 2.6 int16 flags, from 3.0 float32 residual
        n, size = _section(r, version, "labeled marker", 20)
        per = 20 + (2 if _at_least(version, 2, 6) else 0) + (4 if version[0] >= 3 else 0)
        r.skip(size if size is not None else n * per, "labeled markers")
    for item, since in (("force plate", (2, 9)), ("device", (2, 11))):
        if _at_least(version, *since):
            n, size = _section(r, version, item, 8)
            if size is not None:
                r.skip(size, f"{item}s")
            else:
                for _ in range(n):
                    _skip_channels(r, item)
    r.skip(8, "the timecode")
    stamp = r.one(_F64 if _at_least(version, 2, 7) else _F32, "the timestamp")
    mid = rec = tx = 0
    if version[0] >= 3:
        mid, rec, tx = r.unpack(struct.Struct("<3Q"), "the clock stamps")
    if version[0] >= 4:
        r.skip(8, "the precision timestamp")
    flags = r.one(_I16, "the frame flags")
    return FrameOfData(frame, bodies, float(stamp), mid, rec, tx, flags)


def decode_server_info(payload) -> ServerInfo:
    r = _Reader(payload, "server info")
    r.need(SERVER_NAME_BYTES, "the application name")
    name = bytes(r.b[:SERVER_NAME_BYTES]).split(b"\0", 1)[0].decode("utf-8", "replace")
    r.o = SERVER_NAME_BYTES
    app = tuple(r.unpack(struct.Struct("<4B"), "the application version"))
    nn = tuple(r.unpack(struct.Struct("<4B"), "the NatNet version"))
    if nn[0] < 3 or len(r.b) - r.o < 15:
        return ServerInfo(name, app, nn)
    clock = r.one(_U64, "the clock frequency")
    port = r.one(_U16, "the data port")
    mc = r.one(struct.Struct("<B"), "the multicast flag")
    group = ".".join(str(x) for x in r.unpack(struct.Struct("<4B"), "the multicast group"))
    return ServerInfo(name, app, nn, clock, port, bool(mc), group)


def decode_model_definitions(payload, version: Version = (4, 1)) -> ModelDefinitions:
    """The rigid bodies (name and id) of a NAT_MODELDEF payload; other descriptions are skipped."""
    r = _Reader(payload, f"model definitions (NatNet {version[0]}.{version[1]})")
    out = ModelDefinitions()
    for _ in range(r.count("description", 4)):
        kind = r.one(_I32, "description type")
        size = r.one(_I32, "description size") if _has_section_sizes(version) else None
        start = r.o
        if kind == DESC_RIGID_BODY:
            out.rigid_bodies.append(_rigid_body_description(r, version))
        elif kind == DESC_SKELETON and size is None:
            r.string("skeleton name")
            r.skip(4, "skeleton id")
            for _ in range(r.count("skeleton bone", 24)):
                out.rigid_bodies.append(_rigid_body_description(r, version))
        elif kind == DESC_MARKER_SET and size is None:
            r.string("marker-set name")
            for _ in range(r.count("marker name", 1)):
                r.string("marker name")
        elif size is None:
            out.complete = False        # before 4.1 an unknown description cannot be skipped
            break
        if size is not None:
            r.need(start + size - r.o, "a description")
            r.o = start + size
    return out


def _rigid_body_description(r: _Reader, version: Version) -> RigidBodyDescription:
    name = r.string("rigid-body name") if version[0] >= 2 else ""
    rid, parent = r.unpack(struct.Struct("<2i"), "rigid-body id and parent")
    offset = r.unpack(_V3, "rigid-body offset")
    if version[0] >= 3:
        n = r.count("rigid-body marker", 16)
        r.skip(16 * n, "rigid-body marker offsets and labels")
        if version[0] >= 4:
            for _ in range(n):
                r.string("marker name")
    return RigidBodyDescription(name, rid, parent, tuple(offset))


def decode_connect(payload) -> tuple[int, int, int, int] | None:
    """The NatNet version a NAT_CONNECT asks for, None when it names none (an older client)."""
    b = bytes(payload)
    if len(b) >= 269 and any(b[265:269]):
        return tuple(b[265:269])
    return None


# --------------------------------------------------------------------------- writing (the emulator's side)
def packet(message_id: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"NatNet payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return HEADER.pack(message_id, len(payload)) + payload


def encode_connect(version: tuple[int, int, int, int] = (4, 1, 0, 0)) -> bytes:
    body = bytearray(CONNECT_PAYLOAD)
    body[0:4] = b"Ping"
    body[265:269] = bytes(version)
    return packet(NAT_CONNECT, bytes(body) + b"\0")


def encode_server_info(info: ServerInfo) -> bytes:
    name = info.name.encode("utf-8")[:SERVER_NAME_BYTES - 1].ljust(SERVER_NAME_BYTES, b"\0")
    body = name + bytes(info.app_version) + bytes(info.natnet_version)
    if info.natnet_version[0] >= 3:
        group = bytes(int(x) for x in info.multicast_group.split(".")) if info.multicast_group else bytes(4)
        body += _U64.pack(info.clock_hz) + _U16.pack(info.data_port) + bytes([int(info.multicast)]) + group
    return packet(NAT_SERVERINFO, body)


def _sized(version: Version, count: int, body: bytes) -> bytes:
    return _I32.pack(count) + (_I32.pack(len(body)) if _has_section_sizes(version) else b"") + body


def encode_frame(frame: FrameOfData, version: Version = (4, 1)) -> bytes:
    """A NAT_FRAMEOFDATA packet (header included) with only rigid bodies, as Motive streams a rigid-body-only
    asset list; NatNet 3.0 and later."""
    if version[0] < 3:
        raise ValueError("the emulator streams NatNet 3.0 and later")
    bodies = b"".join(_RB_CORE.pack(b.id, *b.position, *b.quaternion) + _F32.pack(b.mean_error_m)
                      + _I16.pack(RB_TRACKING_VALID if b.tracking_valid else 0) for b in frame.rigid_bodies)
    empty = _sized(version, 0, b"")
    body = _I32.pack(frame.frame) + empty + empty + _sized(version, len(frame.rigid_bodies), bodies) + empty
    if _has_section_sizes(version):
        body += empty                                   # assets
    body += empty + empty + empty                       # labeled markers, force plates, devices
    body += _U32.pack(0) + _U32.pack(0) + _F64.pack(frame.timestamp_s)
    body += struct.pack("<3Q", frame.stamp_mid_exposure, frame.stamp_data_received, frame.stamp_transmit)
    if version[0] >= 4:
        body += bytes(8)
    body += _I16.pack(frame.flags) + _I32.pack(0)       # flags, end-of-data tag
    return packet(NAT_FRAMEOFDATA, body)


def encode_model_definitions(bodies: list[RigidBodyDescription], version: Version = (4, 1)) -> bytes:
    out = _I32.pack(len(bodies))
    for b in bodies:
        desc = b.name.encode("utf-8") + b"\0" + struct.pack("<2i", b.id, b.parent_id) + _V3.pack(*b.offset)
        if version[0] >= 3:
            desc += _I32.pack(0)                         # no marker offsets: the pose is all a station needs
        out += _I32.pack(DESC_RIGID_BODY) + (_I32.pack(len(desc)) if _has_section_sizes(version) else b"") + desc
    return packet(NAT_MODELDEF, out)
