"""The embedded simulator served as a MAVLink vehicle (``deckland sim-vehicle``).

Modules, one job each: :mod:`.dialect` (what differs between PX4 and ArduPilot),
:mod:`.autopilot` (the mode, arming and set-point state machine; pure, no sockets),
:mod:`.world` (the simulated world stepped on the wall clock, with its truth log),
:mod:`.link` (pymavlink I/O, signing, counters, message intervals), :mod:`.telemetry`
(MAVLink messages from the vehicle's state), :mod:`.handler` (incoming messages to the
autopilot), :mod:`.mjpeg` (the camera stream over HTTP), :mod:`.proxy` (the world around an
external SITL autopilot), :mod:`.server` (the loop that ties them together) and
:mod:`.session` (the composition root of one run).
"""
