"""`valve2d simulate`: one run of the valve, written as a recording and/or a video."""
from __future__ import annotations

import math
from pathlib import Path

from ..errors import Valve2dError
from .options import add_valve_arguments, check_budget, check_output_file, valve_from_args

__all__ = ["configure_parser", "run", "command_from_args", "DEFAULT_STEP_DURATION_S",
           "DEFAULT_CHIRP_DURATION_S", "MIN_SINE_DURATION_S", "SINE_PERIODS"]

MIN_SINE_DURATION_S = 0.05     # a sine runs max(this, SINE_PERIODS periods) unless --duration is given
SINE_PERIODS = 5
DEFAULT_STEP_DURATION_S = 0.03
DEFAULT_CHIRP_DURATION_S = 0.5

_EXAMPLES = f"""\
examples:
  valve2d simulate --sine 0.25 150 --out run.csv              25 % of full stroke at 150 Hz
  valve2d simulate --step 0.5 --out step.csv --video step.mp4
  valve2d simulate --step -0.1 --duration 0.01                a step down; prints the final state
  valve2d simulate --chirp 0.1 5 500 --duration 0.5 --out chirp.csv
  valve2d simulate --input command.csv --out run.csv          columns t [s], u [rad]; or a recording
  valve2d simulate --experiment valve --sine 0.1 200 --out valve.csv
  valve2d simulate --param-set paper-as-printed --set h0=0.06e-3 \\
                   --effect rotary_friction:T_f=0.002 --sine 0.1 50

Amplitudes are fractions of the full stroke N_0*dtheta (7.2 deg for the paper's
valve); beyond it a command is refused, from every source. Default durations:
a sine max({MIN_SINE_DURATION_S:g} s, {SINE_PERIODS} periods), a step {DEFAULT_STEP_DURATION_S:g} s, \
a chirp {DEFAULT_CHIRP_DURATION_S:g} s, a command file its
own length. The recording: CSV with t [s], u [rad], theta [rad], x [m], field_angle,
command_angle, rotor_angle [rad], chamber_pressure [Pa], slips; its sidecar NAME.json
holds the parameters, effects, timestep and slip count (docs/recordings.md).
"""


def configure_parser(p) -> None:
    from ..effects import VOCABULARY
    from ..model import EXPERIMENTS
    from .effects import effects_table
    from .params import params_table

    p.description = ("Simulate the valve (MuJoCo with the valve2d plugin) under one command and write the "
                     "run as a recording (CSV + JSON sidecar) and/or an off-screen video.")
    p.epilog = (_EXAMPLES + f"\neffects ({len(VOCABULARY)}; --effect NAME:PARAM=VALUE,...):\n"
                + effects_table(indent="  ") + "\n\nparameters (--set NAME=VALUE, --params FILE):\n"
                + params_table(indent="  "))
    g = p.add_argument_group("the command (one of)")
    src = g.add_mutually_exclusive_group(required=True)
    src.add_argument("--sine", nargs=2, type=float, metavar=("AMP_FRAC", "FREQ_HZ"),
                     help=f"u = A sin(2 pi f t): A as a fraction of the full stroke in (0, 1], f [Hz] below "
                          f"the controller's Nyquist 1/(2T); runs max({MIN_SINE_DURATION_S:g} s, "
                          f"{SINE_PERIODS} periods) unless --duration")
    src.add_argument("--step", type=float, metavar="AMP_FRAC",
                     help=f"a step at t = 0 to AMP_FRAC of the full stroke (negative: downwards); runs "
                          f"{DEFAULT_STEP_DURATION_S:g} s unless --duration")
    src.add_argument("--chirp", nargs=3, type=float, metavar=("AMP_FRAC", "F0_HZ", "F1_HZ"),
                     help=f"a linear chirp from F0 to F1 [Hz] over the run; runs {DEFAULT_CHIRP_DURATION_S:g} s "
                          f"unless --duration")
    src.add_argument("--input", metavar="FILE.csv",
                     help="the command from a CSV (columns t [s], u [rad]) or a recording (its u is replayed; "
                          "its theta for --experiment valve); runs the file's length unless --duration")
    p.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                   help="simulated time [s] (default: by the command, see the command options)")
    p.add_argument("--experiment", default="digital", choices=list(EXPERIMENTS),
                   help="digital: u -> controller -> stepper -> spool; valve: the spool rotation imposed "
                        "(the paper's Fig. 4 rig)")
    add_valve_arguments(p)
    p.add_argument("--discovered", metavar="FILE.json",
                   help="replay a discovered model (valve2d diagnose's <report>_discovered.json; docs/physics.md 12): "
                        "its base parameters and effects, then --set and --effect, plus its discovered terms")
    g = p.add_argument_group("outputs (checked before the run; written atomically)")
    g.add_argument("--out", metavar="OUT.csv",
                   help="write the recording OUT.csv and its sidecar OUT.json (without --out and --video: "
                        "the final state is printed)")
    g.add_argument("--video", metavar="OUT.mp4",
                   help="render the run off-screen into an .mp4 or .gif (slow motion, magnified; "
                        "factors printed in each frame)")


def command_from_args(args, params):
    """(command, duration [s], label) of the command options, every value checked."""
    from ..commands import Chirp, Sine, Step, check_amplitude, check_frequency
    from ..recording import read_command

    stroke = params.full_stroke
    nyquist = 0.5 / params.T
    duration = args.duration
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise Valve2dError(f"--duration = {duration:g} s must be positive")
    if args.input:
        command, length = read_command(args.input, args.experiment, params)
        duration = length if duration is None else duration
        label = f"replay of {args.input}"
    elif args.sine:
        amp = check_amplitude(args.sine[0], "--sine amplitude", stroke)
        f = check_frequency(args.sine[1], nyquist, "--sine frequency")
        command, label = Sine(amp * stroke, f), f"sine {amp:g} of full stroke at {f:g} Hz"
        duration = max(MIN_SINE_DURATION_S, SINE_PERIODS / f) if duration is None else duration
    elif args.step is not None:
        value = args.step
        if not math.isfinite(value) or value == 0:
            raise Valve2dError(f"--step amplitude = {value:g} must be a non-zero fraction of the full stroke "
                               f"in [-1, 1]")
        amp = math.copysign(check_amplitude(abs(value), "--step amplitude", stroke), value)
        command, label = Step(amp * stroke), f"step {amp:g} of full stroke"
        duration = DEFAULT_STEP_DURATION_S if duration is None else duration
    else:
        amp = check_amplitude(args.chirp[0], "--chirp amplitude", stroke)
        f0 = check_frequency(args.chirp[1], nyquist, "--chirp start frequency")
        f1 = check_frequency(args.chirp[2], nyquist, "--chirp end frequency")
        duration = DEFAULT_CHIRP_DURATION_S if duration is None else duration
        command, label = Chirp(amp * stroke, f0, f1, duration), f"chirp {amp:g} {f0:g}-{f1:g} Hz"
    return command, duration, label


def _check_outputs(args) -> None:
    """Every output path, before the run."""
    if args.out:
        out = Path(args.out)
        if out.suffix.lower() != ".csv":
            raise Valve2dError(f"--out {out}: a recording is a .csv file (its sidecar is written beside it "
                               f"as {out.with_suffix('.json').name})")
        check_output_file(out, "recording")
        check_output_file(out.with_suffix(".json"), "sidecar")
    if args.video:
        from ..render import check_video_path

        check_video_path(args.video)
        if args.out and Path(args.video).resolve() in (Path(args.out).resolve(),
                                                       Path(args.out).with_suffix(".json").resolve()):
            raise Valve2dError(f"--video {args.video} would overwrite the recording")


def run(args) -> int:
    from ..simulate import Run, report_slips, simulate

    params, effects = valve_from_args(args)
    discovered = ()
    if args.discovered:   # a discovered model (docs/physics.md 12)
        from ..discovery.model_file import apply_to

        params, effects, discovered = apply_to(args.discovered, params, effects, args.set)
    command, duration, label = command_from_args(args, params)
    _check_outputs(args)
    the_run = Run(command, duration, params, effects, args.experiment, args.mode, args.dt, label,
                  discovered=discovered)
    check_budget([the_run], f"--duration {duration:g} s")
    result = simulate(the_run)
    report_slips(result)
    if args.out:
        from ..recording import result_sidecar, write_recording

        sidecar = result_sidecar(result, label)
        if discovered:
            sidecar["discovered"] = [t.to_dict() for t in discovered]
        write_recording(args.out, result.columns(), sidecar)
        print(f"wrote {args.out} and {Path(args.out).with_suffix('.json')} ({len(result.t)} samples, "
              f"dt = {result.dt:g} s)")
    if args.video:
        from ..render import render_video

        info = render_video(result, args.video)
        print(f"wrote {args.video} ({info})")
    if not args.out and not args.video:
        print(f"{label}: final theta = {result.theta[-1]:.6g} rad ({math.degrees(result.theta[-1]):.4g} deg), "
              f"x = {result.x[-1]:.6g} m, chamber pressure = {result.chamber_pressure[-1]:.4g} Pa, "
              f"slips = {result.slip_count} teeth")
    return 0
