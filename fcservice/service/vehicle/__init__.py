"""The vehicle room: pure decisions about the vehicle the service flies.

- `trust`: which frames are the vehicle's (its ids, the address its heartbeats come from, the
  signature), and when a heartbeat may name a vehicle anew.
- `status`: what the vehicle last told us (the shell's record, written only by mavlink-rx).
- `profile`: the autopilot profile interface — mode encoding and confirmation, arming, landing
  and disarm rules, message intervals, the state it streams, how a `Setpoint` becomes its
  setpoint message, what it supports — and `profile_for`, the choice from HEARTBEAT's
  autopilot field.
- `px4`: PX4's profile. An ArduPilot profile is one more module beside it, registered in
  `profile.PROFILES`.

Nothing here does I/O or reads a clock: the shell (`fcservice.service.app`) and the mission
(`fcservice.service.mission`) ask, and send what the answers say.
"""
