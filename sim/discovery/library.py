"""The candidate library per port (docs/physics.md 12.4), scaled by the valve and
by the trajectories the recordings drive it through.

Every candidate is a Term with a small probe coefficient: the coefficient that
makes its basis, at its typical size along the base model's trajectories,
PROBE_SHARE of the port's own scale (the stepper's holding torque T_m for the
torques, the hydraulic end force A_L p_s/2 for the slide, the flow K_q h0 that
moves the null by h0 for the chamber, the full scale for a sensor). Inner
parameters come on a small grid relative to the variable's size (a tanh
scale, a dead-zone or play width, a corner frequency); the refit refines
them. Shapes that are a vocabulary effect exactly (docs/physics.md 6) are left
out: the vocabulary stage has judged those.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..effects import VOCABULARY
from ..laws import null_flow_gain
from .terms import Term

PROBE_SHARE = 1e-3
HARMONICS = (1, 2, 3, 4)                 # multiples of the electrical angle Z theta_r
LOAD_HARMONICS = (2, 3)                  # of the load angle Z (theta_m - theta_r): the torque-angle curve's shape
TANH_SCALES = (0.03, 0.3)                # of the variable's 90th percentile |u|
WIDTHS = (0.15, 0.4, 0.7)                # dead zone / saturation half-widths, of the 90th percentile
PLAY_WIDTHS = (0.002, 0.005, 0.012, 0.03)   # sensor play half-widths, of the signal's full scale
LOWPASS_CORNERS = (0.2, 0.5, 1.5)        # of the comparison band's cutoff


@dataclass(frozen=True)
class Candidate:
    """A library entry: the term at its probe coefficient, its group (a harmonic's sine
    and cosine form one), and the typical size of its basis."""

    term: Term
    group: str
    typical_basis: float
    inner_scale: float = 0.0     # the variable's size its inner parameter was scaled by

    @property
    def probe(self) -> float:
        return self.term.coefficient


def port_scales(p) -> dict[str, float]:
    """Each port's own scale (SI)."""
    return {"rotor_torque": p.T_m, "spool_torque": p.T_m, "coupling_torque": p.T_m,
            "slide_force": 0.5 * p.end_area * p.p_s, "chamber_flow": null_flow_gain(p) * p.h0,
            "sensor_theta": p.full_stroke, "sensor_x": p.screw_lead * p.full_stroke}


def trajectory_variables(result, params) -> dict[str, np.ndarray]:
    """The valve variables of docs/physics.md 12.1 along one simulated run
    (velocities by central differences; for sensors, the measured signals)."""
    t = result.t
    theta, x, rotor = result.theta_true, result.x_true, result.rotor_angle
    grad = (lambda y: np.gradient(y, t)) if len(t) > 2 else (lambda y: np.zeros_like(y))
    lead = params.screw_lead
    e = lead * theta - x
    cb = math.cos(params.beta)
    valve = result.run.experiment == "valve"
    out = {
        "theta": theta, "theta_dot": np.zeros_like(t) if valve else grad(theta),
        "rotor": rotor, "rotor_dot": grad(rotor), "twist": rotor - theta,
        "x": x, "x_dot": grad(x), "error": e,
        "opening_a": np.clip(params.h0 + e * cb, 0, 2 * params.r_d),
        "opening_b": np.clip(params.h0 - e * cb, 0, 2 * params.r_d),
        "pressure": result.chamber_pressure, "field_angle": result.field_angle,
        "electrical_angle": params.Z * rotor, "load_angle": params.Z * (result.field_angle - rotor),
        "time": t, "measured_theta": result.theta, "measured_x": result.x,
    }
    out["twist_dot"] = grad(out["twist"])
    return out


def p90(values: list[np.ndarray]) -> float:
    """90th percentile of |u| over the samples of several runs."""
    v = np.concatenate([np.abs(a) for a in values]) if values else np.zeros(1)
    return float(np.percentile(v, 90)) if v.size else 0.0


def _rms(values: list[np.ndarray]) -> float:
    v = np.concatenate(values) if values else np.zeros(1)
    return float(np.sqrt(np.mean(v**2))) if v.size else 0.0


# (port, kind, variable) of the library; inner grids below. Reach: mechanical ports
# act only where the spool rotation is free (digital experiments).
_STATIC = [
    ("spool_torque", "linear", "x"), ("spool_torque", "linear", "error"), ("spool_torque", "cube", "theta"),
    ("spool_torque", "signed_square", "theta_dot"), ("spool_torque", "linear", "theta"),
    ("rotor_torque", "cube", "load_angle"),
    ("coupling_torque", "cube", "twist"),
    ("slide_force", "linear", "x"), ("slide_force", "cube", "x"), ("slide_force", "linear", "x_dot"),
    ("slide_force", "signed_square", "x_dot"), ("slide_force", "linear", "theta"),
    ("chamber_flow", "abs", "error"), ("chamber_flow", "signed_square", "error"), ("chamber_flow", "cube", "error"),
    ("chamber_flow", "linear", "x_dot"), ("chamber_flow", "square", "pressure"),
    ("chamber_flow", "square", "opening_a"), ("chamber_flow", "square", "opening_b"),
    ("slide_force", "linear", "twist"),
    ("sensor_theta", "square", "measured"), ("sensor_theta", "cube", "measured"),
    ("sensor_x", "square", "measured"), ("sensor_x", "cube", "measured"),
]
_TANH = [("spool_torque", "theta_dot"), ("slide_force", "x_dot")]
_WIDTH = [("coupling_torque", "deadzone", "twist"), ("coupling_torque", "saturation", "twist")]


def _vocabulary_equivalent(port, kind, variable, p1) -> str | None:
    """The vocabulary effect a shape is, exactly (then it is left to the vocabulary)."""
    if port == "spool_torque" and kind == "tanh" and variable == "theta_dot" and abs(math.log(p1 / 0.01)) < 0.7:
        return "rotary_friction"
    if port == "slide_force" and kind == "tanh" and variable == "x_dot" and abs(math.log(p1 / 1e-4)) < 0.7:
        return "spool_friction"
    if port.startswith("sensor_") and kind == "lowpass" and "sensor_lowpass" in VOCABULARY:
        return "sensor_lowpass"
    if port.startswith("sensor_") and kind == "linear":
        return "sensor_gain"
    return None


def build_library(params, variables: dict[str, list[np.ndarray]], cutoff_hz: float,
                  ports: list[str] | None = None) -> list[Candidate]:
    """The candidates for the ports `ports` (default: all), scaled by `variables`
    (per variable name, its samples along the fit recordings' base trajectories;
    mechanical ports: digital recordings only)."""
    scales = port_scales(params)
    fs = {"theta": params.full_stroke, "x": params.screw_lead * params.full_stroke}
    out: list[Candidate] = []

    def add(port, kind, var, p1=0.0, p2=0.0, group=None, inner_scale=0.0):
        if ports is not None and port not in ports:
            return
        if _vocabulary_equivalent(port, kind, var, p1):
            return
        key = f"measured_{port[7:]}" if var == "measured" else var
        samples = variables.get(key, [])
        probe_term = Term(port, kind, var, 1.0, p1, p2)
        if kind in ("lowpass", "play"):
            typical = (0.05 if kind == "play" else 0.2) * fs[port[7:]]
        else:
            typical = _rms([probe_term.spec.basis(s, p1, p2) for s in samples])
        if not (typical > 0 and math.isfinite(typical)):
            return
        c = PROBE_SHARE * scales[port] / typical
        out.append(Candidate(probe_term.with_values(coefficient=c), group or f"{port}:{kind}:{var}:{p1:.3g}",
                             typical, inner_scale))

    for port, kind, var in _STATIC:
        add(port, kind, var)
    for port, var in _TANH:
        u90 = p90(variables.get(var, []))
        for k in TANH_SCALES:
            if u90 > 0:
                add(port, "tanh", var, k * u90, inner_scale=u90)
    for port, kind, var in _WIDTH:
        u90 = p90(variables.get(var, []))
        for k in WIDTHS:
            if u90 > 0:
                add(port, kind, var, k * u90, inner_scale=u90)
    for var, multiples in (("electrical_angle", HARMONICS), ("load_angle", LOAD_HARMONICS)):
        for k in multiples:   # sin and cos of k u: one group (amplitude and phase)
            for phase in (0.0, 0.5 * math.pi):
                add("rotor_torque", "sine", var, float(k), phase, group=f"rotor_torque:harmonic:{var}:{k}")
    for sig in ("theta", "x"):
        for k in PLAY_WIDTHS:
            add(f"sensor_{sig}", "play", "measured", k * fs[sig], inner_scale=fs[sig])
        for k in LOWPASS_CORNERS:
            add(f"sensor_{sig}", "lowpass", "measured", k * cutoff_hz, inner_scale=cutoff_hz)
    return out


def periodic_candidates(params, frequencies_hz: list[float], ports: list[str]) -> list[Candidate]:
    """Ripple at fixed frequencies found in the residual (lines.py): sin and cos of
    2 pi f t at each port that can carry it, a sensor's picked-up line among them
    (one group per port and frequency)."""
    scales = port_scales(params)
    out = []
    for f in frequencies_hz:
        for port in ports:
            for phase in (0.0, 0.5 * math.pi):
                term = Term(port, "sine", "time", PROBE_SHARE * scales[port], 2 * math.pi * f, phase)
                out.append(Candidate(term, f"{port}:periodic:{f:.6g}", 1.0 / math.sqrt(2)))
    return out
