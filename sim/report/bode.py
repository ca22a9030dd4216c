"""`valve2d bode`'s outputs: bode.csv, the Bode and bandwidth figures, the table.

Everything here draws or formats a `frequency.SweepResult`; nothing simulates.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..frequency import PAPER_BANDWIDTHS_HZ, SweepResult, bandwidth_table, theory_bandwidth, theory_response
from ..theory import rate_limit_ceiling_deg_hz
from .plots import pyplot, save
from .tables import write_table_csv

__all__ = ["write_csv", "plot_bode", "plot_bandwidth", "format_table", "paper_line", "write_outputs"]

_INTEGER_COLUMNS = ("slips", "periods")


def write_csv(result: SweepResult, path: str | Path) -> Path:
    """One row per dwell: frequency, amplitude, gain, phase, THD, slips, each part's gain
    and phase, the requested frequency and the periods fitted (`SweepResult.columns`)."""
    return write_table_csv(path, result.columns(), _INTEGER_COLUMNS)


def plot_bode(result: SweepResult, path: str | Path) -> Path:
    """Gain and phase against frequency, one curve per amplitude, theory dashed."""
    plt = pyplot()
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    f_fine = np.geomspace(result.frequency_hz.min(), result.frequency_hz.max(), 300)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, a in enumerate(result.amplitudes):
        c = colours[k % len(colours)]
        idx = result.indices(a)
        f = result.frequency_hz[idx]
        ax_g.semilogx(f, result.gain_db[idx], "o-", color=c, ms=3.5, lw=1.4,
                      label=f"simulation, {100 * a:g} % stroke")
        ax_p.semilogx(f, result.phase_deg[idx], "o-", color=c, ms=3.5, lw=1.4)
        for version, style in (("corrected", "--"), ("printed", ":")):
            h = theory_response(result, a, f_fine, version, result.experiment)
            if h is None:
                continue
            ax_g.semilogx(f_fine, 20 * np.log10(np.abs(h)), style, color=c, lw=1,
                          label=f"theory ({version}), {100 * a:g} %")
            ax_p.semilogx(f_fine, np.degrees(np.unwrap(np.angle(h))), style, color=c, lw=1)
    for ax in (ax_g, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_g.axhline(-3.0, color="grey", lw=0.8)
    ax_p.axhline(-90.0, color="grey", lw=0.8)
    ax_g.set_ylabel("gain x / (R tan(beta) u) [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_g.set_ylim(bottom=max(ax_g.get_ylim()[0], -40))
    what = "digital valve u -> x" if result.experiment == "digital" else "2D valve theta -> x (imposed rotation)"
    ax_g.set_title(f"Frequency response, {what} ({result.mode if result.experiment == 'digital' else 'Fig. 4 rig'})")
    ax_g.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save(fig, path, dpi=120)


def plot_bandwidth(result: SweepResult, path: str | Path) -> Path:
    """f_-3dB against amplitude: simulation, corrected and printed theory, the paper's points."""
    plt = pyplot()
    rows = bandwidth_table(result)
    fig, ax = plt.subplots(figsize=(7, 5))
    amps = np.array([r["amplitude_frac"] for r in rows])
    ax.plot(100 * amps, [r["sim_f3db_hz"] for r in rows], "o-", lw=1.6, label="simulation (-3 dB)")
    ax.plot(100 * amps, [r["sim_f90deg_hz"] for r in rows], "s-", lw=1, ms=4, alpha=0.7,
            label="simulation (-90 deg)")
    fine = np.geomspace(max(0.02, 0.5 * amps.min()), 1.0, 12)
    for version, style in (("corrected", "--"), ("printed", ":")):
        vals = [theory_bandwidth(result.params, a, version, result.experiment)[0] for a in fine]
        if np.all(np.isnan(vals)):
            continue
        ax.plot(100 * fine, vals, style, lw=1.2, label=f"theory ({version}), -3 dB")
    if result.experiment == "digital":
        pa, pf = zip(*PAPER_BANDWIDTHS_HZ)
        ax.plot(100 * np.array(pa), pf, "k*", ms=12, label="paper (reported)")
        ceiling = rate_limit_ceiling_deg_hz(result.params)
        stroke_deg = math.degrees(result.params.full_stroke)
        ax.plot(100 * fine, ceiling / (fine * stroke_deg), color="grey", lw=0.8,
                label=f"rate-limit ceiling f A = {ceiling:.0f} deg Hz")
    ax.set_xlabel("amplitude [% of full stroke]")
    ax.set_ylabel("bandwidth [Hz]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Bandwidth against amplitude")
    fig.tight_layout()
    return save(fig, path, dpi=120)


def format_table(rows: list[dict]) -> str:
    """The bandwidth table (`frequency.bandwidth_table`) in Markdown, frequencies in Hz."""
    def fmt(v):
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.1f}"

    lines = ["| amplitude [% stroke] | sim f_-3dB [Hz] | sim f_-90deg [Hz] | corrected theory f_-3dB [Hz] "
             "| printed theory f_-3dB [Hz] | slips |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {100 * r['amplitude_frac']:g} | {fmt(r['sim_f3db_hz'])} | {fmt(r['sim_f90deg_hz'])} "
                     f"| {fmt(r['corrected_f3db_hz'])} | {fmt(r['printed_f3db_hz'])} | {r['slips']} |")
    return "\n".join(lines)


def paper_line() -> str:
    """The paper's reported bandwidths, for the printed table."""
    return "paper (reported): " + ", ".join(f"{f:g} Hz at {100 * a:g} %" for a, f in PAPER_BANDWIDTHS_HZ)


def write_outputs(result: SweepResult, out: Path) -> list[Path]:
    """bode.csv, bode.png and bandwidth.png in the folder `out`."""
    return [write_csv(result, out / "bode.csv"), plot_bode(result, out / "bode.png"),
            plot_bandwidth(result, out / "bandwidth.png")]
