"""`valve2d bode`: sine-dwell frequency-response sweeps (sim/frequency.py), written by
sim/report/bode.py."""
from __future__ import annotations

import sys

from .options import (
    add_progress_argument,
    add_sweep_arguments,
    add_valve_arguments,
    check_budget,
    parse_amplitudes,
    parse_frequencies,
    prepare_outputs,
    progress_enabled,
    valve_from_args,
)

__all__ = ["configure_parser", "run", "OUTPUTS"]

OUTPUTS = ("bode.csv", "bode.png", "bandwidth.png")

_EXAMPLES = """\
examples:
  valve2d bode --out bode/                                 4 amplitudes x 30 frequencies, with theory
  valve2d bode --amplitudes 0.25 --freqs 50:400:8 --out bode25/
  valve2d bode --experiment valve --amplitudes 0.1 --out rig/   the paper's Fig. 4 rig
  valve2d bode --effect coil_lag:tau_e=2e-4 --out lag/

Each point is a sine dwell of the nonlinear simulation; the first harmonics are fitted over
whole periods after the transient (sim/frequency.py). Writes bode.csv (one row per dwell:
frequency_hz, amplitude_frac, gain_db, phase_deg, distortion, slips, each part's gain and
phase), bode.png and bandwidth.png, and prints the -3 dB / -90 deg table [Hz].
"""


def configure_parser(p) -> None:
    from ..frequency import DEFAULT_AMPLITUDES, DEFAULT_F_MIN_HZ, DEFAULT_POINTS
    from ..model import EXPERIMENTS

    p.description = "Frequency response of the simulated valve: sine dwells across amplitudes and frequencies."
    p.epilog = _EXAMPLES
    add_sweep_arguments(p, DEFAULT_AMPLITUDES, DEFAULT_F_MIN_HZ, DEFAULT_POINTS, 0.95)
    p.add_argument("--experiment", default="digital", choices=list(EXPERIMENTS),
                   help="digital: u -> controller -> valve; valve: the spool rotation imposed (paper Fig. 4)")
    add_valve_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help=f"output folder, created if missing ({', '.join(OUTPUTS)})")
    add_progress_argument(p)


def run(args) -> int:
    from ..frequency import bandwidth_table, default_frequencies, plan_runs, sweep
    from ..report.bode import format_table, paper_line, write_outputs

    params, effects = valve_from_args(args)
    amps = parse_amplitudes(args.amplitudes, params.full_stroke)
    freqs = default_frequencies(params) if args.freqs is None else parse_frequencies(args.freqs, params)
    plan = plan_runs(params, effects, amps, freqs, experiment=args.experiment, mode=args.mode, dt=args.dt)
    out = prepare_outputs(args.out, OUTPUTS)
    check_budget(plan[0], "this sweep")
    result = sweep(params, effects, amps, freqs, experiment=args.experiment, mode=args.mode, dt=args.dt,
                   progress=progress_enabled(args), plan=plan)
    written = write_outputs(result, out)
    print(format_table(bandwidth_table(result)))
    if result.experiment == "digital":
        print(paper_line())
    total_slips = int(result.slips.sum())
    if total_slips:
        print(f"valve2d: warning: the stepper lost steps in {int((result.slips > 0).sum())} of "
              f"{len(result.slips)} dwells ({total_slips} teeth in all)", file=sys.stderr)
    print(f"wrote {', '.join(str(w) for w in written)} ({len(result.frequency_hz)} dwells)")
    return 0
