"""Design and tolerance studies of the valve (`valve2d sweep STUDY.toml`).

    from valve2d.sim.study import load_study, run_study
    study = load_study("docs/studies/tolerance.toml")
    run = run_study(study, engine="local", out="tolerance_results")
    run.results            # results.parquet: one row per valve, inputs then outputs

Modules, in the order a study uses them: `spec` (the study file, validated),
`valves` (every valve drawn up front from the seed), `bandwidth` (the -3 dB
search, many valves per rollout), `characterise` (what is measured on each
valve), `runner` (chunks, parts and manifest, the local and Ray engines,
resuming), `summary` (statistics, sensitivities, the figure), `cli`
(`valve2d sweep`).
"""
from .characterise import characterise_valves, output_columns
from .runner import StudyRun, run_study
from .spec import Study, load_study, parse_study
from .summary import Summary, summarise
from .valves import Valve, ValveSet, valve_set

__all__ = ["Study", "StudyRun", "Summary", "Valve", "ValveSet", "characterise_valves", "load_study",
           "output_columns", "parse_study", "run_study", "summarise", "valve_set"]
