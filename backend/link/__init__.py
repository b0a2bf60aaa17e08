"""Link to the real Qball-X4 over its QuaRC TCP stream (docs/spec/link.md).

- `uri`: `tcpip://host:port` URIs;
- `layout`: the link config (message layouts, byte order, timing) and its codec;
- `stream`: one end of the stream (server or client role) in its own I/O thread;
- `watchdog`: link-lost detection;
- `vehicle`: `LinkVehicle`, a vehicle on the link, a `sim.vehicle_protocol.Vehicle` as the simulator is;
- `recorder`, `pacing`: background recording, real-time loops and their timing;
- `faultpeer`: a raw scripted peer that injects faults (tests, manual checks).
"""
