"""Python side of the C reference implementation (reference.c) of docs/physics.md.

`reference_simulate` has the oracle's interface (tests/oracle.py) plus what the rig
benchmark needs: terms outside the vocabulary (`oov`), model-form errors
(`model_form`), a preroll at the rest command before t = 0, and output times before
t = 0. It compiles reference.c with gcc on first use into build/ beside this file
(git-ignored), keyed by the source's hash, and calls it through ctypes. It imports
nothing of valve2d's laws or of the oracle: the two are independent implementations
of the same document and are checked against each other (tests/reference_oracle_test.py).

The sensor effects that are pure maps of the sensed signal (sensor_gain, sensor_delay)
and the out-of-vocabulary sensor maps (a play-operator hysteresis, a cubic
nonlinearity) are applied here; sensor_lowpass and the anti-alias filter are states
of the C integration.
"""
from __future__ import annotations

import ctypes
import hashlib
import math
import os
import re
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from signals import from_command

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "reference.c"
BUILD = HERE / "build"

# effects of docs/physics.md section 6 and their defaults (None: required;
# "nominal": the nominal parameter of that name)
EFFECTS: dict[str, dict[str, float | str | None]] = {
    "rotary_friction": {"T_f": None},
    "load_torque": {"T_L": None},
    "detent_torque": {"T_d": None},
    "coil_lag": {"tau_e": None},
    "coupling_compliance": {"k_t": None},
    "clearance_leakage": {"G_l": None},
    "supply_pressure": {"p_s": "nominal"},
    "oil_compressibility": {"bulk_modulus": "nominal"},
    "spool_friction": {"F_c": None},
    "sensor_delay": {"tau_x": 0.0, "tau_theta": 0.0},
    "sensor_gain": {"k_x": 1.0, "k_theta": 1.0},
    "flow_force": {"phi_j": 1.2043, "k_f": 1.0},
    "laminar_transition": {"Re_c": 12.0},
    "clearance_geometry": {"l_land": None},
    "voltage_drive": {"R_ph": None, "L_ph": None, "K_b": 0.09, "K_e": None},
    "breakaway_friction": {"T_s": None, "T_f": None, "w_s": 0.1},
    "coupling_backlash": {"b_l": None},
    "sensor_lowpass": {"f_x": 0.0, "f_theta": 0.0},
    "cavitation": {"p_v": -1e5},
}
# out-of-vocabulary terms: name -> {param: default} (reference.c's oov_* fields; the
# sensor maps are applied here)
OOV = {
    "torque_harmonic": {"T_2": None},                       # rotor: T_2 sin(2 Z (theta_m - theta_r))
    "quadratic_drag": {"c": None},                          # spool rotation: -c theta'|theta'|
    "body_vibration": {"F": None, "f": None, "phase": 0.0},  # slide: F sin(2 pi f t + phase)
    "supply_droop": {"R_sup": None},                        # supply line: p_s,eff = p_s - R_sup Q_A
    "coupling_thrust": {"kappa": None},                     # coupling: axial force kappa T_spring on the slide
    "supply_ripple": {"eps": None, "f": None, "phase": 0.0},  # p_s (1 + eps sin(2 pi f t + phase))
    "driver_saturation": {"w_sat": None},                   # rotor: T_e / (1 + |theta_r'|/w_sat)
    "spool_binding": {"F": None},                           # slide: -F (x/x_full)^2 tanh(x'/1e-4)
    "coupling_friction": {"T_cf": None},                    # coupling: T_cf tanh((theta_r' - theta')/0.01)
    "soft_centre": {"phi": None, "ratio": 0.2},             # coupling: stiffness ratio*k_t for |twist| < phi
    "sensor_hysteresis": {"signal": None, "width": None},   # play operator of total width on a sensor
    "sensor_cubic": {"signal": None, "c3": None},           # y (1 + c3 (y/full scale)^2) on a sensor
}
MODEL_FORM = {"f_aa": 0.0, "pwm_delay": 0.0, "pwm_quantum": 0.0, "B_s": 0.0, "b_x": 0.0}
NCOL = 8
_lib = None


def _fields() -> list[str]:
    text = SOURCE.read_text()
    block = text.split("/* BEGIN FIELDS */", 1)[1].split("/* END FIELDS */", 1)[0]
    return re.findall(r"^\s*double\s+(\w+)\s*;", block, flags=re.M)


FIELDS = _fields()


class RefParams(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in FIELDS]


def library():
    """The compiled reference (built on first use; rebuilt when reference.c changes)."""
    global _lib
    if _lib is not None:
        return _lib
    digest = hashlib.sha1(SOURCE.read_bytes()).hexdigest()[:12]
    so = BUILD / f"libreference-{digest}.so"
    if not so.exists():
        BUILD.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=BUILD, suffix=".so", delete=False) as tmp:
            tmp_path = tmp.name
        cmd = [os.environ.get("CC", "gcc"), "-O2", "-std=c99", "-shared", "-fPIC", "-o", tmp_path, str(SOURCE), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            os.unlink(tmp_path)
            raise RuntimeError(f"compiling {SOURCE} failed:\n{proc.stderr}")
        os.replace(tmp_path, so)
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.ref_simulate.argtypes = [ctypes.POINTER(RefParams), ctypes.c_int, dp, ctypes.c_int, ctypes.c_double,
                                 dp, ctypes.c_int, dp, ctypes.c_int, ctypes.c_double, dp, ctypes.c_int, dp, dp,
                                 ctypes.c_char_p, ctypes.c_int]
    lib.ref_simulate.restype = ctypes.c_int
    _lib = lib
    return lib


def effect_table(effects, params) -> dict[str, dict[str, float]]:
    """{name: {param: value}} with the defaults filled in, from a dict, Effect objects or
    sidecar dicts."""
    if isinstance(effects, dict):
        items = list(effects.items())
    else:
        items = [(e["effect"], e.get("params", {})) if isinstance(e, dict) else (e.name, e.params) for e in effects]
    out = {}
    for name, values in items:
        spec = EFFECTS.get(name)
        if spec is None:
            raise ValueError(f"reference: unknown effect {name!r}")
        extra = set(values) - set(spec)
        if extra:
            raise ValueError(f"reference: effect {name}: unknown parameters {sorted(extra)}")
        full = {}
        for key, default in spec.items():
            if key in values:
                full[key] = float(values[key])
            elif default is None:
                raise ValueError(f"reference: effect {name} needs {key}")
            else:
                full[key] = float(getattr(params, key)) if default == "nominal" else float(default)
        out[name] = full
    if "coil_lag" in out and "voltage_drive" in out:
        raise ValueError("reference: coil_lag and voltage_drive both set the phase currents")
    return out


def _oov_table(oov) -> dict[str, dict]:
    out = {}
    for name, values in dict(oov or {}).items():
        spec = OOV.get(name)
        if spec is None:
            raise ValueError(f"reference: unknown out-of-vocabulary term {name!r}")
        full = {}
        for key, default in spec.items():
            if key in values:
                full[key] = values[key]
            elif default is None:
                raise ValueError(f"reference: {name} needs {key}")
            else:
                full[key] = default
        out[name] = full
    return out


PARAMETER_NAMES = ("R", "r_d", "L_V", "p_s", "beta", "h0", "delta", "N_0", "dtheta", "T_m", "Z", "J_g", "T",
                   "theta_v", "C_d", "rho", "mu", "bulk_modulus", "m_s", "J_s", "k_t", "c_t", "k_a", "b_x",
                   "B_r", "B_s")


def build_params(params, effects=(), oov=None, model_form=None, rtol=1e-9, preroll=0.0, mode="pwm"):
    """The ctypes parameter block and the Python-side sensor settings."""
    eff = effect_table(effects, params)
    terms = _oov_table(oov)
    form = {**MODEL_FORM, **(model_form or {})}
    unknown = set(form) - set(MODEL_FORM)
    if unknown:
        raise ValueError(f"reference: unknown model-form items {sorted(unknown)}")
    values = {name: float(getattr(params, name)) for name in PARAMETER_NAMES}
    g = lambda name, key, default=0.0: eff[name][key] if name in eff else default  # noqa: E731
    values.update(
        p_s=g("supply_pressure", "p_s", params.p_s), k_t=g("coupling_compliance", "k_t", params.k_t),
        bulk_modulus=g("oil_compressibility", "bulk_modulus", params.bulk_modulus),
        compressible=1.0 if "oil_compressibility" in eff else 0.0,
        T_f=g("rotary_friction", "T_f"), T_L=g("load_torque", "T_L"), T_d=g("detent_torque", "T_d"),
        tau_e=g("coil_lag", "tau_e"), G_l=g("clearance_leakage", "G_l"), F_c=g("spool_friction", "F_c"),
        flow_force=1.0 if "flow_force" in eff else 0.0, phi_j=g("flow_force", "phi_j", 1.2043),
        k_f=g("flow_force", "k_f", 1.0), Re_c=g("laminar_transition", "Re_c"),
        l_land=g("clearance_geometry", "l_land"),
        voltage_drive=1.0 if "voltage_drive" in eff else 0.0, R_ph=g("voltage_drive", "R_ph", 1.0),
        L_ph=g("voltage_drive", "L_ph", 1.0), K_b=g("voltage_drive", "K_b", 0.09), K_e=g("voltage_drive", "K_e"),
        breakaway=1.0 if "breakaway_friction" in eff else 0.0, T_s=g("breakaway_friction", "T_s"),
        T_fb=g("breakaway_friction", "T_f"), w_s=g("breakaway_friction", "w_s", 0.1),
        b_l=g("coupling_backlash", "b_l"), f_x=g("sensor_lowpass", "f_x"), f_theta=g("sensor_lowpass", "f_theta"),
        cavitation=1.0 if "cavitation" in eff else 0.0, p_v=g("cavitation", "p_v", -1e5),
        oov_T2=terms.get("torque_harmonic", {}).get("T_2", 0.0),
        oov_drag=terms.get("quadratic_drag", {}).get("c", 0.0),
        oov_F_vib=terms.get("body_vibration", {}).get("F", 0.0),
        oov_f_vib=terms.get("body_vibration", {}).get("f", 0.0),
        oov_ph_vib=terms.get("body_vibration", {}).get("phase", 0.0),
        oov_R_sup=terms.get("supply_droop", {}).get("R_sup", 0.0),
        oov_thrust=terms.get("coupling_thrust", {}).get("kappa", 0.0),
        oov_ripple=terms.get("supply_ripple", {}).get("eps", 0.0),
        oov_w_sat=terms.get("driver_saturation", {}).get("w_sat", 0.0),
        oov_F_bind=terms.get("spool_binding", {}).get("F", 0.0),
        oov_T_cf=terms.get("coupling_friction", {}).get("T_cf", 0.0),
        oov_phi_soft=terms.get("soft_centre", {}).get("phi", 0.0),
        oov_soft_ratio=terms.get("soft_centre", {}).get("ratio", 0.2),
        oov_f_rip=terms.get("supply_ripple", {}).get("f", 0.0),
        oov_ph_rip=terms.get("supply_ripple", {}).get("phase", 0.0),
        mf_f_aa=form["f_aa"], mf_pwm_delay=form["pwm_delay"], mf_pwm_quantum=form["pwm_quantum"],
        mf_B_s=form["B_s"], mf_b_x=form["b_x"],
        rtol=rtol, atol_frac=1e-2, preroll=float(preroll), smooth=1.0 if mode == "smooth" else 0.0, h_max=0.0,
    )
    if "breakaway_friction" in eff and values["T_fb"] > values["T_s"]:
        raise ValueError("reference: breakaway_friction needs T_f <= T_s")
    if "cavitation" in eff and not values["p_v"] < 0.5 * values["p_s"]:
        raise ValueError("reference: cavitation needs p_v < p_s/2")
    block = RefParams(**{k: values[k] for k in FIELDS})
    sensors = {"k_theta": g("sensor_gain", "k_theta", 1.0), "k_x": g("sensor_gain", "k_x", 1.0),
               "tau_theta": g("sensor_delay", "tau_theta"), "tau_x": g("sensor_delay", "tau_x"),
               "maps": [(name, terms[name]) for name in ("sensor_hysteresis", "sensor_cubic") if name in terms]}
    return block, sensors


@dataclass
class ReferenceResult:
    t: np.ndarray
    theta: np.ndarray            # measured (sensor effects, out-of-vocabulary sensor maps)
    x: np.ndarray
    theta_true: np.ndarray
    x_true: np.ndarray
    rotor_angle: np.ndarray
    chamber_pressure: np.ndarray
    field_angle: np.ndarray
    cavity_volume: np.ndarray
    stats: dict = field(default_factory=dict)


def play_operator(y, width: float, start: float | None = None) -> np.ndarray:
    """The backlash (play) operator of total width on a sampled signal: the output moves
    only when the input pushes it from one side of the band."""
    y = np.asarray(y, float)
    half = 0.5 * width
    out = np.empty_like(y)
    z = y[0] if start is None else start
    for i, v in enumerate(y):
        z = min(max(z, v - half), v + half)
        out[i] = z
    return out


def reference_simulate(params, command, duration: float, t_eval, experiment: str = "digital", effects=(),
                       mode: str = "pwm", rtol: float = 1e-9, rest_command: float = 0.0, oov=None,
                       model_form=None, preroll: float = 0.0, full_scale: dict | None = None) -> ReferenceResult:
    """Simulate the valve with the C reference and return it at t_eval (which may start
    before 0, down to -preroll).

    command: u(t) for `digital` (any callable: only its values at the controller's
    samples k*T are used), the imposed spool angle for `valve` (a Signal, or valve2d's
    Sine/Step/Chirp). full_scale: {"theta": ..., "x": ...} for the cubic sensor map.
    """
    digital = experiment == "digital"
    if experiment not in ("digital", "valve"):
        raise ValueError(f"unknown experiment {experiment}")
    block, sensors = build_params(params, effects, oov, model_form, rtol, preroll, mode)
    t_eval = np.asarray(t_eval, dtype=float)
    lo = -float(preroll)
    wanted = np.unique(np.clip(np.concatenate([t_eval, t_eval - sensors["tau_theta"], t_eval - sensors["tau_x"]]),
                               lo, None))
    dp = ctypes.POINTER(ctypes.c_double)
    if digital:
        nk = int(math.floor(duration / params.T + 1e-9)) + 1
        u_k = np.ascontiguousarray(np.asarray(command(np.arange(nk) * params.T), dtype=float))
        comp = np.zeros((0, 6))
        breaks = np.zeros(0)
    else:
        signal = from_command(command)
        u_k, nk = np.zeros(1), 0
        comp = np.ascontiguousarray(signal.components())
        breaks = np.array([b for b in signal.breakpoints() if b < duration], dtype=float)
    comp = np.ascontiguousarray(comp, dtype=float)
    breaks = np.ascontiguousarray(breaks, dtype=float)
    out = np.zeros((len(wanted), NCOL))
    stats = np.zeros(6)
    msg = ctypes.create_string_buffer(256)
    rc = library().ref_simulate(ctypes.byref(block), int(digital), u_k.ctypes.data_as(dp), nk, float(rest_command),
                                comp.ctypes.data_as(dp), len(comp), breaks.ctypes.data_as(dp), len(breaks),
                                float(duration), wanted.ctypes.data_as(dp), len(wanted), out.ctypes.data_as(dp),
                                stats.ctypes.data_as(dp), msg, len(msg))
    if rc:
        raise RuntimeError(f"reference: {msg.value.decode()}")

    def at(times, column):
        return np.interp(np.clip(times, lo, None), wanted, out[:, column])

    theta = sensors["k_theta"] * at(t_eval - sensors["tau_theta"], 4)
    x = sensors["k_x"] * at(t_eval - sensors["tau_x"], 5)
    measured = {"theta": theta, "x": x}
    for name, term in sensors["maps"]:
        sig = term["signal"]
        if name == "sensor_hysteresis":
            measured[sig] = play_operator(measured[sig], term["width"])
        else:
            scale = (full_scale or {})[sig]
            measured[sig] = measured[sig] * (1.0 + term["c3"] * (measured[sig] / scale) ** 2)
    return ReferenceResult(
        t=t_eval, theta=measured["theta"], x=measured["x"], theta_true=at(t_eval, 0), x_true=at(t_eval, 1),
        rotor_angle=at(t_eval, 2), chamber_pressure=at(t_eval, 3), field_angle=at(t_eval, 6),
        cavity_volume=at(t_eval, 7),
        stats={"rhs_calls": int(stats[0]), "steps": int(stats[1]), "rejected": int(stats[2]),
               "jacobians": int(stats[3]), "max_slip_fraction": float(stats[4]), "states": int(stats[5])},
    )
