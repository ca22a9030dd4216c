"""The compiled MuJoCo model of the valve, with one parameter object applied.

`build_model` compiles models/valve2d/scene.xml (or valve.xml) and writes the
values of a `ValveParameters` and its effects into the compiled model's fields
(inertias, joint damping and stiffness, the coupling tendon, the plugin's
numerics). The XML text is never edited.
"""
from __future__ import annotations

import dataclasses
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
DEFAULT_TIMESTEP_S = 50e-6   # certified against tests/oracle.py by benchmarks/accuracy_benchmark.py


def model_path(name: str = "scene.xml") -> str:
    return str(resources.files("valve2d.models") / "valve2d" / name)


@functools.cache
def _base_model(name: str, inputs: int) -> mujoco.MjModel:
    """The compiled MJCF with `inputs` userdata slots (the plugin's inputs of the substeps a
    model takes, plugin_inputs: a run's control array is as wide; the file holds 18)."""
    library()  # registers the valve2d.valve plugin
    spec = mujoco.MjSpec.from_file(model_path(name))
    spec.nuserdata = int(inputs)
    return spec.compile()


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

    params: ValveParameters          # effective (supply_pressure, coupling_compliance, clearance_geometry applied)
    numerics: dict[str, float]       # plugin numerics by docs/physics.md name
    sensor: dict[str, float]         # tau_x, tau_theta, k_x, k_theta, f_x, f_theta
    backlash: float = 0.0            # coupling_backlash's total dead band b_l [rad] (the tendon's)


def physics_setup(params: ValveParameters, effects: tuple[Effect, ...] = (),
                  experiment: str = "digital") -> PhysicsSetup:
    if experiment not in EXPERIMENTS:
        raise Valve2dError(f"unknown experiment '{experiment}' (known: {', '.join(EXPERIMENTS)})")
    eff = {e.name: e.params for e in effects}
    if "coil_lag" in eff and "voltage_drive" in eff:
        raise Valve2dError("effects coil_lag and voltage_drive cannot be on together: both set the "
                           "phase currents (coil_lag is voltage_drive without back-EMF, "
                           "tau_e = L_ph/(R_ph (1 + K_e)))")
    overrides = {}
    if "supply_pressure" in eff:
        overrides["p_s"] = eff["supply_pressure"]["p_s"]
    if "coupling_compliance" in eff:
        overrides["k_t"] = eff["coupling_compliance"]["k_t"]
    if "oil_compressibility" in eff:
        overrides["bulk_modulus"] = eff["oil_compressibility"]["bulk_modulus"]
    p = params.replace(**overrides) if overrides else params
    leak = eff.get("clearance_leakage", {}).get("G_l", 0.0)
    if "clearance_geometry" in eff:
        p, g_clearance = _clearance_film(p, eff["clearance_geometry"]["l_land"])
        leak += g_clearance
    tau_e = eff.get("coil_lag", {}).get("tau_e", 0.0)
    emf_gain = 0.0
    if "voltage_drive" in eff:
        vd = eff["voltage_drive"]
        tau_e = vd["L_ph"] / (vd["R_ph"] * (1.0 + vd["K_e"]))     # docs/physics.md 6.2
        emf_gain = vd["K_b"] ** 2 / (vd["L_ph"] * p.T_m)
    jet = 0.0
    if "flow_force" in eff:
        from .laws import jet_coefficient

        jet = jet_coefficient(p, eff["flow_force"]["phi_j"], eff["flow_force"]["k_f"])
    breakaway = eff.get("breakaway_friction", {})
    p_v = eff.get("cavitation", {}).get("p_v", -1e5)
    if "cavitation" in eff and not p_v < 0.5 * p.p_s:
        raise Valve2dError(f"effect cavitation: p_v = {p_v:g} Pa must be below half the supply pressure "
                           f"p_s/2 = {0.5 * p.p_s:g} Pa (the chamber's pressure at the null)")
    numerics = {
        "R": p.R, "r_d": p.r_d, "beta": p.beta, "h0": p.h0, "C_d": p.C_d, "rho": p.rho,
        "p_s": p.p_s, "L_V": p.L_V, "bulk_modulus": p.bulk_modulus,
        "T_m": p.T_m, "Z": float(p.Z),
        "G_l": leak,
        "oil_compressible": 1.0 if "oil_compressibility" in eff else 0.0,
        "F_c": eff.get("spool_friction", {}).get("F_c", 0.0),
        "T_d": eff.get("detent_torque", {}).get("T_d", 0.0),
        "tau_e": tau_e,
        "T_f": eff.get("rotary_friction", {}).get("T_f", 0.0),
        "T_L": eff.get("load_torque", {}).get("T_L", 0.0),
        "valve_experiment": 1.0 if experiment == "valve" else 0.0,
        "Re_c": eff.get("laminar_transition", {}).get("Re_c", 0.0),
        "mu": p.mu,
        "jet_coef": jet,
        "emf_gain": emf_gain,
        "breakaway_T_s": breakaway.get("T_s", 0.0),
        "breakaway_T_f": breakaway.get("T_f", 0.0),
        "breakaway_w_s": breakaway.get("w_s", 0.1),
        "cavitation": 1.0 if "cavitation" in eff else 0.0,
        "p_v": p_v,
        "backlash_half": 0.5 * eff.get("coupling_backlash", {}).get("b_l", 0.0),
        "k_t": p.k_t, "c_t": p.c_t, "B_r": p.B_r, "B_s": p.B_s,
        "substeps": 1.0,   # set by build_model for its timestep (rotation_substeps)
    }
    sensor = {"tau_x": 0.0, "tau_theta": 0.0, "k_x": 1.0, "k_theta": 1.0, "f_x": 0.0, "f_theta": 0.0}
    sensor.update(eff.get("sensor_delay", {}))
    sensor.update(eff.get("sensor_gain", {}))
    sensor.update(eff.get("sensor_lowpass", {}))
    return PhysicsSetup(p, numerics, sensor, eff.get("coupling_backlash", {}).get("b_l", 0.0))


def _clearance_film(p: ValveParameters, l_land: float) -> tuple[ValveParameters, float]:
    """clearance_geometry (docs/physics.md 6.2): b_x and B_s from the land's oil film replace
    the nominal ones; returns the parameters and the film's leak coefficient."""
    from .laws import clearance_geometry

    if p.delta <= 0.0:
        raise Valve2dError("effect clearance_geometry needs a radial clearance delta > 0 m "
                           f"(delta = {p.delta:g} m)")
    g, b_x, B_s = clearance_geometry(p, l_land)
    try:
        return p.replace(b_x=b_x, B_s=B_s), g
    except Valve2dError as exc:
        raise Valve2dError(f"effect clearance_geometry: l_land = {l_land:g} m with delta = {p.delta:g} m "
                           f"gives a shear outside the parameter ranges ({exc})") from None


def stability_limit(setup: PhysicsSetup) -> tuple[float, str]:
    """Largest stable timestep [s] of the semi-implicit scheme and the mode that sets it.

    The velocity-stiff parts (hydraulic damping, frictions, viscous terms) are
    implicit and the coupling's torsion is integrated by Gautschi's method (stable at any
    step, valve_step.h); what stays explicit are the stepper's magnetic stiffness and the
    oil column, stable for omega*h < 2 (symplectic Euler), and the valve's first-order
    position loop, taken as h < tau_v.
    """
    from .laws import valve_time_constant

    p, n = setup.params, setup.numerics
    k_mag = p.T_m * p.Z + 4 * p.Z * n["T_d"]
    modes = {"stepper magnetic stiffness": math.sqrt(k_mag / p.J_g)}
    if n["oil_compressible"] > 0.5:
        modes["oil column at the smallest chamber"] = stiffest_oil_column(p)
    name, omega = max(modes.items(), key=lambda kv: kv[1])
    limit, which = 2.0 / omega, name
    if n["emf_gain"] > 0.0:
        for emf_limit, emf_mode in _back_emf_limits(p, n["emf_gain"], n["tau_e"]):
            if emf_limit < limit:
                limit, which = emf_limit, emf_mode
    tau_v = valve_time_constant(p)
    if tau_v < limit:
        limit, which = tau_v, "valve time constant tau_v"
    return limit, which


def _back_emf_limits(p: ValveParameters, emf_gain: float, tau_e: float):
    """Stability bounds of voltage_drive's back-EMF, which acts through the EMF frozen at each
    step's start (explicit in the rotor speed), as (limit [s], mode) pairs (conservative:
    measured 1.5-2.5x below the real bounds):
    - its damping B_emf = K_b^2/(R_ph (1 + K_e)) = emf_gain T_m tau_e on the rotor against the
      rotor's stiffness T_m Z + k_t: semi-implicit Euler is stable for h^2 w^2 + 2 h B/J_r < 4;
    - the rotor-inductance loop omega_em = K_b/sqrt(J_r L_ph) = sqrt(emf_gain T_m/J_r), when
      underdamped, integrated like explicit Euler: stable for h < 2 zeta/omega_em =
      (1/tau_e + B_r/J_r)/omega_em^2."""
    j_r = p.J_r
    gamma = emf_gain * p.T_m * tau_e / j_r
    w2 = (p.T_m * p.Z + p.k_t) / j_r
    yield (math.sqrt(gamma**2 + 4.0 * w2) - gamma) / w2, "back-EMF damping of the rotor (voltage_drive)"
    w_em2 = emf_gain * p.T_m / j_r
    decay = 1.0 / tau_e + p.B_r / j_r
    if decay < 2.0 * math.sqrt(w_em2):
        yield decay / w_em2, "rotor-inductance loop of the back-EMF (voltage_drive)"


_RUNG_MODE_ACCURACY = 0.2   # omega * dt of a rung stiff oscillator when dt is not given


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


def coupling_torsion_frequency(p: ValveParameters) -> float:
    """sqrt(k_t (1/J_r + 1/J_s)) [rad/s]: the rotor and spool twisting against each other
    on the coupling (2.7 kHz for the default set)."""
    return math.sqrt(p.k_t * (1.0 / p.J_r + 1.0 / p.J_s))


def default_timestep(setup: PhysicsSetup) -> float:
    """The step every caller takes when none is given: the certified DEFAULT_TIMESTEP_S as
    the largest T/n (n >= 2) not above it (so that it divides the controller's sample
    period), or with oil_compressibility the largest T/n that resolves the oil column at
    the smallest chamber, omega_h dt <= 0.2 (the slide's implicit step is only first-order
    accurate there; measured: at omega_h dt = 0.84 the x error exceeds the effect itself),
    or with cavitation on the valve rig at most CAVITATION_TIMESTEP_S (an abrupt imposed
    reversal opens a ~20 us cavity; digital runs never cavitate: docs/physics.md 6.2),
    and always within 0.9 of the stability limit (stability_limit: a valve far from the
    default set, e.g. a voltage_drive with a tiny inductance). The effects whose rotation
    needs a finer step (frictions on the spool, backlash) get substeps of the rotation
    instead (rotation_substeps)."""
    T = setup.params.T
    wanted = DEFAULT_TIMESTEP_S
    if setup.numerics["oil_compressible"] > 0.5:
        wanted = min(wanted, _RUNG_MODE_ACCURACY / stiffest_oil_column(setup.params))
    if setup.numerics["cavitation"] > 0.5 and setup.numerics["valve_experiment"] > 0.5:
        wanted = min(wanted, CAVITATION_TIMESTEP_S)
    wanted = min(wanted, 0.9 * stability_limit(setup)[0])   # an unusual valve's stiff mode
    if setup.backlash > 0.0:   # at most MAX_SUBSTEPS substeps of the rotation (a stiff coupling)
        wanted = min(wanted, MAX_SUBSTEPS * _RUNG_MODE_ACCURACY / coupling_torsion_frequency(setup.params))
    return T / max(2, math.ceil(T / wanted - 1e-9))


# Discovered terms (docs/physics.md 12) act explicitly at a step's start with a linearly implicit
# slope, first order, outside the certified treatment of section 8. Measured against the
# vocabulary effect each is equivalent to (tests/test_discovery_terms.py, 25 % sine at 80 Hz),
# the difference as a share of the effect itself at 50 / 25 / 12.5 us: softer coupling as a
# twist term 21 / 5.5 / 1.4 %, rotary friction as a spool tanh 16 / 7 / 8 %, spool friction as
# a slide tanh 13 / 4 / 2 %. A run or replay with such terms takes at most this step.
DISCOVERED_TIMESTEP_S = 25e-6
CAVITATION_TIMESTEP_S = 5e-6   # measured: a full-stroke imposed reversal, x 0.24 % off the oracle (1.5 % at 50 us)
FRICTION_SUBSTEP_S = 25e-6   # largest substep of the rotation with a spool friction on (measured)
MAX_SUBSTEPS = 8             # the MJCF's userdata holds the inputs of this many


def plugin_inputs(substeps: int) -> int:
    """The plugin's inputs a step (valve_plugin.c): the field angle's mean, the imposed spool
    angle, and the two phase currents of each substep of the rotation."""
    return 2 + 2 * int(substeps)


def discovered_timestep(setup: PhysicsSetup, dt: float | None = None) -> float:
    """The step of a run with discovered plugin terms: `dt` (or default_timestep) when not
    above DISCOVERED_TIMESTEP_S, else the largest T/n not above it."""
    T = setup.params.T
    base = default_timestep(setup) if dt is None else dt
    if base <= DISCOVERED_TIMESTEP_S * (1 + 1e-9):
        return base
    return T / max(2, math.ceil(T / DISCOVERED_TIMESTEP_S - 1e-9))


def rotation_substeps(setup: PhysicsSetup, dt: float) -> int:
    """How many substeps the plugin takes of the rotation per step dt (docs/physics.md 8): one,
    or more for the effects whose rotation needs a finer step than the rest of the valve:
    - a friction on the spool rotation (rotary_friction, breakaway_friction): substeps of at
      most FRICTION_SUBSTEP_S (measured: a 16 mN m rotary friction under PWM is 0.61 % off
      the oracle in one 50 us step, 0.18 % in two);
    - coupling_backlash: the coupling's torsion, struck at every crossing of the play, resolved
      to omega h_s <= 0.2 (measured on a 25 % step with b_l = 0.5 deg: 3.2 % NRMSE on theta
      at 50 us, 0.10 % at 11.6 us)."""
    n = setup.numerics
    count = 1
    if n["T_f"] > 0.0 or n["breakaway_T_s"] > 0.0:
        count = math.ceil(dt / FRICTION_SUBSTEP_S - 1e-9)
    if setup.backlash > 0.0:
        count = max(count, math.ceil(dt * coupling_torsion_frequency(setup.params) / _RUNG_MODE_ACCURACY - 1e-9))
    return max(1, count)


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

    substeps = rotation_substeps(setup, dt)
    if substeps > MAX_SUBSTEPS:
        raise Valve2dError(f"--dt = {dt:g} s is too large for the effects on: the rotation needs substeps of at "
                           f"most {dt / substeps:.3g} s and the plugin takes at most {MAX_SUBSTEPS} a step "
                           f"(use --dt <= {MAX_SUBSTEPS * dt / substeps:.3g} s)")
    # userdata as wide as the inputs of these substeps (the MJCF holds MAX_SUBSTEPS'): every
    # step's inputs are copied in, and a batch's control array is this wide
    m = _base_model("scene.xml" if scene else "valve.xml", plugin_inputs(substeps)).__copy__()
    m.opt.timestep = dt
    rotor = m.body("rotor").id
    spool = m.body("spool").id
    m.body_inertia[rotor, 0] = p.J_r
    m.body_inertia[spool, 0] = p.J_s
    m.body_mass[spool] = p.m_s
    m.jnt_stiffness[m.joint("spool_slide").id] = p.k_a
    m.dof_damping[m.joint("spool_slide").dofadr[0]] = p.b_x
    # the plugin integrates the rotation itself (docs/physics.md 8): no MuJoCo force there
    m.dof_damping[m.joint("rotor").dofadr[0]] = 0.0
    m.dof_damping[m.joint("spool_rotation").dofadr[0]] = 0.0
    coupling = m.tendon("coupling").id
    m.tendon_stiffness[coupling] = 0.0
    m.tendon_damping[coupling] = 0.0
    numerics = dict(setup.numerics, substeps=float(substeps))
    setup = dataclasses.replace(setup, numerics=numerics)
    for name, value in numerics.items():
        m.numeric(f"valve2d/{name}").data[0] = value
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
    carried = ["chamber_pressure", "cavity_volume", "emf_a", "emf_b", "rotor_velocity", "spool_velocity",
               "slide_velocity_change", "slide_theta_mid", "slide_dforce_de", "slide_dgdv", "slips",
               "tooth_offset"]
    names = carried + [f"{n}_next" for n in carried] + ["stepper_torque", "bridge_force", "jet_force",
                                                        "unstable"]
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


def initial_state(m: mujoco.MjModel, rest=None) -> np.ndarray:
    """The FULLPHYSICS state of the valve at rest: at the null (mj_resetData) or, given a
    `rest.RestState`, at that static equilibrium (docs/physics.md 7): angles, x and the chamber
    pressure; the cavity closed, the back-EMF part of the currents zero (the commanded part
    starts at the rest phasor in the plugin's inputs, simulate._controls)."""
    d = scratch_data(m)[0]
    mujoco.mj_resetData(m, d)
    if rest is not None:
        d.qpos[m.joint("spool_slide").qposadr[0]] = rest.x
        if m.numeric("valve2d/valve_experiment").data[0] < 0.5:   # the spool hinge is free
            d.qpos[m.joint("rotor").qposadr[0]] = rest.rotor_angle
            d.qpos[m.joint("spool_rotation").qposadr[0]] = rest.spool_angle
        layout, base = plugin_state_layout(), m.plugin_stateadr[0]
        d.plugin_state[base + layout["chamber_pressure"]] = rest.chamber_pressure
    size = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    state = np.empty(size)
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return state
