"""`valve2d demo --out DIR`: the README's demo on the default valve (`paper` set).

It writes, into DIR:
  sine_25pct_150Hz.csv/.json   a recording of a 25 % full-stroke sine at 150 Hz
  step_25pct.csv/.json         a 25 % step
  traces.png                   command, field, spool angle and displacement of both runs
  valve.png, valve.mp4         a rendered frame and a slow-motion video of the sine run
  bode/                        `valve2d bode` (4 amplitudes x 30 frequencies) with theory
  audit/audit.md               `valve2d audit`: every numeric claim of the paper, checked
  campaign/                    a synthetic test campaign with one concealed effect
  diagnosis/                   `valve2d diagnose` of that campaign (report.md, diagnosis.json)
"""
from __future__ import annotations

import time

from ..errors import Valve2dError
from .options import add_progress_argument, check_output_file, prepare_output_dir, progress_enabled

__all__ = ["configure_parser", "run", "PARTS"]

PARTS = ("recordings", "video", "bode", "audit", "diagnosis")
_RECORDINGS = ("sine_25pct_150Hz", "step_25pct")


def configure_parser(p) -> None:
    p.description = ("The README's demo on the default valve (the `paper` set): two recordings and their "
                     "traces, a rendered frame and video, the Bode sweep, the paper audit, and the diagnosis of "
                     "a synthetic campaign with one concealed effect.")
    p.epilog = ("examples:\n  valve2d demo --out demo_output\n  valve2d demo --out quick --skip video,audit\n\n"
                "Outputs: " + "; ".join(line.strip() for line in __doc__.split("into DIR:")[1].strip().splitlines())
                + "\n")
    p.add_argument("--out", default="demo_output", metavar="DIR", help="output folder, created if missing")
    p.add_argument("--skip", default="", metavar="PART,...",
                   help=f"comma-separated parts to skip: {','.join(PARTS)}")
    add_progress_argument(p)


def _check_outputs(out, skip) -> None:
    """Every output of the demo, before the first run."""
    for name in _RECORDINGS:
        check_output_file(out / f"{name}.csv", "recording")
        check_output_file(out / f"{name}.json", "sidecar")
    check_output_file(out / "traces.png", "figure")
    if "video" not in skip:
        check_output_file(out / "valve.png", "picture")
        check_output_file(out / "valve.mp4", "video")
    for part in ("bode", "audit"):
        if part not in skip:
            prepare_output_dir(out / part)
    if "diagnosis" not in skip:
        prepare_output_dir(out / "campaign")
        check_output_file(out / "campaign_truth.json", "truth file")
        prepare_output_dir(out / "diagnosis")


def run(args) -> int:
    from ..commands import Sine, Step
    from ..parameters import PAPER
    from ..recording import result_sidecar, write_recording
    from ..report.traces import plot_traces
    from ..simulate import Run, report_slips, simulate_batch
    from . import main as cli_main

    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    unknown = skip - set(PARTS)
    if unknown:
        raise Valve2dError(f"--skip: unknown part '{sorted(unknown)[0]}' (known: {', '.join(PARTS)})")
    out = prepare_output_dir(args.out)
    _check_outputs(out, skip)
    quiet = [] if progress_enabled(args) else ["--no-progress"]
    t_start = time.perf_counter()
    stroke = PAPER.full_stroke
    runs = [Run(Sine(0.25 * stroke, 150.0), 0.06, label="sine 25 % of full stroke at 150 Hz"),
            Run(Step(0.25 * stroke), 0.02, label="step 25 % of full stroke")]
    results = simulate_batch(runs)
    for name, r in zip(_RECORDINGS, results):
        report_slips(r)
        write_recording(out / f"{name}.csv", r.columns(), result_sidecar(r))
    plot_traces(results, out / "traces.png")
    print(f"[demo] recordings and traces.png in {out}")
    if "video" not in skip:
        from ..render import render_frame, render_video

        render_frame(results[0], 0.0125, out / "valve.png")
        info = render_video(results[0], out / "valve.mp4")
        print(f"[demo] valve.png, valve.mp4 ({info})")
    status = 0
    if "bode" not in skip:
        status |= cli_main(["bode", "--out", str(out / "bode"), *quiet])
    if "audit" not in skip:
        status |= cli_main(["audit", "--out", str(out / "audit"), *quiet])
    if "diagnosis" not in skip:
        from ..campaign import demo_campaign

        campaign_dir = out / "campaign"
        demo_campaign(campaign_dir)
        rec_dir = campaign_dir / "recordings" if (campaign_dir / "recordings").is_dir() else campaign_dir
        diag = out / "diagnosis"
        status |= cli_main(["diagnose", str(rec_dir), "--json", str(diag / "diagnosis.json"),
                            "--report", str(diag / "report.md"), *quiet])
    print(f"[demo] done in {time.perf_counter() - t_start:.1f} s; outputs in {out}/")
    return status
