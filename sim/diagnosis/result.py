"""The result of a diagnosis as typed values; `Diagnosis.to_json()` is the
machine-readable contract of docs/recordings.md section 3 (report.py renders
the same values for people). Numbers are SI; ratios are fractions (0.012 is
1.2 %).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["VERDICTS", "rounded", "pct", "FitFigures", "Explanation", "Discovered", "Rejected", "SplitNames",
           "RecordingSummary", "Diagnosis"]

VERDICTS = ("no_mismatch", "explained", "unexplained", "not_testable")


def rounded(v, n: int = 5):
    """A float to n significant digits (None for None, nan or inf)."""
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(f"{v:.{n}g}")


def pct(v, digits: int = 1, sign: bool = False) -> str:
    """A fraction as a percentage: pct(0.0123) == '1.2 %' ('-' for None, nan or inf)."""
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return f"{100 * v:{'+' if sign else ''}.{digits}f} %"


def _rd(d: dict) -> dict:
    return {k: rounded(v) for k, v in d.items()}


@dataclass(frozen=True)
class FitFigures:
    """What one explanation changes: NRMSE (band-limited, nuisances removed) over the whole
    set, over the recordings that did not fit it (held out), and over the test split,
    which took no part in any choice; selection scores (reduced chi-square)."""

    nrmse_before: float
    nrmse_after: float
    heldout_nrmse_before: float | None
    heldout_nrmse_after: float | None
    test_nrmse_before: float | None
    test_nrmse_after: float | None
    nrmse_by_signal_before: dict
    nrmse_by_signal_after: dict
    selection_score_before: float | None
    selection_score_after: float | None

    def to_json(self) -> dict:
        return {"nrmse_before": rounded(self.nrmse_before), "nrmse_after": rounded(self.nrmse_after),
                "heldout_nrmse_before": rounded(self.heldout_nrmse_before),
                "heldout_nrmse_after": rounded(self.heldout_nrmse_after),
                "test_nrmse_before": rounded(self.test_nrmse_before),
                "test_nrmse_after": rounded(self.test_nrmse_after),
                "nrmse_by_signal_before": _rd(self.nrmse_by_signal_before),
                "nrmse_by_signal_after": _rd(self.nrmse_by_signal_after),
                "selection_score_before": rounded(self.selection_score_before),
                "selection_score_after": rounded(self.selection_score_after)}


@dataclass(frozen=True)
class Explanation:
    """One effect (or recalibration) of the explanation."""

    kind: str                      # "effect" | "recalibration"
    name: str                      # effect name, or the recalibrated parameter
    hypothesis: str
    params: dict
    interval95: dict
    interval95_statistical: dict
    identifiable: dict
    evidence: str
    fit: FitFigures
    notes: tuple = ()
    equally_good: tuple = ()       # dicts: hypothesis, params, selection score, note
    nominal: float | None = None   # recalibration: the nominal value
    discovered: bool = False

    def to_json(self) -> dict:
        head = {"effect": self.name} if self.kind == "effect" else {"parameter": self.name,
                                                                    "nominal": rounded(self.nominal)}
        out = {**head, "params": _rd(self.params),
               "interval95": {k: [rounded(a), rounded(b)] for k, (a, b) in self.interval95.items()},
               "interval95_statistical": {k: [rounded(a), rounded(b)]
                                          for k, (a, b) in self.interval95_statistical.items()},
               "identifiable": dict(self.identifiable), "evidence": self.evidence, "discovered": self.discovered,
               "fit": self.fit.to_json(), "hypothesis": self.hypothesis, "notes": list(self.notes)}
        if self.equally_good:
            out["equally_good"] = [dict(e) for e in self.equally_good]
        return out


@dataclass(frozen=True)
class Discovered:
    """One term found outside the vocabulary (docs/physics.md 12), labelled discovered
    everywhere and never named as an effect: `port`, the `shape` a scorer compares,
    the `term` in the valve's symbols, its kind and variable, the engineer's `words`,
    its parameters with intervals and units, what it changes (`fit`), the vocabulary
    effects whose sensitivity it resembles and why they were rejected, equally good
    alternatives."""

    port: str
    port_family: str
    shape: str
    term: str
    variable: str
    term_kind: str                 # terms.KINDS name (JSON "kind")
    words: str
    params: dict
    interval95: dict
    interval95_statistical: dict
    identifiable: dict
    units: dict
    evidence: str
    fit: FitFigures
    judged: str
    resembles: tuple = ()          # dicts: effect, correlation, why_rejected
    equally_good: tuple = ()       # dicts: terms, ports, selection score, note
    notes: tuple = ()

    kind = "discovered"            # beside Explanation.kind: an entry of `explanation` of its own kind
    discovered = True

    def to_json(self) -> dict:
        out = {"discovered": True, "label": "discovered", "port": self.port, "port_family": self.port_family,
               "shape": self.shape, "term": self.term, "variable": self.variable, "kind": self.term_kind,
               "words": self.words, "params": _rd(self.params),
               "interval95": {k: [rounded(a), rounded(b)] for k, (a, b) in self.interval95.items()},
               "interval95_statistical": {k: [rounded(a), rounded(b)]
                                          for k, (a, b) in self.interval95_statistical.items()},
               "identifiable": dict(self.identifiable), "units": dict(self.units), "evidence": self.evidence,
               "fit": self.fit.to_json(), "judged": self.judged, "resembles": [dict(r) for r in self.resembles],
               "notes": list(self.notes)}
        if self.equally_good:
            out["equally_good"] = [dict(e) for e in self.equally_good]
        return out


@dataclass(frozen=True)
class Rejected:
    hypothesis: str
    kind: str
    name: str
    why: str
    stage: int
    fitted: dict | None = None

    def to_json(self) -> dict:
        out = {("effect" if self.kind == "effect" else "recalibration"): self.name, "hypothesis": self.hypothesis,
               "why": self.why, "stage": self.stage}
        if self.fitted:
            out["fitted"] = _rd(self.fitted)
        return out


@dataclass(frozen=True)
class SplitNames:
    fit: tuple
    selection: tuple
    test: tuple
    notes: tuple = ()

    def to_json(self) -> dict:
        return {"fit": list(self.fit), "selection": list(self.selection), "test": list(self.test),
                "notes": list(self.notes)}


@dataclass(frozen=True)
class RecordingSummary:
    name: str
    label: str
    kind: str
    experiment: str
    amplitude_frac: float
    frequency_hz: float | None
    lines_hz: tuple
    sample_rate_hz: float
    uniform: bool
    split: str | None
    compared: tuple
    nrmse_nominal: dict
    nrmse_final: dict

    def to_json(self) -> dict:
        return {"name": self.name, "label": self.label, "kind": self.kind, "experiment": self.experiment,
                "amplitude_frac": rounded(self.amplitude_frac, 4), "frequency_hz": self.frequency_hz,
                "lines_hz": list(self.lines_hz), "sample_rate_hz": rounded(self.sample_rate_hz, 6),
                "uniform_sampling": self.uniform, "split": self.split, "compared_signals": list(self.compared),
                "nrmse_nominal": _rd(self.nrmse_nominal), "nrmse_final": _rd(self.nrmse_final)}


@dataclass
class Diagnosis:
    """Everything a diagnosis concludes (docs/recordings.md section 3)."""

    verdict: str
    verdict_note: str = ""
    mismatch: dict = field(default_factory=dict)
    explanation: list = field(default_factory=list)            # [Explanation | Discovered]
    partial_explanation: list = field(default_factory=list)    # [Explanation | Discovered]
    remaining: list = field(default_factory=list)              # [structure.Structure]
    rejected: list = field(default_factory=list)               # [Rejected]
    splits: SplitNames | None = None
    nuisances: dict = field(default_factory=dict)              # name -> signal -> nuisance.BlockNuisances
    not_compared: dict = field(default_factory=dict)           # name -> signal -> why
    command_timing: dict = field(default_factory=dict)         # name -> ambiguous jumps and how they were read
    hypotheses: list = field(default_factory=list)             # table rows (dicts)
    scores: dict = field(default_factory=dict)
    noise: dict = field(default_factory=dict)
    thresholds: dict = field(default_factory=dict)
    nominal: dict = field(default_factory=dict)
    recordings: list = field(default_factory=list)             # [RecordingSummary]
    discriminating_experiment: list = field(default_factory=list)
    suggestion: dict | None = None
    discovery: dict | None = None                              # the discovery stage (docs/physics.md 12.6)
    consistency: list = field(default_factory=list)            # per fitted value: do the recordings agree?
    limitations: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {self.verdict!r}")

    @property
    def recalibrated(self) -> dict:
        if self.verdict != "explained":
            return {}
        return {e.name: e.params[e.name] for e in self.explanation if e.kind == "recalibration"}

    def to_json(self) -> dict:
        explained = self.verdict == "explained"
        out = {
            "verdict": self.verdict,
            "verdict_note": self.verdict_note,
            "mismatch": self.mismatch,
            "explanation": [e.to_json() for e in self.explanation if e.kind in ("effect", "discovered")]
            if explained else [],
            "recalibrated": {k: rounded(v) for k, v in self.recalibrated.items()},
            "remaining": [s.to_json() for s in self.remaining],
            "rejected": [r.to_json() for r in self.rejected],
            "splits": self.splits.to_json() if self.splits else {"fit": [], "selection": [], "test": [], "notes": []},
            "nuisances": {name: {sig: nz.to_json() for sig, nz in by.items()} for name, by in self.nuisances.items()},
        }
        recal = [e.to_json() for e in self.explanation if e.kind == "recalibration"]
        if explained and recal:
            out["recalibration"] = recal
        if self.partial_explanation:
            out["partial_explanation"] = [e.to_json() for e in self.partial_explanation]
        if self.not_compared:
            out["not_compared"] = self.not_compared
        if self.command_timing:
            out["command_timing"] = self.command_timing
        if self.discriminating_experiment:
            out["discriminating_experiment"] = self.discriminating_experiment
        if self.suggestion:
            out["suggestion"] = self.suggestion
        if self.discovery is not None:
            out["discovery"] = self.discovery
        if self.consistency:
            out["consistency"] = self.consistency
        out.update({"limitations": list(self.limitations), "hypotheses": self.hypotheses, "scores": self.scores,
                    "noise": self.noise, "thresholds": self.thresholds,
                    "nominal": self.nominal, "recordings": [r.to_json() for r in self.recordings],
                    "timing": self.timing})
        return _clean(out)


def _clean(v):
    """JSON-safe: numpy scalars to Python, non-finite floats to None."""
    import numpy as np

    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    return v
