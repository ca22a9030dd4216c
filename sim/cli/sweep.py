"""`valve2d sweep STUDY.toml`: run a design or tolerance study (sim/study/).

    valve2d sweep STUDY.toml [--engine local|ray] [--address ADDR] [--out DIR]
                  [--format parquet|csv] [--workers N] [--chunk-size N] [--restart] [--no-progress]

Reads and validates the study file, then runs every valve (resuming from the
parts an earlier run of the same study left in --out), writes
results.parquet / results.csv, sensitivity.csv, summary.png and summary.md, and
prints the summary table.
"""
from __future__ import annotations

import sys

from ..study.runner import ENGINES, default_output_dir, run_study
from ..study.spec import FORMATS, load_study
from .options import add_progress_argument, progress_enabled

__all__ = ["configure_parser", "run"]

_EXAMPLES = """\
examples:
  valve2d sweep docs/studies/tolerance.toml                 1000-valve tolerance study, local rollout threads
  valve2d sweep docs/studies/tolerance.toml --engine ray    the same study on a local Ray cluster
  valve2d sweep study.toml --engine ray --address HOST:6379 --out results/
  valve2d sweep study.toml --format csv --chunk-size 50

The study file (docs/studies/README.md) names the parameters (drawn from distributions, a table
of measured valves or a grid), fixed effects, and what to characterise per valve (bandwidth,
Bode points, step-loss boundary, a diagnosis). A study interrupted and rerun resumes from the
chunks it already wrote; results are the same on either engine.
"""


def configure_parser(p) -> None:
    p.description = "Run a design or tolerance study of many valves (local rollout threads or Ray)."
    p.epilog = _EXAMPLES
    p.add_argument("study", metavar="STUDY.toml", help="the study file (docs/studies/README.md)")
    p.add_argument("--engine", default="local", choices=list(ENGINES),
                   help="local: this process on MuJoCo rollout threads (default); ray: a Ray cluster")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="join the Ray cluster at ADDR (default: start a local one); --engine ray only")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: [output] dir of the study, else STUDY_results)")
    p.add_argument("--format", default=None, choices=list(FORMATS),
                   help="results file format (default: [output] format of the study, else parquet)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local: rollout threads; ray: actors (default: all cores / all CPUs of the cluster)")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help="valves per chunk, the unit of work and of resuming (default: [output] chunk_size, 20)")
    p.add_argument("--restart", action="store_true",
                   help="discard the parts of an earlier run in --out instead of resuming")
    add_progress_argument(p)


def run(args) -> int:
    study = load_study(args.study)
    out = args.out if args.out is not None else default_output_dir(study)
    result = run_study(study, engine=args.engine, address=args.address, out=out, output_format=args.format,
                       workers=args.workers, chunk_size=args.chunk_size, restart=args.restart,
                       progress=progress_enabled(args))
    s = result.summary
    print(s.text)
    if result.skipped:
        print(f"resumed: {result.skipped} of {result.chunks} chunks (of {result.chunk_size} valves) were "
              f"already done in {result.out}")
    if s.failures:
        print(f"valve2d: warning: {s.failures} valve(s) failed; see the failure column of {result.results}",
              file=sys.stderr)
    written = [result.results, s.sensitivity_csv, s.figure, s.markdown]
    print("wrote " + ", ".join(str(w) for w in written if w is not None))
    return 0
