"""`qball emulate`: a stand-in Qball-X4 process that speaks the QuaRC stream (backend/link).

- `onboard`: the simulator plus the vehicle's onboard side (`sim.flight.Flight`:
  sensors, estimator, inner loops, mixer), driven by the station's command
  messages and producing the telemetry messages;
- `runner`: the real-time process around it: the stream endpoint (either role),
  the onboard link watchdog, 200 Hz pacing (times a rate factor), recording.
"""
