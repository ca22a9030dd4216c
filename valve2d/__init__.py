"""valve2d: physics-engine simulation of the 2D digital servo valve.

The package's parts live in the repository's top-level folders:
`models/` (MJCF), `controllers/` (rate-limited microstepping), `sim/`
(parameters, physics laws, stepping, frequency response, rendering,
diagnosis, CLI).
"""
__version__ = "0.1.0"
