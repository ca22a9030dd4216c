"""Discovery: terms outside the vocabulary (docs/physics.md section 12).

Modules: `terms` (ports, variables, kinds: the registry of shapes), `sensor`
(sensor-port terms on the measured signals), `replay` (the diagnosis's
Replayer with discovered terms).
"""
