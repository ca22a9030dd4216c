"""`valve2d audit`: every numeric claim of the paper recomputed (sim/audit.py), written
by sim/report/audit.py."""
from __future__ import annotations

from .options import add_progress_argument, add_valve_arguments, prepare_outputs, progress_enabled, valve_from_args

__all__ = ["configure_parser", "run", "OUTPUTS"]

OUTPUTS = ("audit.md", "audit.json", "k_lambda.png", "valve_steps.png", "rate_limiter_df.png",
           "rate_limiter_waveforms.png", "step_loss.png", "bode.png")

_EXAMPLES = """\
examples:
  valve2d audit --out audit/                       the paper's valve (about a minute)
  valve2d audit --out audit_fast/ --fast           coarser simulated searches, same verdicts
  valve2d audit --effect rotary_friction:T_f=2e-3 --out audit_friction/

Writes audit.md (claim, the paper's value, the recomputed value, a verdict: holds,
misprint, wrong or unverifiable, and how it was computed), audit.json (the same rows with
their numbers, SI) and the figures. With --params/--set/--effect the given valve takes
the paper set's role in every simulation (its Table 4 twin, J_g = 1.5e-5 kg m^2, the
paper-as-printed role); the linear theory and the paper's quoted values stay the paper's.
"""


def configure_parser(p) -> None:
    p.description = "Recompute and check every numeric claim of the paper (Ruan, Ukrainetz & Burton)."
    p.epilog = _EXAMPLES
    p.add_argument("--out", default="audit", metavar="DIR",
                   help="output folder, created if missing (audit.md, audit.json, figures)")
    p.add_argument("--fast", action="store_true",
                   help="coarser simulated searches (same claims and verdicts, less resolved numbers)")
    add_valve_arguments(p, numerics=False)
    add_progress_argument(p)


def run(args) -> int:
    from ..audit import VERDICTS, run_audit

    params, effects = valve_from_args(args)
    out = prepare_outputs(args.out, OUTPUTS)
    report = run_audit(out, params, effects, fast=args.fast, progress=progress_enabled(args))
    counts = {v: sum(c.verdict == v for c in report.claims) for v in VERDICTS}
    print(f"wrote {report.path} and {len(report.figures) + 1} more files in {out} ({len(report.claims)} claims: "
          + ", ".join(f"{counts[v]} {v}" for v in VERDICTS) + f"; {report.runtime_s:.1f} s)")
    return 0
