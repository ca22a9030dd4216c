"""Discovery: terms outside the vocabulary, modelled and judged (docs/physics.md section 12).

    from valve2d.sim.discovery import discover, Splits
    result = discover(replayer, targets, base_spec, Splits(fit, selection, test))
    result.entries()        # docs/recordings.md explanation[] entries, "discovered": true
    result.model_file()     # the file `valve2d simulate --discovered FILE` replays

Modules, in the order the stage uses them: `terms` (ports, variables, kinds:
the registry of shapes, each with its equation and its C code in
sim/native/valve_discrepancy.c), `sensor` (sensor-port terms on the measured
signals), `replay` (the diagnosis's Replayer with discovered terms), `ports`
(which port the residual points to), `library` (the candidates per port),
`regression` (sensitivity columns from rollouts, STLSQ), `periodic` (lines of
the residual, ripple at a fixed frequency), `stage` (refit in rollouts,
judgement on the selection split, test figures), `words` (the engineer's
words, the JSON entries, the model file's content), `model_file` (reading and
writing it), `report` (the report section), `engine_hook` and `cli_hook` (how
`valve2d diagnose` calls it), `demo` (one discovered term end to end).
"""
from .model_file import DiscoveredModel, load
from .replay import DiscoveryReplayer, DiscoverySpec
from .stage import Budget, DiscoveryResult, Splits, discover
from .terms import KINDS, PORTS, VARIABLES, Term

__all__ = ["Budget", "DiscoveredModel", "DiscoveryReplayer", "DiscoveryResult", "DiscoverySpec", "KINDS", "PORTS",
           "Splits", "Term", "VARIABLES", "discover", "load"]
