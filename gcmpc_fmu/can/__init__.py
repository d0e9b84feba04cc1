"""Steer-by-wire CAN bridge: DBC codec, AUTOSAR E2E profile 1, safety monitor, ECU node, transports.

Modules (one job each): :mod:`.dbc` loads the network description and encodes / decodes frames
(clamping before encoding, range checks after decoding), :mod:`.e2e` protects and checks frames
with E2E profile 1 and runs the per-message receive state machine, :mod:`.monitor` is the angle /
rate safety monitor, :mod:`.ecu` the assistance ECU node, :mod:`.transport` builds python-can
buses from a configuration, :mod:`.buslog` records the bus, :mod:`.cli` is ``gcmpc-ecu``.
"""
