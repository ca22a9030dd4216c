"""`valve2d steploss`'s outputs: steploss.csv, steploss.png and the summary table.

Everything here draws or formats a `step_loss.StepLossMap`; nothing simulates.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..step_loss import (
    StepLossMap,
    eq13_constant,
    eq21_critical_amplitude,
    eq22_critical_amplitude,
    eq23_rate_bound,
    slew_limit,
    summary,
)
from .plots import pyplot, save
from .tables import write_table_csv

__all__ = ["format_summary", "write_csv", "plot_map", "write_outputs"]


def format_summary(result: StepLossMap) -> str:
    """The Eq. 23 bounds [rad/s] and, per rate factor, the dwells that slipped and the
    smallest slipping amplitude against Eq. 22's, as Markdown."""
    p = result.params

    def frac(v):
        return "none" if not math.isfinite(v) else f"{100 * v:.0f} %"

    lines = [
        f"Eq. 23 rate bound: corrected (c = {eq13_constant('corrected'):.3f}) "
        f"{eq23_rate_bound(p, 'corrected'):.1f} rad/s, printed (c = 3.88) {eq23_rate_bound(p, 'printed'):.1f} rad/s; "
        f"rotor slew limit T_m/(B_r+B_s) = {slew_limit(p):.1f} rad/s",
        "| rate factor | theta_v/T [rad/s] | slipped dwells (every cycle) | smallest slipping amplitude "
        "(every cycle) | Eq. 22 corrected A_crit | Eq. 22 printed A_crit |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary(result):
        lines.append(f"| {r['rate_factor']:g} | {r['rate_limit_rad_s']:.1f} "
                     f"| {r['slipped_dwells']}/{r['dwells']} ({r['steady_slipped_dwells']}) "
                     f"| {frac(r['smallest_slipping_frac'])} ({frac(r['smallest_steady_slipping_frac'])}) "
                     f"| {frac(r['eq22_corrected_frac'])} | {frac(r['eq22_printed_frac'])} |")
    return "\n".join(lines)


def write_csv(result: StepLossMap, path: str | Path) -> Path:
    """One row per dwell (`StepLossMap.columns`), with the Eq. 22 critical amplitudes."""
    return write_table_csv(path, result.columns(), ("slips", "steady_slips", "slipped"))


def plot_map(result: StepLossMap, path: str | Path) -> Path:
    """One panel per rate factor (amplitude against frequency, slip / no slip, the
    Eq. 21-22 boundaries) and a summary panel against the rate limit (Eq. 22-23)."""
    plt = pyplot()
    p = result.params
    factors = result.rate_factors
    n = len(factors) + 1
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.0 * ncol, 4.2 * nrow), squeeze=False)
    axes = axes.ravel()
    stroke = p.full_stroke
    f_all = np.unique(result.frequency_hz)
    f_fine = np.geomspace(f_all.min(), f_all.max(), 200)
    for ax, k in zip(axes, factors):
        sel = result.rate_factor == k
        rate = float(result.rate_limit[sel][0])
        ok = sel & ~result.slipped
        steady = sel & (result.steady_slips > 0)
        start_only = sel & result.slipped & ~(result.steady_slips > 0)
        ax.semilogx(result.frequency_hz[ok], 100 * result.amplitude_frac[ok], "o", color="tab:green",
                    ms=5, label="no slip")
        ax.semilogx(result.frequency_hz[start_only], 100 * result.amplitude_frac[start_only], "^",
                    color="tab:orange", ms=6, label="slip at start-up only")
        ax.semilogx(result.frequency_hz[steady], 100 * result.amplitude_frac[steady], "x", color="tab:red",
                    ms=7, mew=2, label="slip every cycle")
        for version, style in (("corrected", "-"), ("printed", ":")):
            a_crit = eq22_critical_amplitude(p, rate, version)
            if math.isfinite(a_crit) and a_crit <= stroke:
                ax.axhline(100 * a_crit / stroke, color="k", ls=style, lw=1,
                           label=f"Eq. 22 ({version})")
        curve = eq21_critical_amplitude(p, rate, f_fine, "corrected") / stroke
        shown = np.where(curve <= 1.05, 100 * curve, np.nan)
        if np.isfinite(shown).any():
            ax.semilogx(f_fine, shown, "--", color="tab:blue", lw=1, label="Eq. 21 (corrected)")
        ax.set_ylim(0, 105)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("amplitude [% of full stroke]")
        ax.set_title(f"rate limit x{k:g} = {rate:.0f} rad/s", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    ax = axes[len(factors)]
    rates = np.array([float(result.rate_limit[result.rate_factor == k][0]) for k in factors])
    for k, rate in zip(factors, rates):
        sel = result.rate_factor == k
        for a in np.unique(result.amplitude_frac[sel]):
            at = sel & (result.amplitude_frac == a)
            if (result.steady_slips[at] > 0).any():
                style = dict(marker="x", color="tab:red", ms=7, mew=2)
            elif result.slipped[at].any():
                style = dict(marker="^", color="tab:orange", ms=6)
            else:
                style = dict(marker="o", color="tab:green", ms=5)
            ax.semilogx([rate], [100 * a], ls="none", **style)
    r_fine = np.geomspace(0.5 * rates.min(), 2.0 * max(rates.max(), eq23_rate_bound(p, "printed")), 300)
    for version, style in (("corrected", "-"), ("printed", ":")):
        bound = eq23_rate_bound(p, version)
        ax.axvline(bound, color="k", ls=style, lw=1, label=f"Eq. 23 ({version}) {bound:.0f} rad/s")
        a_crit = np.array([eq22_critical_amplitude(p, r, version) for r in r_fine]) / stroke
        ax.semilogx(r_fine, np.where(a_crit <= 1.05, 100 * a_crit, np.nan), style, color="tab:blue", lw=1)
    ax.axvline(slew_limit(p), color="tab:orange", lw=1, label=f"slew limit T_m/B {slew_limit(p):.0f} rad/s")
    ax.set_ylim(0, 105)
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("rate limit theta_v / T [rad/s]")
    ax.set_ylabel("amplitude [% of full stroke]")
    ax.set_title("at any frequency: slip every cycle (x), at start-up (^), none (o);\n"
                 "blue: Eq. 22 critical amplitude", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    for extra in axes[n:]:
        extra.set_visible(False)
    fig.suptitle(f"Step-loss map ({result.mode}); markers: simulation", fontsize=11)
    fig.tight_layout()
    return save(fig, path, dpi=110)


def write_outputs(result: StepLossMap, out: Path) -> list[Path]:
    """steploss.csv and steploss.png in the folder `out`."""
    return [write_csv(result, out / "steploss.csv"), plot_map(result, out / "steploss.png")]
