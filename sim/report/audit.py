"""`valve2d audit`'s outputs: audit.md (one table of claims, the figures, notes),
audit.json (the same rows, machine-readable) and the figures, drawn from the data
`audit.compute_audit` returns. Nothing here simulates."""
from __future__ import annotations

import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import describing_function as df
from ..audit import VERDICTS, Audit, AuditReport
from ..io import write_json, write_text
from ..parameters import PAPER
from .plots import pyplot, save
from .tables import md_cell

__all__ = ["CAPTIONS", "draw_figures", "markdown", "json_data", "write_report"]

#: every figure of the report, in the order shown, with its caption
CAPTIONS = {
    "k_lambda.png": "K_lambda against h0/r_d (Eq. 3, the paper's Fig. 3), with the three spools.",
    "valve_steps.png": ("Valve-experiment step responses of the three spools (simulation) against "
                        "the first-order lags with the first-principles tau_v and with Eq. 2's."),
    "rate_limiter_df.png": ("The rate limiter's describing function against lambda: exact continuous, "
                            "per-sample (the controller's hold included) at 25 % and 100 % stroke, "
                            "Eq. 12-13's first-order lag as printed and with the recomputed constant."),
    "rate_limiter_waveforms.png": "The continuous rate limiter's output in the three regimes (the paper's Fig. 10).",
    "step_loss.png": ("Teeth lost in simulation against the rate limit theta_v/T (full-stroke step; "
                      "full-stroke sine at the stepper's natural frequency), with Eq. 23's limits."),
    "bode.png": ("Frequency response of the default set at 25 % and 100 % stroke: simulated dwells, "
                 "Eq. 14 as printed and the corrected theory (continuous describing function, and per-sample with "
                 "the controller's PWM field), with the paper's bandwidths."),
}


def _ms(x: float) -> str:
    return f"{1e3 * x:.3f} ms"


def _k_lambda(d, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(d["eta"], d["k_lambda"], lw=1.6, label="Eq. 3")
    for v, txt in ((2 / 3, "2/3"), (math.pi / 4, "pi/4")):
        ax.axhline(v, color="grey", lw=0.8, ls="--")
        ax.text(0.02, v + 0.002, txt, fontsize=8)
    for n, h0, eta, k in d["spools"]:
        ax.plot(eta, k, "o", label=f"spool {n} (h0 = {h0 * 1e3:g} mm)")
    ax.set_xlabel("h0 / r_d")
    ax.set_ylabel("K_lambda")
    ax.set_title("Crescent coefficient K_lambda (paper Fig. 3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)


def _valve_steps(d, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for spool, t, x_rel, tau_fp, tau_eq2 in d["steps"]:
        line, = ax.plot(t * 1e3, x_rel, lw=1.6, label=f"spool {spool}: simulation")
        ax.plot(t * 1e3, 1 - np.exp(-t / tau_fp), "--", color=line.get_color(),
                lw=1, label=f"spool {spool}: first principles tau_v = {_ms(tau_fp)}")
        ax.plot(t * 1e3, 1 - np.exp(-t / tau_eq2), ":", color=line.get_color(), lw=1,
                label=f"spool {spool}: Eq. 2 tau_v = {_ms(tau_eq2)}")
    ax.set_xlabel("time after the step [ms]")
    ax.set_ylabel("x / x_final")
    ax.set_title("Valve experiment (imposed rotation): step responses")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5)
    fig.tight_layout()
    save(fig, path)


def _rate_limiter_df(d, path):
    plt = pyplot()
    lam, n = d["lambda"], d["exact"]
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    ax_g.plot(lam, np.abs(n), lw=1.8, label="exact describing function (continuous)")
    ax_p.plot(lam, np.degrees(np.angle(n)), lw=1.8)
    for (frac, (lam_d, nd)), style in zip(d["per_sample"].items(), ("s", "^")):
        ax_g.plot(lam_d, np.abs(nd), style, ms=3.5,
                  label=f"per-sample (T, theta_v of Table 5), {100 * frac:g} % stroke")
        ax_p.plot(lam_d, np.degrees(np.angle(nd)), style, ms=3.5)
    for c, style, label in d["first_order"]:
        first = 1 / (1 + 1j * c * lam)
        ax_g.plot(lam, np.abs(first), style, lw=1.2, label=label)
        ax_p.plot(lam, np.degrees(np.angle(first)), style, lw=1.2)
    onset, paper_gain = d["paper_point"]
    ax_g.plot([onset], [paper_gain], "k*", ms=11, label="paper: 0.701 at 1.614")
    exact = d["exact_at_paper_onset"]
    ax_g.plot([onset], [exact], "ko", ms=5, label=f"exact at 1.614: {exact:.3f}")
    for ax in (ax_g, ax_p):
        ax.axvline(d["triangle_onset"], color="grey", lw=0.8, ls="--")
        ax.axvline(1.0, color="grey", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    ax_g.axhline(d["gain_3db"], color="grey", lw=0.6)
    ax_g.set_ylabel("gain |N|")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("lambda = 2 pi f A T / theta_v")
    ax_g.set_title("Rate limiter describing function (dashed: triangle onset sqrt(1 + pi^2/4))", fontsize=10)
    ax_g.legend(fontsize=7)
    fig.tight_layout()
    save(fig, path)


def _rate_limiter_waveforms(d, path):
    plt = pyplot()
    theta = d["theta"]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True)
    for ax, (lam_c, y) in zip(axes, d["waves"]):
        ax.plot(theta, np.sin(theta), lw=1, label="input")
        ax.plot(theta, y, lw=1.6, label="rate-limited")
        ax.set_title(f"lambda = {lam_c:g}")
        ax.set_xlabel("w t [rad]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised angle")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save(fig, path)


def _step_loss(d, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for b, name in d["boundaries"]:
        for k, sc in enumerate(b.scenarios):
            ax.semilogx(b.rates, b.slips[:, k], "o-" if k == 0 else "s--", ms=3.5, lw=1,
                        label=f"{name}: {sc}")
    for v, txt, style in d["lines"]:
        ax.axvline(v, color="grey", ls=style, lw=1)
        ax.text(v, ax.get_ylim()[1] * 0.9, txt, rotation=90, fontsize=7, va="top")
    ax.set_xlabel("rate limit theta_v / T [rad/s]")
    ax.set_ylabel("teeth lost")
    ax.set_title("Simulated step loss against the rate limit")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="center left")
    fig.tight_layout()
    save(fig, path)


def _bode(d, path):
    plt = pyplot()
    fig, (ax_g, ax_p) = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    colours = {0.25: "C0", 1.0: "C3"}
    for a, s in d["sims"].items():
        c = colours[a]
        ax_g.semilogx(s.freqs, 20 * np.log10(np.abs(s.response)), "o", color=c, ms=4,
                      label=f"simulation, {100 * a:g} % stroke")
        ax_p.semilogx(s.freqs, np.degrees(np.unwrap(np.angle(s.response))), "o", color=c, ms=4)
        for version, style in (("corrected", "--"), ("corrected-discrete", "-"), ("printed", ":")):
            f_plot, h = d["theory"][(a, version)]
            ax_g.semilogx(f_plot, 20 * np.log10(np.abs(h)), style, color=c, lw=1.2,
                          label=f"theory {version}, {100 * a:g} %")
            ax_p.semilogx(f_plot, np.degrees(np.unwrap(np.angle(h))), style, color=c, lw=1.2)
        target = d["targets"][a]
        ax_g.plot([target], [-3.0], "*", color=c, ms=12, mec="k", label=f"paper: {target:.0f} Hz at {100 * a:g} %")
    ax_g.axhline(-3.0, color="grey", lw=0.8)
    ax_p.axhline(-90.0, color="grey", lw=0.8)
    ax_g.set_ylim(-30, 5)
    for ax in (ax_g, ax_p):
        ax.grid(alpha=0.3, which="both")
    ax_g.set_ylabel("gain x/(R tan(beta) u) [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_g.set_title("Digital valve, default set: simulation against Eq. 14 (printed) and the corrected theory")
    ax_g.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save(fig, path)


_DRAW = {"k_lambda.png": _k_lambda, "valve_steps.png": _valve_steps, "rate_limiter_df.png": _rate_limiter_df,
         "rate_limiter_waveforms.png": _rate_limiter_waveforms, "step_loss.png": _step_loss, "bode.png": _bode}


def draw_figures(audit: Audit, out: Path) -> dict:
    """Every figure into `out`; {file name: caption} in the report's order."""
    shown = {}
    for name, caption in CAPTIONS.items():
        if name in audit.figures:
            _DRAW[name](audit.figures[name], out / name)
            shown[name] = caption
    return shown


def _valve_text(audit: Audit) -> str:
    eff = ", ".join(f"{e.name} ({', '.join(f'{k} = {v:g}' for k, v in e.params.items())})" for e in audit.effects)
    if audit.params == PAPER:
        text = "default parameter set `paper`, and `paper-as-printed` where stated"
    else:
        text = ("the given valve in the role of the `paper` set, and its Table 4 twin (J_g = 1.5e-5 kg m^2, B_r "
                "scaled to keep xi_m) where `paper-as-printed` is stated")
    return text + (f"; effects switched on in every simulation: {eff}" if eff else "")


def markdown(audit: Audit, figs: dict, runtime: float) -> str:
    """audit.md: the claims table, the figures with captions, the notes."""
    claims = audit.claims
    counts = {v: sum(c.verdict == v for c in claims) for v in VERDICTS}
    lines = [
        "# Audit of the paper's numeric claims",
        "",
        "Ruan, Ukrainetz & Burton, the 2D digital servo valve. Every recomputed number below was computed "
        "when this report was written, from valve2d's own laws, linear theory, describing function and "
        f"simulation ({_valve_text(audit)}); the paper's "
        "values are quoted as printed.",
        "",
        "Verdicts: **holds** (agrees), **misprint** (cannot be right as printed; a one-symbol repair makes it "
        "consistent), **wrong** (disagrees with the paper's own equations or data), **unverifiable** "
        "(an experimental value the model of record does not reproduce and the paper's data do not decide).",
        "",
        "Summary: " + ", ".join(f"{counts[v]} {v}" for v in VERDICTS) + ".",
        "",
        "| # | claim | source | paper | recomputed | verdict | how computed |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(claims, 1):
        lines.append(f"| {i} | {md_cell(c.claim)} | {md_cell(c.source)} | {md_cell(c.paper)} "
                     f"| {md_cell(c.recomputed)} | **{c.verdict}** | {md_cell(c.how)} |")
    lines += ["", "## Figures", ""]
    for name, caption in figs.items():
        lines += [f"![{name}]({name})", "", f"*{caption}*", ""]
    lines += [
        "## Notes",
        "",
        "* The rate limiter's describing function is exact (closed-form first harmonic of the sine and ramp "
        "pieces, the catch-up phase solved numerically; a pure triangle of amplitude pi S/(2 w) from "
        f"lambda = sqrt(1 + pi^2/4) = {df.TRIANGLE_ONSET_LAMBDA:.4f} on, gain 4/(pi lambda), phase "
        "-acos(pi/(2 lambda))). The per-sample version is the controller's own rate limiter and hold.",
        "* Eq. 14's discrete-control form G(jw) - G(j(w + 2 pi/T)) is available (`theory.predicted_response("
        f"sampled=True)`); it moves the corrected 25 % bandwidth from "
        f"{audit.notes['corrected_25_hz']:.1f} Hz to "
        f"{audit.notes['corrected_25_sampled_hz']:.1f} Hz.",
        "* The simulation's bridge, stepper and controller follow docs/physics.md; agreement of its valve step with "
        "the first-principles tau_v checks the linearisation, not the real valve.",
        "",
        f"Computed in {runtime:.1f} s{' (fast mode: coarser simulated searches)' if audit.fast else ''}.",
        "",
    ]
    return "\n".join(lines)


def json_data(audit: Audit, runtime: float) -> dict:
    """audit.json: the rows with their numbers (SI; NaN and inf as null)."""
    data = {"runtime_s": runtime, "fast": audit.fast, "claims": [asdict(c) for c in audit.claims]}
    if audit.params != PAPER or audit.effects:
        data["params"] = audit.params.to_dict()
        data["effects"] = [e.to_dict() for e in audit.effects]
    return data


def write_report(audit: Audit, out: Path, t_start: float | None = None) -> AuditReport:
    """Figures, audit.md and audit.json into the folder `out`, each written atomically.
    `t_start` (perf_counter) dates the runtime quoted; default the audit's own."""
    figs = draw_figures(audit, out)
    runtime = audit.runtime_s if t_start is None else time.perf_counter() - t_start
    path = write_text(out / "audit.md", markdown(audit, figs, runtime))
    write_json(out / "audit.json", json_data(audit, runtime))
    return AuditReport(audit.claims, figs, runtime, path)
