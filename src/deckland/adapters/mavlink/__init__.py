"""Companion side of MAVLink: fly the mission through a PX4 or ArduPilot autopilot.

One job per module:

* :mod:`.ids` -- the MAVLink numbers this package uses (message ids, commands, flags);
* :mod:`.dialect` -- PX4 vs ArduPilot: mode numbers, set-point rules, gimbal and landing commands;
* :mod:`.conversions` -- pure NED/FRD <-> ENU/FLU conversions of telemetry and commands;
* :mod:`.link` -- the connection: heartbeat, autopilot lock, signing, filtering and counters;
* :mod:`.telemetry` -- received messages -> :class:`deckland.messages.Observation`;
* :mod:`.safety` -- the supervisor deciding whether deckland may command at all;
* :mod:`.commander` -- :class:`deckland.messages.Command` -> MAVLink messages, command ACKs;
* :mod:`.session` -- the real-time loop tying them to the mission.

pymavlink (extra ``mavlink``) does all the framing; only :mod:`.link` imports it.
"""
