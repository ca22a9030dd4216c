"""`valve2d steploss`: the step-loss map (sim/step_loss.py), written by
sim/report/steploss.py."""
from __future__ import annotations

import math

from ..errors import Valve2dError
from .options import (
    add_progress_argument,
    add_sweep_arguments,
    add_valve_arguments,
    check_budget,
    parse_amplitudes,
    parse_frequencies,
    parse_number_list,
    prepare_outputs,
    progress_enabled,
    valve_from_args,
)

__all__ = ["configure_parser", "run", "OUTPUTS"]

OUTPUTS = ("steploss.csv", "steploss.png")

_EXAMPLES = """\
examples:
  valve2d steploss --out steploss/                         7 amplitudes x 14 frequencies x 4 rate limits
  valve2d steploss --amplitudes 0.5,1 --freqs 50:400:6 --rate-factors 1,4 --out sl/
  valve2d steploss --param-set paper-as-printed --out sl_printed/

Each point is a sine dwell; a dwell slips when the stepper loses a tooth
(|Z (theta_m - theta_r)| crossing pi). Writes steploss.csv (one row per dwell) and
steploss.png, and prints the summary against the paper's Eq. 22-23 (rad/s, % of stroke).
"""


def configure_parser(p) -> None:
    from ..step_loss import DEFAULT_AMPLITUDES, DEFAULT_F_MIN_HZ, DEFAULT_POINTS, DEFAULT_RATE_FACTORS

    p.description = ("Where the stepper loses steps: sine dwells over amplitude x frequency, repeated with the "
                     "controller's rate limit theta_v/T scaled, against the paper's step-loss bounds.")
    p.epilog = _EXAMPLES
    add_sweep_arguments(p, DEFAULT_AMPLITUDES, DEFAULT_F_MIN_HZ, DEFAULT_POINTS, 0.9)
    p.add_argument("--rate-factors", default=",".join(f"{k:g}" for k in DEFAULT_RATE_FACTORS), metavar="K,L,...",
                   help="multipliers of the rate limit theta_v/T (theta_v scaled, T kept)")
    add_valve_arguments(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help=f"output folder, created if missing ({', '.join(OUTPUTS)})")
    add_progress_argument(p)


def run(args) -> int:
    from ..report.steploss import format_summary, write_outputs
    from ..step_loss import default_frequencies, plan_map, step_loss_map

    params, effects = valve_from_args(args)
    amps = parse_amplitudes(args.amplitudes, params.full_stroke, "empty list")
    factors = parse_number_list(args.rate_factors, "--rate-factors", "empty list")
    for k in factors:
        if not (math.isfinite(k) and k > 0):
            raise Valve2dError(f"--rate-factors: {k:g} must be a positive number")
    freqs = default_frequencies(params) if args.freqs is None else parse_frequencies(args.freqs, params)
    plan = plan_map(params, effects, amps, freqs, factors, mode=args.mode, dt=args.dt)
    out = prepare_outputs(args.out, OUTPUTS)
    check_budget(plan[0], "this map")
    result = step_loss_map(params, effects, amps, freqs, factors, mode=args.mode, dt=args.dt,
                           progress=progress_enabled(args), plan=plan)
    written = write_outputs(result, out)
    print(format_summary(result))
    print(f"wrote {', '.join(str(w) for w in written)} ({len(result.slips)} dwells)")
    return 0
