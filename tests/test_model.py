"""The MJCF models, menagerie style: each compiles, steps 1 s of valve time under
random (seeded) commands without a single MuJoCo warning, and stays finite.

The stepping is done twice: once with mujoco.mj_step on one MjData (userdata fed
from the controller's field schedule, exactly as valve2d.sim.simulate feeds
the rollout), so that data.warning can be read, and once through `simulate`.
"""
import ctypes
import math

import mujoco
import numpy as np
import pytest

from valve2d import PAPER, Effect, Run, simulate
from valve2d.sim.commands import Sampled
from valve2d.sim.model import build_model, initial_state
from valve2d.sim.rest import rest_state
from valve2d.sim.simulate import _controls

P = PAPER
DURATION_S = 1.0
# effects that enter the plugin's numerics, at moderate values (oil_compressibility
# needs a finer step than the default and is left to test_physics.py)
MODEL_EFFECTS = (
    Effect("rotary_friction", {"T_f": 0.005}), Effect("load_torque", {"T_L": 0.01}),
    Effect("detent_torque", {"T_d": 0.005}), Effect("coil_lag", {"tau_e": 1e-4}),
    Effect("clearance_leakage", {"G_l": 1e-14}), Effect("spool_friction", {"F_c": 5.0}),
)
# the fidelity options of docs/physics.md 6.2 that enter the model, at typical values, together
# (voltage_drive excludes coil_lag; backlash takes rotation substeps)
FIDELITY_EFFECTS = (
    Effect("flow_force", {}), Effect("laminar_transition", {"Re_c": 150.0}),
    Effect("clearance_geometry", {"l_land": 5e-3}),
    Effect("voltage_drive", {"R_ph": 1.5, "L_ph": 3e-3, "K_e": 50.0}),
    Effect("breakaway_friction", {"T_s": 7.5e-3, "T_f": 5e-3}), Effect("coupling_backlash", {"b_l": 5e-3}),
    Effect("cavitation", {}), Effect("load_torque", {"T_L": 0.01}),
)


def random_walk_command(seed: int, duration: float = DURATION_S) -> Sampled:
    """A random walk of the desired spool angle, sampled every controller period and
    reflected at the stroke, linearly interpolated in between."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration + P.T, P.T)
    u = np.empty_like(t)
    level, stroke = 0.0, P.full_stroke
    for k, step in enumerate(rng.normal(0.0, 0.5 * P.theta_v, len(t))):
        level += step
        if abs(level) > stroke:
            level = math.copysign(2 * stroke - abs(level), level)
        u[k] = level
    return Sampled(t, u)


def userdata_schedule(m, setup, experiment, command, n_steps):
    """The plugin inputs of every step, as valve2d.sim.simulate feeds the rollout."""
    run = Run(command, n_steps * m.opt.timestep, experiment=experiment)
    return _controls(run, setup, n_steps, m.opt.timestep)[0]


@pytest.mark.parametrize("effects", [(), MODEL_EFFECTS, FIDELITY_EFFECTS],
                         ids=["nominal", "with-effects", "with-fidelity-options"])
@pytest.mark.parametrize("experiment", ["digital", "valve"])
@pytest.mark.parametrize("scene", [True, False], ids=["scene.xml", "valve.xml"])
def test_model_steps_without_warnings(scene, experiment, effects):
    m, setup = build_model(P, effects, experiment, scene=scene)
    d = mujoco.MjData(m)
    state = initial_state(m, rest_state(setup, experiment))
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    n_steps = int(round(DURATION_S / m.opt.timestep))
    inputs = userdata_schedule(m, setup, experiment, random_walk_command(seed=7 + scene), n_steps)
    slide = m.joint("spool_slide").qposadr[0]
    x = np.empty(n_steps)
    for i in range(n_steps):
        d.userdata[:] = inputs[i]
        mujoco.mj_step(m, d)
        x[i] = d.qpos[slide]
    warnings = {mujoco.mjtWarning(k).name: int(d.warning[k].number) for k in range(mujoco.mjtWarning.mjNWARNING)}
    assert not any(warnings.values()), warnings
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    assert np.all(np.isfinite(d.plugin_state)) and np.all(np.isfinite(d.act))
    assert np.all(np.isfinite(x))
    # the spool stays within its servo-screw stroke (lead * full stroke, plus margin)
    assert np.max(np.abs(x)) < 1.5 * P.screw_lead * P.full_stroke


@pytest.mark.parametrize("experiment", ["digital", "valve"])
def test_simulate_random_walk_one_second(experiment):
    command = random_walk_command(seed=11)
    r = simulate(Run(command, duration=DURATION_S, experiment=experiment))
    for name, values in r.columns().items():
        assert np.all(np.isfinite(values)), name
    assert len(r.t) == int(round(DURATION_S / r.dt)) + 1
    if experiment == "digital":
        # within the stroke and the rate bound the nominal stepper never slips: the rotor
        # stays within half a tooth pitch pi/Z of the field, the field within dtheta of theta_c
        assert r.slip_count == 0
        assert np.max(np.abs(r.rotor_angle - r.field_angle)) < math.pi / P.Z
        assert np.max(np.abs(r.theta - r.command_angle)) < math.pi / P.Z + P.dtheta
        assert np.std(r.u) > 0.1 * P.full_stroke     # the walk does cover the stroke
    # x follows the servo screw: x ~ R tan(beta) theta
    assert np.corrcoef(r.x, P.screw_lead * r.theta)[0, 1] > 0.99


def test_plugin_state_layout_and_new_numerics():
    """The Python mirror of the plugin's state enum, and every numeric the plugin reads exists
    in the MJCF (the plugin refuses a model without them)."""
    from valve2d.sim.model import physics_setup, plugin_state_layout

    layout = plugin_state_layout()
    assert {"cavity_volume", "emf_a", "emf_b", "jet_force"} <= set(layout)
    m, _ = build_model(P)
    for name in physics_setup(P).numerics:
        assert m.numeric(f"valve2d/{name}").data.shape == (1,)


@pytest.mark.parametrize("phi", [-0.02, -0.005, 0.0, 0.003, 0.0051, 0.03])
def test_backlash_spring_is_the_dead_zone(phi):
    """coupling_backlash replaces the coupling's spring by k_t dz(theta_r - theta, b_l/2)
    (docs/physics.md 6.2), applied by the plugin's rotation step: from rest at a twist phi
    (no damping, the field aligned with the rotor: no stepper torque) one step h (one substep)
    moves the spool by h^2 k_t dz(phi) / (J_s (1 + a (1/J_r + 1/J_s))), a the twist's armature
    (valve_step.h), the rotor by the opposite impulse, and nothing else acts on the rotation
    (the compiled tendon carries no force)."""
    from valve2d.sim import laws
    from valve2d.sim.native import library

    b_l, h = 0.01, 10e-6
    m, setup = build_model(P.replace(B_r=0.0, c_t=0.0), (Effect("coupling_backlash", {"b_l": b_l}),), dt=h)
    assert setup.numerics["substeps"] == 1
    assert m.tendon_stiffness[0] == m.tendon_damping[0] == 0.0
    d = mujoco.MjData(m)
    rotor, spool = m.joint("rotor").qposadr[0], m.joint("spool_rotation").qposadr[0]
    d.qpos[rotor] = phi
    d.userdata[2:4] = math.cos(P.Z * phi), math.sin(P.Z * phi)
    mujoco.mj_step(m, d)
    psi = ctypes.c_double()
    armature = library().v2d_twist_armature(P.k_t, P.J_r, P.J_s, h, ctypes.byref(psi))
    share = 1.0 + armature * (1.0 / P.J_r + 1.0 / P.J_s)
    spring = P.k_t * laws.dead_zone(phi, 0.5 * b_l)
    assert d.qpos[spool] == pytest.approx(h * h * spring / (P.J_s * share), rel=1e-9, abs=1e-300)
    assert d.qpos[rotor] - phi == pytest.approx(-h * h * spring / (P.J_r * share), rel=1e-9, abs=1e-300)
