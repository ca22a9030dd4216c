"""`valve2d simulate`: one run of the valve from the command line."""
from __future__ import annotations

import sys

from .commands import Chirp, Sine, Step, check_amplitude, check_frequency
from .effects import parse_effect
from .errors import Valve2dError
from .model import EXPERIMENTS
from .parameters import PARAMETER_SETS, load_parameter_file, parameter_set, parse_assignment
from .recording import read_command, result_sidecar, write_recording
from .simulate import Run, report_slips, simulate


def add_valve_arguments(p) -> None:
    """Options shared by every command that builds a valve: parameters and effects."""
    p.add_argument("--param-set", default="paper", choices=list(PARAMETER_SETS),
                   help="named parameter set (docs/physics.md section 5); default: paper")
    p.add_argument("--params", metavar="FILE", help="TOML or JSON file of docs/physics.md parameter names")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override one parameter (SI units, angles in rad); repeatable")
    p.add_argument("--effect", action="append", default=[], metavar="NAME:PARAM=VALUE,...",
                   help="switch on an effect of docs/physics.md section 6; repeatable")
    p.add_argument("--dt", type=float, default=None, help="integration timestep [s] (default 25e-6)")
    p.add_argument("--mode", default="pwm", choices=["pwm", "smooth"], help="controller mode")


def valve_from_args(args):
    params = parameter_set(args.param_set)
    if args.params:
        params = load_parameter_file(args.params, base=params)
    overrides = dict(parse_assignment(s) for s in args.set)
    if overrides:
        params = params.replace(**overrides)
    effects = tuple(parse_effect(e) for e in args.effect)
    names = [e.name for e in effects]
    if len(set(names)) != len(names):
        raise Valve2dError("an effect was given twice with --effect")
    return params, effects


def configure_parser(p) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--input", metavar="FILE.csv", help="command from a CSV (columns t,u) or a recording")
    src.add_argument("--sine", nargs=2, type=float, metavar=("AMP_FRAC", "FREQ_HZ"))
    src.add_argument("--step", type=float, metavar="AMP_FRAC")
    src.add_argument("--chirp", nargs=3, type=float, metavar=("AMP_FRAC", "F0_HZ", "F1_HZ"))
    p.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    p.add_argument("--experiment", default="digital", choices=list(EXPERIMENTS),
                   help="digital: u -> controller -> valve; valve: spool rotation imposed (paper Fig. 4)")
    add_valve_arguments(p)
    p.add_argument("--discovered", metavar="FILE.json",
                   help="replay a discovered model (valve2d diagnose's <report>_discovered.json; docs/physics.md 12): "
                        "its base parameters and effects, then --set and --effect, plus its discovered terms")
    p.add_argument("--out", metavar="OUT.csv", help="write the recording (and OUT.json sidecar)")
    p.add_argument("--video", metavar="OUT.mp4", help="render the run off-screen (.mp4 or .gif)")


def command_from_args(args, params):
    stroke = params.full_stroke
    nyquist = 0.5 / params.T
    duration = args.duration
    if args.input:
        command, length = read_command(args.input, args.experiment)
        duration = length if duration is None else duration
        label = f"replay of {args.input}"
    elif args.sine:
        amp = check_amplitude(args.sine[0], "sine amplitude")
        f = check_frequency(args.sine[1], nyquist, "sine frequency")
        command, label = Sine(amp * stroke, f), f"sine {amp:g} of full stroke at {f:g} Hz"
        duration = max(0.05, 5.0 / f) if duration is None else duration
    elif args.step is not None:
        amp = check_amplitude(abs(args.step), "step amplitude") * (1 if args.step > 0 else -1)
        command, label = Step(amp * stroke), f"step {amp:g} of full stroke"
        duration = 0.03 if duration is None else duration
    else:
        amp = check_amplitude(args.chirp[0], "chirp amplitude")
        f0 = check_frequency(args.chirp[1], nyquist, "chirp start frequency")
        f1 = check_frequency(args.chirp[2], nyquist, "chirp end frequency")
        duration = 0.5 if duration is None else duration
        command, label = Chirp(amp * stroke, f0, f1, duration), f"chirp {amp:g} {f0:g}-{f1:g} Hz"
    if not duration > 0:
        raise Valve2dError(f"--duration = {duration} s must be positive")
    return command, duration, label


def run(args) -> int:
    params, effects = valve_from_args(args)
    discovered = ()
    if args.discovered:   # discovery hook (docs/physics.md 12; to re-apply on merge)
        from .discovery.model_file import apply_to

        params, effects, discovered = apply_to(args.discovered, params, effects, args.set)
    command, duration, label = command_from_args(args, params)
    result = simulate(Run(command, duration, params, effects, args.experiment, args.mode, args.dt, label,
                          discovered=discovered))
    report_slips(result)
    if args.out:
        sidecar = result_sidecar(result, label)
        if discovered:
            sidecar["discovered"] = [t.to_dict() for t in discovered]
        write_recording(args.out, result.columns(), sidecar)
        print(f"wrote {args.out} ({len(result.t)} samples, dt = {result.dt:g} s)")
    if args.video:
        from .render import render_video

        info = render_video(result, args.video)
        print(f"wrote {args.video} ({info})")
    if not args.out and not args.video:
        print(f"{label}: final theta = {result.theta[-1]:.6g} rad, x = {result.x[-1]:.6g} m, "
              f"slips = {result.slip_count}")
    return 0
