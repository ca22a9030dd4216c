"""Mismatch diagnosis of a recording set (docs/recordings.md, docs/physics.md section 6).

    from valve2d.sim.diagnosis import diagnose
    outcome = diagnose("campaign/")      # outcome.result is the docs/recordings.md JSON

Modules, in the order a diagnosis uses them: `describe` (what each recording
is), `replay` (simulating model specs on the recordings), `noise` (noise
estimate, band limit, tolerances), `residuals` (aligned, band-limited
comparison and score), `localize` (where the residual lives), `hypotheses`
(the vocabulary as fit candidates), `fit` (least squares, intervals),
`select` (split, screening, judgement), `discriminate` (the experiment that
separates equal explanations), `signatures` (data-driven shapes for an
unexplained residual), `engine` (the whole diagnosis), `report` (Markdown and
figures), `cli` (`valve2d diagnose`).
"""
__all__ = ["Outcome", "diagnose"]


def __getattr__(name):      # the engine (and its imports) load on first use
    if name in __all__:
        from . import engine

        return getattr(engine, name)
    raise AttributeError(name)
