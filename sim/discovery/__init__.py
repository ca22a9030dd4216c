"""Discovery: terms outside the vocabulary, modelled and judged (docs/physics.md section 12).

    from valve2d.sim.discovery import discover
    result = discover(replayer, targets, base_spec, splits)   # the diagnosis's Replayer and three splits
    result.entries()        # docs/recordings.md explanation[] entries (result.Discovered, "discovered": true)
    result.model_file()     # the file `valve2d simulate --discovered FILE` replays

`valve2d diagnose` runs the stage itself (sim/diagnosis/engine.py `diagnose(...,
discover=...)`) and renders it (sim/diagnosis/report.py).

Modules, in the order the stage uses them: `terms` (ports, variables, kinds:
the registry of shapes, each with its equation and its C code in
sim/native/valve_discrepancy.c), `sensor` (sensor-port terms on the measured
signals), `replay` (the diagnosis's model spec with discovered terms), `ports`
(which port the residual points to), `library` (the candidates per port),
`regression` (sensitivity columns from rollouts, STLSQ), `periodic` (lines of
the residual, ripple at a fixed frequency), `stage` (refit in rollouts,
judgement on the selection split, test figures), `words` (the engineer's
words, the JSON entries, the model file's content), `model_file` (reading and
writing it), `campaigns` (recording sets with concealed terms, for tests and
benchmarks).
"""
from ..diagnosis.select import Splits
from .model_file import DiscoveredModel, load
from .replay import DiscoverySpec
from .stage import Budget, DiscoveryResult, discover
from .terms import KINDS, PORTS, VARIABLES, Term

__all__ = ["Budget", "DiscoveredModel", "DiscoveryResult", "DiscoverySpec", "KINDS", "PORTS", "Splits", "Term",
           "VARIABLES", "discover", "load"]
