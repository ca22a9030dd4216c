"""The compiled MuJoCo model of the valve, with one parameter object applied.

`build_model` compiles models/valve2d/scene.xml (or valve.xml) and writes the
values of a `ValveParameters` and its effects into the compiled model's fields
(inertias, joint damping and stiffness, the coupling tendon, the plugin's
numerics). The XML text is never edited.
"""
from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from .effects import Effect
from .errors import Valve2dError
from .native import library
from .parameters import ValveParameters

EXPERIMENTS = ("digital", "valve")
DEFAULT_TIMESTEP_S = 25e-6   # certified by benchmarks/convergence.py (README table)


def model_path(name: str = "scene.xml") -> str:
    return str(resources.files("valve2d.models") / "valve2d" / name)


@functools.cache
def _base_model(name: str) -> mujoco.MjModel:
    library()  # registers the valve2d.valve plugin
    return mujoco.MjModel.from_xml_path(model_path(name))


_scratch = threading.local()


def scratch_data(m: mujoco.MjModel, count: int = 1) -> list[mujoco.MjData]:
    """`count` reusable MjData of this thread for models of m's size signature (every
    parameter set of the valve shares it): allocating an MjData costs more than a
    short run."""
    key = (m.nq, m.nv, m.nu, m.na, m.nuserdata, m.npluginstate, m.ngeom)
    pool = getattr(_scratch, "pool", None)
    if pool is None:
        pool = _scratch.pool = {}
    datas = pool.setdefault(key, [])
    while len(datas) < count:
        datas.append(mujoco.MjData(m))
    return datas[:count]


@dataclass(frozen=True)
class PhysicsSetup:
    """What the model needs beyond the nominal parameters: the effective values
    after the effects that change a nominal parameter, and the plugin extras."""

    params: ValveParameters          # effective (supply_pressure, coupling_compliance applied)
    numerics: dict[str, float]       # plugin numerics by docs/physics.md name
    sensor: dict[str, float]         # tau_x, tau_theta, k_x, k_theta


def physics_setup(params: ValveParameters, effects: tuple[Effect, ...] = (),
                  experiment: str = "digital") -> PhysicsSetup:
    if experiment not in EXPERIMENTS:
        raise Valve2dError(f"unknown experiment '{experiment}' (known: {', '.join(EXPERIMENTS)})")
    eff = {e.name: e.params for e in effects}
    overrides = {}
    if "supply_pressure" in eff:
        overrides["p_s"] = eff["supply_pressure"]["p_s"]
    if "coupling_compliance" in eff:
        overrides["k_t"] = eff["coupling_compliance"]["k_t"]
    if "oil_compressibility" in eff:
        overrides["bulk_modulus"] = eff["oil_compressibility"]["bulk_modulus"]
    p = params.replace(**overrides) if overrides else params
    numerics = {
        "R": p.R, "r_d": p.r_d, "beta": p.beta, "h0": p.h0, "C_d": p.C_d, "rho": p.rho,
        "p_s": p.p_s, "L_V": p.L_V, "bulk_modulus": p.bulk_modulus,
        "T_m": p.T_m, "Z": float(p.Z),
        "G_l": eff.get("clearance_leakage", {}).get("G_l", 0.0),
        "oil_compressible": 1.0 if "oil_compressibility" in eff else 0.0,
        "F_c": eff.get("spool_friction", {}).get("F_c", 0.0),
        "T_d": eff.get("detent_torque", {}).get("T_d", 0.0),
        "tau_e": eff.get("coil_lag", {}).get("tau_e", 0.0),
        "T_f": eff.get("rotary_friction", {}).get("T_f", 0.0),
        "T_L": eff.get("load_torque", {}).get("T_L", 0.0),
        "valve_experiment": 1.0 if experiment == "valve" else 0.0,
    }
    sensor = {"tau_x": 0.0, "tau_theta": 0.0, "k_x": 1.0, "k_theta": 1.0}
    sensor.update(eff.get("sensor_delay", {}))
    sensor.update(eff.get("sensor_gain", {}))
    return PhysicsSetup(p, numerics, sensor)


def stability_limit(setup: PhysicsSetup) -> tuple[float, str]:
    """Largest stable timestep [s] of the semi-implicit scheme and the mode that sets it.

    The velocity-stiff parts (hydraulic damping, frictions, viscous terms) are
    implicit; what stays explicit are position-stiff oscillators, stable for
    omega*h < 2 (symplectic Euler), and the valve's first-order position loop,
    taken as h < tau_v.
    """
    from .laws import valve_time_constant

    p, n = setup.params, setup.numerics
    j_r = p.J_r
    k_mag = p.T_m * p.Z + 4 * p.Z * n["T_d"]
    modes = {
        "stepper magnetic stiffness": math.sqrt(k_mag / p.J_g),
        "coupling torsion": math.sqrt(p.k_t * (1.0 / j_r + 1.0 / p.J_s)),
    }
    if n["oil_compressible"] > 0.5:
        modes["oil column at the smallest chamber"] = stiffest_oil_column(p)
    name, omega = max(modes.items(), key=lambda kv: kv[1])
    limit, which = 2.0 / omega, name
    tau_v = valve_time_constant(p)
    if tau_v < limit:
        limit, which = tau_v, "valve time constant tau_v"
    return limit, which


_OIL_COLUMN_ACCURACY = 0.2   # omega_h * dt when oil_compressibility is on and dt is not given


def hydraulic_natural_frequency(p: ValveParameters, x: float = 0.0) -> float:
    """omega_h = sqrt(bulk_modulus A_L^2 / (V m_s)) [rad/s] with V = A_L (L_V + x): the oil
    column in the left chamber against the spool mass (paper: 1e4..1e5 Hz at the null)."""
    volume = p.end_area * (p.L_V + x)
    return math.sqrt(p.bulk_modulus * p.end_area**2 / (volume * p.m_s))


def stiffest_oil_column(p: ValveParameters, overshoot: float = 1.0) -> float:
    """omega_h where the chamber is smallest: the spool at the negative end of its stroke,
    x = -overshoot R tan(beta) N_0 dtheta (the chamber 0.23 of V_0 for the default set),
    the chamber never taken below 0.1 V_0."""
    x_end = -min(overshoot * p.screw_lead * p.full_stroke, 0.9 * p.L_V)
    return hydraulic_natural_frequency(p, x_end)


def default_timestep(setup: PhysicsSetup) -> float:
    """The certified DEFAULT_TIMESTEP_S, or, with oil_compressibility on, the largest
    T/n with omega_h dt <= 0.2: the semi-implicit oil-column update is only first-order
    accurate and the 5-12 kHz mode must be resolved (measured: at omega_h dt = 0.84 the
    x error exceeds the effect itself)."""
    dt = DEFAULT_TIMESTEP_S
    if setup.numerics["oil_compressible"] > 0.5:
        wanted = _OIL_COLUMN_ACCURACY / stiffest_oil_column(setup.params)
        if wanted < dt:
            dt = setup.params.T / math.ceil(setup.params.T / wanted)
    return dt


_BUILT: dict = {}
_BUILT_MAX = 64


def build_model(params: ValveParameters, effects: tuple[Effect, ...] = (),
                experiment: str = "digital", dt: float | None = None,
                scene: bool = False, discrepancy: tuple = ()) -> tuple[mujoco.MjModel, PhysicsSetup]:
    """Compile the valve and apply `params` and `effects` to the compiled model.

    `discrepancy`: discovered terms acting in the plugin (docs/physics.md 12), each
    with `row()` -> (port, kind, variable, p1, p2, coefficient).
    The last few models are kept (the same valve is usually simulated many times);
    callers must not modify the returned model.
    """
    table = discrepancy_table(discrepancy)
    key = (params, tuple((e.name, tuple(sorted(e.params.items()))) for e in effects),
           experiment, dt, scene, tuple(table))
    hit = _BUILT.get(key)
    if hit is not None:
        return hit
    built = _build_model(params, effects, experiment, dt, scene)
    if discrepancy:
        built[0].numeric("valve2d/discrepancy").data[:] = table
        built[0].opt.disableactuator = 0    # the implicit damping channel serves the terms too
    if len(_BUILT) >= _BUILT_MAX:
        _BUILT.pop(next(iter(_BUILT)))
    _BUILT[key] = built
    return built


def _build_model(params, effects, experiment, dt, scene):
    setup = physics_setup(params, effects, experiment)
    p = setup.params
    dt = default_timestep(setup) if dt is None else float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise Valve2dError(f"--dt = {dt} s must be a positive number")
    if dt > p.T / 2:
        raise Valve2dError(
            f"--dt = {dt:g} s is larger than half the controller's sample period T/2 = {p.T / 2:g} s")
    limit, which = stability_limit(setup)
    if dt >= limit:
        raise Valve2dError(
            f"--dt = {dt:g} s is too large to be stable: the {which} needs dt < {limit:.3g} s")

    m = _base_model("scene.xml" if scene else "valve.xml").__copy__()
    m.opt.timestep = dt
    rotor = m.body("rotor").id
    spool = m.body("spool").id
    m.body_inertia[rotor, 0] = p.J_r
    m.body_inertia[spool, 0] = p.J_s
    m.body_mass[spool] = p.m_s
    m.jnt_stiffness[m.joint("spool_slide").id] = p.k_a
    m.dof_damping[m.joint("spool_slide").dofadr[0]] = p.b_x
    # trapezoidal damping: half implicit here, half explicit in the plugin
    m.dof_damping[m.joint("rotor").dofadr[0]] = 0.5 * p.B_r
    m.dof_damping[m.joint("spool_rotation").dofadr[0]] = 0.5 * p.B_s
    coupling = m.tendon("coupling").id
    m.tendon_stiffness[coupling] = p.k_t
    m.tendon_damping[coupling] = 0.5 * p.c_t   # trapezoidal, as above
    for name, value in setup.numerics.items():
        m.numeric(f"valve2d/{name}").data[0] = value
    # the implicit-friction helper actuator (group 3) is only needed with rotary_friction
    m.opt.disableactuator = 0 if setup.numerics["T_f"] > 0 else (1 << 3)
    # recompute the model's derived constants from the new inertias (measured: without
    # this MuJoCo 4.0.1 keeps the compiled J_r in the mass matrix)
    mujoco.mj_setConst(m, scratch_data(m)[0])
    return m, setup


DISCREPANCY_MAX_TERMS = 8   # V2D_DISCREPANCY_MAX_TERMS of valve_discrepancy.h


def discrepancy_table(terms) -> np.ndarray:
    """The plugin's table of discovered terms (docs/physics.md 12):
    [n, then per term port, kind, variable, p1, p2, coefficient]."""
    table = np.zeros(1 + 6 * DISCREPANCY_MAX_TERMS)
    if len(terms) > DISCREPANCY_MAX_TERMS:
        raise Valve2dError(f"{len(terms)} discovered terms in the plugin: at most {DISCREPANCY_MAX_TERMS}")
    table[0] = len(terms)
    for k, term in enumerate(terms):
        table[1 + 6 * k: 7 + 6 * k] = term.row()
    return table


def plugin_state_layout() -> dict[str, int]:
    """Offsets of the plugin's state slots (mirrors the enum in valve_plugin.c)."""
    names = ["current_a", "current_b", "chamber_pressure", "slips", "tooth_offset",
             "bridge_force", "stepper_torque", "unstable", "slide_velocity_change"]
    assert library().v2d_plugin_nstate() == len(names), "plugin state layout changed"
    return {n: i for i, n in enumerate(names)}


def state_offsets(m: mujoco.MjModel) -> dict[str, int]:
    """Offsets of time, qpos, qvel and plugin state in a FULLPHYSICS state vector."""
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
    def before(bit):
        return mujoco.mj_stateSize(m, full & (bit.value - 1))
    S = mujoco.mjtState
    return {"time": 0, "qpos": before(S.mjSTATE_QPOS), "qvel": before(S.mjSTATE_QVEL),
            "plugin": before(S.mjSTATE_PLUGIN)}


def initial_state(m: mujoco.MjModel) -> np.ndarray:
    """The valve at rest at the null (FULLPHYSICS state after mj_resetData)."""
    d = scratch_data(m)[0]
    mujoco.mj_resetData(m, d)
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty(size)
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state
