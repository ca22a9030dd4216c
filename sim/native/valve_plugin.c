/* MuJoCo actuator plugin "valve2d.valve": the stepper torque law, the coupling and the
 * hydraulic-bridge force of the 2D digital servo valve, at C speed.
 *
 * One plugin instance drives three actuators of models/valve2d/valve.xml:
 *   stepper        (rotor hinge)      T_e (ideal, coil_lag or voltage_drive
 *                                     currents) + detent - coupling       docs/physics.md 2, 6
 *   bridge         (spool slide)      A_L p_c - A_R p_s - F_c + F_flow,x  docs/physics.md 3, 6
 *   spool_torque   (spool hinge)      coupling, rotary and breakaway frictions, -T_L,
 *                                     T_flow,theta (not on the valve rig) docs/physics.md 2, 6
 * The chamber pressure follows continuity (turbulent or laminar_transition
 * orifices, leaks), the compressible oil column, and cavitation's clamp at p_v
 * with the cavity volume as a state (docs/physics.md 6.2).
 *
 * Inputs (mjData.userdata, written by valve2d.sim.simulate for every step):
 *   [0] field_angle: mean field angle theta_m over the step's window (slip check);
 *   [1] imposed_spool_angle: theta at t + h/2 for the `valve` experiment;
 *   [2 + 2k], [3 + 2k]: the normalised phase currents (i_A, i_B) of substep k
 *       (ideal drive: cos, sin Z theta_m; coil_lag and voltage_drive: the commanded
 *       part, lagged exactly), hat-weighted over the substep's window (valve_step.h).
 *
 * Parameters are custom numerics named "valve2d/<docs/physics.md name>", written
 * into the compiled model by valve2d.sim.model from one parameter object; the
 * plugin reads them every step, so a model's parameters can be changed
 * without recompiling.
 *
 * Numerics (docs/physics.md 8; the step itself is valve_step.c): the plugin solves
 * every step's velocities itself and applies the forces that make MuJoCo's
 * semi-implicit Euler land exactly on them (the compiled model carries no joint or
 * tendon damping or stiffness on the rotation and no other force there):
 * - the rotor-coupling-spool chain by a leapfrog with the coupling's twist given the
 *   armature of Gautschi's method (its 2.7 kHz mode at its exact frequency), the
 *   viscous dampings by the trapezoidal rule and the spool's frictions averaged over
 *   the velocity ramp, implicitly; `substeps` of it per step when a friction is on;
 * - the slide's step implicitly (backward Euler for the 2 us hydraulic mode, the
 *   implicit midpoint rule for the valve's first-order mode) at the spool angle of
 *   the step's midpoint from the rotation just solved;
 * - voltage_drive's back-EMF part of the currents integrated exactly over the step
 *   with the step's rotor speed (explicit: it acts from the next step on).
 */
#include <math.h>
#include <string.h>
#include <stdlib.h>
#include <stdint.h>

#include <mujoco/mujoco.h>

#include "valve_laws.h"
#include "valve_step.h"

enum {
  ST_CHAMBER_PRESSURE = 0,  /* p_c: state when compressible, else last solution */
  ST_SLIPS,             /* number of teeth slipped so far */
  ST_TOOTH_OFFSET,      /* round(Z (theta_m - theta_r) / 2 pi) */
  ST_BRIDGE_FORCE,      /* physical bridge force A_L p_c - A_R p_s [N] */
  ST_STEPPER_TORQUE,    /* electromagnetic torque T_e [N m] */
  ST_UNSTABLE,          /* set to 1 if a non-finite value appeared */
  ST_SLIDE_DV,          /* last step's change of spool velocity (Newton guess) */
  ST_CAVITY_VOLUME,     /* cavitation: vapour cavity volume V_cav at t [m^3] */
  ST_CAVITY_NEXT,       /* ... at t + h, found by the slide step (copied in advance) */
  ST_EMF_A,             /* voltage_drive: the back-EMF part of the normalised */
  ST_EMF_B,             /*   phase currents at t */
  ST_EMF_A_NEXT,        /* ... at t + h (copied in advance) */
  ST_EMF_B_NEXT,
  ST_JET_FORCE,         /* flow_force: net jet force F_A - F_B of the step [N] */
  ST_ROTOR_VELOCITY,    /* the rotation's last substep velocities at t [rad/s] */
  ST_SPOOL_VELOCITY,    /*   (MuJoCo's qvel is the step's mean) */
  ST_ROTOR_VELOCITY_NEXT,
  ST_SPOOL_VELOCITY_NEXT,
  NSTATE
};

enum {
  P_R = 0, P_r_d, P_beta, P_h0, P_C_d, P_rho, P_p_s, P_G_l, P_L_V,
  P_bulk_modulus, P_oil_compressible, P_F_c, P_T_m, P_Z, P_T_d, P_tau_e,
  P_T_f, P_T_L, P_valve_experiment,
  /* fidelity options, docs/physics.md 6.2 (0 = off) */
  P_Re_c, P_mu, P_jet_coef, P_emf_gain, P_T_s, P_T_bf, P_w_s, P_cavitation, P_p_v,
  P_backlash_half, P_k_t, P_c_t, P_B_r, P_B_s, P_substeps,
  NPARAM
};

static const char* kParamNames[NPARAM] = {
  "valve2d/R", "valve2d/r_d", "valve2d/beta", "valve2d/h0", "valve2d/C_d",
  "valve2d/rho", "valve2d/p_s", "valve2d/G_l", "valve2d/L_V",
  "valve2d/bulk_modulus", "valve2d/oil_compressible", "valve2d/F_c",
  "valve2d/T_m", "valve2d/Z", "valve2d/T_d", "valve2d/tau_e", "valve2d/T_f",
  "valve2d/T_L", "valve2d/valve_experiment",
  "valve2d/Re_c", "valve2d/mu", "valve2d/jet_coef", "valve2d/emf_gain",
  "valve2d/breakaway_T_s", "valve2d/breakaway_T_f", "valve2d/breakaway_w_s",
  "valve2d/cavitation", "valve2d/p_v", "valve2d/backlash_half", "valve2d/k_t",
  "valve2d/c_t", "valve2d/B_r", "valve2d/B_s", "valve2d/substeps"};

typedef struct {
  int param_adr[NPARAM];
  int act_stepper, act_bridge, act_spool;
  int dof_rotor, dof_spool, dof_slide;   /* qvel addresses */
  int qpos_rotor, qpos_spool, qpos_slide;
  int jnt_slide, jnt_rotor, jnt_spool;
  /* v2d_twist_armature for the last (substep, k_t, J_r, J_s) seen */
  double twist_key[4], twist_armature, twist_psi;
} valve_instance;

static double param(const mjModel* m, const valve_instance* v, int k) {
  return m->numeric_data[v->param_adr[k]];
}

static int find_actuator(const mjModel* m, const char* name) {
  return mj_name2id(m, mjOBJ_ACTUATOR, name);
}

static int valve_nstate(const mjModel* m, int instance) { return NSTATE; }

static int valve_init(const mjModel* m, mjData* d, int instance) {
  valve_instance* v = (valve_instance*)calloc(1, sizeof(valve_instance));
  if (!v) return -1;
  for (int k = 0; k < NPARAM; k++) {
    int id = mj_name2id(m, mjOBJ_NUMERIC, kParamNames[k]);
    if (id < 0) {
      mju_warning("valve2d.valve: numeric '%s' missing", kParamNames[k]);
      free(v);
      return -1;
    }
    v->param_adr[k] = m->numeric_adr[id];
  }
  v->act_stepper = find_actuator(m, "stepper");
  v->act_bridge = find_actuator(m, "bridge");
  v->act_spool = find_actuator(m, "spool_torque");
  int j_rotor = mj_name2id(m, mjOBJ_JOINT, "rotor");
  int j_spool = mj_name2id(m, mjOBJ_JOINT, "spool_rotation");
  int j_slide = mj_name2id(m, mjOBJ_JOINT, "spool_slide");
  if (v->act_stepper < 0 || v->act_bridge < 0 || v->act_spool < 0 || j_rotor < 0 ||
      j_spool < 0 || j_slide < 0 || m->nuserdata < 4) {
    mju_warning("valve2d.valve: model lacks the valve's joints/actuators");
    free(v);
    return -1;
  }
  v->dof_rotor = m->jnt_dofadr[j_rotor];
  v->dof_spool = m->jnt_dofadr[j_spool];
  v->dof_slide = m->jnt_dofadr[j_slide];
  v->jnt_slide = j_slide;
  v->jnt_rotor = j_rotor;
  v->jnt_spool = j_spool;
  v->qpos_rotor = m->jnt_qposadr[j_rotor];
  v->qpos_spool = m->jnt_qposadr[j_spool];
  v->qpos_slide = m->jnt_qposadr[j_slide];
  d->plugin_data[instance] = (uintptr_t)v;
  return 0;
}

static void valve_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void valve_reset(const mjModel* m, mjtNum* state, void* data,
                        int instance) {
  const valve_instance* v = (const valve_instance*)data;
  memset(state, 0, NSTATE * sizeof(mjtNum));
  if (v) state[ST_CHAMBER_PRESSURE] = 0.5 * param(m, v, P_p_s);
}

static v2d_bridge_params bridge_params(const mjModel* m,
                                       const valve_instance* v) {
  v2d_bridge_params p;
  p.R = param(m, v, P_R);
  p.r_d = param(m, v, P_r_d);
  p.beta = param(m, v, P_beta);
  p.h0 = param(m, v, P_h0);
  p.C_d = param(m, v, P_C_d);
  p.rho = param(m, v, P_rho);
  p.p_s = param(m, v, P_p_s);
  p.G_l = param(m, v, P_G_l);
  p.cos_beta = cos(p.beta);
  p.Re_c = param(m, v, P_Re_c);
  p.mu = param(m, v, P_mu);
  p.jet_coef = param(m, v, P_jet_coef);
  return p;
}

/* The inertia MuJoCo's mass matrix holds for a hinge about its body's x axis (the
 * valve's one axis; the bodies' inertia frames are aligned with it). */
static double hinge_inertia(const mjModel* m, int joint) {
  return m->body_inertia[3 * m->jnt_bodyid[joint]] + m->dof_armature[m->jnt_dofadr[joint]];
}

static v2d_rotation_params rotation_params(const mjModel* m, const valve_instance* v) {
  v2d_rotation_params r;
  r.J_r = hinge_inertia(m, v->jnt_rotor);
  r.J_s = hinge_inertia(m, v->jnt_spool);
  r.k_t = param(m, v, P_k_t);
  r.c_t = param(m, v, P_c_t);
  r.B_r = param(m, v, P_B_r);
  r.B_s = param(m, v, P_B_s);
  r.half_play = param(m, v, P_backlash_half);
  r.T_m = param(m, v, P_T_m);
  r.Z = (int)lrint(param(m, v, P_Z));
  r.T_d = param(m, v, P_T_d);
  r.T_L = param(m, v, P_T_L);
  r.T_f = param(m, v, P_T_f);
  r.T_s = param(m, v, P_T_s);
  r.T_bf = param(m, v, P_T_bf);
  r.w_s = param(m, v, P_w_s);
  return r;
}

/* Gautschi's twist armature for the substep hs, recomputed only when it changes */
static void twist_armature(valve_instance* v, const v2d_rotation_params* r, double hs) {
  double key[4] = {hs, r->k_t, r->J_r, r->J_s};
  if (memcmp(key, v->twist_key, sizeof(key)) != 0) {
    v->twist_armature = v2d_twist_armature(r->k_t, r->J_r, r->J_s, hs, &v->twist_psi);
    memcpy(v->twist_key, key, sizeof(key));
  }
}

#define MAX_SUBSTEPS 32

/* The rotation's step (digital experiment): the forces on the rotor and spool hinges
 * that make MuJoCo's update land on the chain's solved velocities. Returns the spool
 * angle at the step's midpoint. */
static double rotation_step(const mjModel* m, mjData* d, valve_instance* v, mjtNum* st,
                            const v2d_bridge_params* bp) {
  double h = m->opt.timestep;
  v2d_rotation_params r = rotation_params(m, v);
  int substeps = (int)lrint(param(m, v, P_substeps));
  int most = (m->nuserdata - 2) / 2;
  if (most > MAX_SUBSTEPS) most = MAX_SUBSTEPS;
  if (substeps < 1) substeps = 1;
  if (substeps > most) {
    substeps = most;
    st[ST_UNSTABLE] = 1.0;   /* inputs missing: flagged rather than guessed */
  }
  twist_armature(v, &r, h / substeps);
  double currents[2 * MAX_SUBSTEPS];
  for (int k = 0; k < 2 * substeps; k++) currents[k] = d->userdata[2 + k];
  double tau = param(m, v, P_tau_e), emf_gain = param(m, v, P_emf_gain);
  if (emf_gain != 0.0) {   /* voltage_drive: the back-EMF part, held over the step */
    for (int k = 0; k < substeps; k++) {
      currents[2 * k] += st[ST_EMF_A];
      currents[2 * k + 1] += st[ST_EMF_B];
    }
  }
  double w_rotor = d->qvel[v->dof_rotor], w_spool = d->qvel[v->dof_spool];
  v2d_rotation_state s = {d->qpos[v->qpos_rotor], d->qpos[v->qpos_spool], w_rotor, w_spool};
  if (substeps > 1) {
    s.w_rotor = st[ST_ROTOR_VELOCITY];
    s.w_spool = st[ST_SPOOL_VELOCITY];
  }
  /* flow_force's jets on the spool at the step's start: the error e(t) and the chamber
   * pressure of the last step (the state when compressible) */
  double t_jet = 0.0;
  if (bp->jet_coef != 0.0) {
    double e = bp->R * tan(bp->beta) * d->qpos[v->qpos_spool] - d->qpos[v->qpos_slide];
    t_jet = -bp->R * sin(bp->beta) * v2d_jet_force(bp, e, st[ST_CHAMBER_PRESSURE], NULL, NULL);
  }
  double mean[2], t_e;
  v2d_rotation_step(&r, h, substeps, v->twist_armature, v->twist_psi, currents, t_jet, &s,
                    mean, &t_e);
  d->actuator_force[v->act_stepper] = r.J_r * (mean[0] - w_rotor) / h;
  d->actuator_force[v->act_spool] = r.J_s * (mean[1] - w_spool) / h;
  st[ST_ROTOR_VELOCITY_NEXT] = s.w_rotor;
  st[ST_SPOOL_VELOCITY_NEXT] = s.w_spool;
  st[ST_STEPPER_TORQUE] = t_e;

  /* slip detection: the rotor more than half a tooth pitch from the field */
  double rotor = d->qpos[v->qpos_rotor];
  double teeth = nearbyint(r.Z * (d->userdata[0] - rotor) / (2.0 * M_PI));
  if (teeth != st[ST_TOOTH_OFFSET]) {
    st[ST_SLIPS] += fabs(teeth - st[ST_TOOTH_OFFSET]);
    st[ST_TOOTH_OFFSET] = teeth;
  }
  if (emf_gain != 0.0 && tau > 0.0) {
    /* the back-EMF part of the currents to t + h, driven at the step's rotor speed and
     * mid-step angle: i' = -i/tau_e + g */
    double g[2], zero[2] = {0.0, 0.0}, now[2] = {st[ST_EMF_A], st[ST_EMF_B]}, next[2], avg[2];
    v2d_back_emf(emf_gain, r.Z, rotor + 0.5 * h * mean[0], mean[0], g);
    v2d_phase_currents(tau, h, zero, g, now, next, avg);
    st[ST_EMF_A_NEXT] = next[0];
    st[ST_EMF_B_NEXT] = next[1];
  }
  return d->qpos[v->qpos_spool] + 0.5 * h * mean[1];
}

static void valve_compute(const mjModel* m, mjData* d, int instance,
                          int capability_bit) {
  valve_instance* v = (valve_instance*)d->plugin_data[instance];
  mjtNum* st = d->plugin_state + m->plugin_stateadr[instance];
  v2d_bridge_params bp = bridge_params(m, v);
  double area_l = M_PI * bp.R * bp.R, area_r = 0.5 * area_l;
  double h = m->opt.timestep;

  /* --- the rotation (sections 2, 6); on the valve experiment the spool's rotation is
   * imposed (the rig takes every torque on it) and the idle stepper stays at rest --- */
  double theta_mid;
  if (param(m, v, P_valve_experiment) > 0.5) {
    theta_mid = d->userdata[1];
    d->actuator_force[v->act_stepper] = 0.0;
    d->actuator_force[v->act_spool] = 0.0;
    st[ST_STEPPER_TORQUE] = 0.0;
  } else {
    theta_mid = rotation_step(m, d, v, st, &bp);
  }

  /* --- hydraulic bridge on the spool slide (section 3) --- */
  double x0 = d->qpos[v->qpos_slide], v0 = d->qvel[v->dof_slide];
  /* the slide's inertia: the spool body's mass (it has no child bodies) */
  double mass = m->body_mass[m->jnt_bodyid[v->jnt_slide]] + m->dof_armature[v->dof_slide];
  double b_x = m->dof_damping[v->dof_slide];      /* physical b_x, implicit in MuJoCo */
  double k_a = m->jnt_stiffness[v->jnt_slide];
  int compressible = param(m, v, P_oil_compressible) > 0.5;
  int cavitation = param(m, v, P_cavitation) > 0.5;
  v2d_slide_params sp = {&bp, bp.R * tan(bp.beta), mass, b_x, k_a, param(m, v, P_F_c),
                         compressible, cavitation, param(m, v, P_p_v)};
  v2d_slide_result r;
  v2d_slide_step(&sp, h, theta_mid, x0, v0,
                 st[ST_CHAMBER_PRESSURE], st[ST_CAVITY_VOLUME], v0 + st[ST_SLIDE_DV], &r);
  st[ST_SLIDE_DV] = r.v1 - v0;
  if (!compressible) st[ST_CHAMBER_PRESSURE] = r.p_c;
  if (cavitation && !compressible) st[ST_CAVITY_NEXT] = r.cavity1;
  if (bp.jet_coef != 0.0) st[ST_JET_FORCE] = r.jet;
  /* the force that makes MuJoCo's update land exactly on v1, with its passive spring
   * -k_a x0 and its implicit damping b_x: (mass + h b_x)(v1 - v0) = h (F - k_a x0 - b_x v0) */
  double f_spring = -k_a * (x0 - m->qpos_spring[v->qpos_slide]);
  d->actuator_force[v->act_bridge] = (r.v1 - v0) * (mass + h * b_x) / h - f_spring + b_x * v0;
  st[ST_BRIDGE_FORCE] = area_l * r.p_c - area_r * bp.p_s;

  if (!isfinite(d->actuator_force[v->act_bridge]) ||
      !isfinite(d->actuator_force[v->act_stepper]) ||
      !isfinite(d->actuator_force[v->act_spool])) {
    st[ST_UNSTABLE] = 1.0;
  }
}

static void valve_advance(const mjModel* m, mjData* d, int instance) {
  const valve_instance* v = (const valve_instance*)d->plugin_data[instance];
  mjtNum* st = d->plugin_state + m->plugin_stateadr[instance];
  double h = m->opt.timestep;
  st[ST_EMF_A] = st[ST_EMF_A_NEXT];
  st[ST_EMF_B] = st[ST_EMF_B_NEXT];
  st[ST_ROTOR_VELOCITY] = st[ST_ROTOR_VELOCITY_NEXT];
  st[ST_SPOOL_VELOCITY] = st[ST_SPOOL_VELOCITY_NEXT];
  int cavitation = param(m, v, P_cavitation) > 0.5;
  int compressible = param(m, v, P_oil_compressible) > 0.5;
  if (cavitation && !compressible) st[ST_CAVITY_VOLUME] = st[ST_CAVITY_NEXT];
  if (compressible) {
    v2d_bridge_params bp = bridge_params(m, v);
    double area_l = M_PI * bp.R * bp.R;
    double lead = bp.R * tan(bp.beta);
    double theta = param(m, v, P_valve_experiment) > 0.5
                       ? d->userdata[1] : d->qpos[v->qpos_spool];
    double x = d->qpos[v->qpos_slide];
    double volume = area_l * (param(m, v, P_L_V) + x);
    if (volume < 1e-3 * area_l * param(m, v, P_L_V)) {
      volume = 1e-3 * area_l * param(m, v, P_L_V);
    }
    if (cavitation) {
      double next;
      st[ST_CHAMBER_PRESSURE] = v2d_chamber_pressure_step_cavitating(
          &bp, lead * theta - x, d->qvel[v->dof_slide], st[ST_CHAMBER_PRESSURE],
          param(m, v, P_bulk_modulus), volume, h, param(m, v, P_p_v),
          st[ST_CAVITY_VOLUME], &next);
      st[ST_CAVITY_VOLUME] = next;
    } else {
      st[ST_CHAMBER_PRESSURE] = v2d_chamber_pressure_step(
          &bp, lead * theta - x, d->qvel[v->dof_slide], st[ST_CHAMBER_PRESSURE],
          param(m, v, P_bulk_modulus), volume, h);
    }
  }
  if (!isfinite(d->qpos[v->qpos_slide]) || !isfinite(d->qpos[v->qpos_rotor]) ||
      !isfinite(st[ST_CHAMBER_PRESSURE])) {
    st[ST_UNSTABLE] = 1.0;
  }
}

mjPLUGIN_LIB_INIT(valve2d) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = "valve2d.valve";
  plugin.capabilityflags |= mjPLUGIN_ACTUATOR;
  plugin.nattribute = 0;
  plugin.attributes = NULL;
  plugin.nstate = valve_nstate;
  plugin.init = valve_init;
  plugin.destroy = valve_destroy;
  plugin.reset = valve_reset;
  plugin.compute = valve_compute;
  plugin.advance = valve_advance;
  mjp_registerPlugin(&plugin);
}

/* Number of plugin state slots, for the Python side's layout check. */
int v2d_plugin_nstate(void) { return NSTATE; }
