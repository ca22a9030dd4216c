"""The demo's traces.png: command, PWM field, rate-limited command, spool angle and
displacement of simulated runs."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .plots import pyplot, save

__all__ = ["plot_traces"]


def plot_traces(results, path) -> Path:
    """One column per `SimulationResult`: angles [deg] above, x and R tan(beta) theta [um] below."""
    plt = pyplot()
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
    return save(fig, path)
