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
from pathlib import Path

from .commands import Sine, Step
from .errors import Valve2dError
from .parameters import PAPER
from .recording import result_sidecar, write_recording
from .simulate import Run, report_slips, simulate_batch

_PARTS = ("recordings", "video", "bode", "audit", "diagnosis")


def configure_parser(p) -> None:
    p.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    p.add_argument("--skip", default="", help=f"comma-separated parts to skip: {','.join(_PARTS)}")


def _plot_traces(results, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, len(results), figsize=(6 * len(results), 6), squeeze=False)
    for col, r in enumerate(results):
        t_ms = r.t * 1e3
        ax = axes[0, col]
        ax.plot(t_ms, np.degrees(r.u), label="command u", lw=1)
        ax.plot(t_ms, np.degrees(r.field_angle), label="field angle (PWM)", lw=0.6, alpha=0.7)
        ax.plot(t_ms, np.degrees(r.command_angle), label="rate-limited command", lw=1)
        ax.plot(t_ms, np.degrees(r.theta), label="spool angle theta", lw=1.4)
        ax.set_ylabel("angle [deg]")
        ax.set_title(r.run.label)
        ax.legend(fontsize=7, loc="lower right")
        ax = axes[1, col]
        ax.plot(t_ms, r.x * 1e6, label="spool displacement x", lw=1.4)
        ax.plot(t_ms, r.run.params.screw_lead * r.theta * 1e6, "--", label="R tan(beta) theta", lw=1)
        ax.set_xlabel("t [ms]")
        ax.set_ylabel("x [um]")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args) -> int:
    from .cli import main as cli_main

    out = Path(args.out)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    unknown = skip - set(_PARTS)
    if unknown:
        raise Valve2dError(f"--skip: unknown part '{sorted(unknown)[0]}' (known: {', '.join(_PARTS)})")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise Valve2dError(f"{out}: cannot create output folder ({exc.strerror})") from None
    t_start = time.perf_counter()
    stroke = PAPER.full_stroke
    runs = [Run(Sine(0.25 * stroke, 150.0), 0.06, label="sine 25 % of full stroke at 150 Hz"),
            Run(Step(0.25 * stroke), 0.02, label="step 25 % of full stroke")]
    results = simulate_batch(runs)
    for name, r in zip(("sine_25pct_150Hz", "step_25pct"), results):
        report_slips(r)
        write_recording(out / f"{name}.csv", r.columns(), result_sidecar(r))
    _plot_traces(results, out / "traces.png")
    print(f"[demo] recordings and traces.png in {out}")
    if "video" not in skip:
        from .render import render_frame, render_video

        render_frame(results[0], 0.0125, out / "valve.png")
        info = render_video(results[0], out / "valve.mp4")
        print(f"[demo] valve.png, valve.mp4 ({info})")
    status = 0
    if "bode" not in skip:
        status |= cli_main(["bode", "--out", str(out / "bode")])
    if "audit" not in skip:
        status |= cli_main(["audit", "--out", str(out / "audit")])
    if "diagnosis" not in skip:
        from .campaign import demo_campaign

        campaign_dir = out / "campaign"
        demo_campaign(campaign_dir)
        rec_dir = campaign_dir / "recordings" if (campaign_dir / "recordings").is_dir() else campaign_dir
        diag = out / "diagnosis"
        diag.mkdir(exist_ok=True)
        status |= cli_main(["diagnose", str(rec_dir), "--json", str(diag / "diagnosis.json"),
                            "--report", str(diag / "report.md")])
    print(f"[demo] done in {time.perf_counter() - t_start:.1f} s; outputs in {out}/")
    return status
