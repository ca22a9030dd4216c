/* MuJoCo passive-force plugin "valve2d.valve": the stepper torque law, the coupling and
 * the hydraulic-bridge force of the 2D digital servo valve, at C speed.
 *
 * One plugin instance (no actuators) adds to qfrc_passive the forces on the three joints of
 * models/valve2d/valve.xml:
 *   rotor            T_e (ideal, coil_lag or voltage_drive currents) + detent
 *                    - coupling - B_r theta_r'                         docs/physics.md 2, 6
 *   spool_rotation   coupling, rotary and breakaway frictions, -T_L,
 *                    T_flow,theta (not on the valve rig), -B_s theta'  docs/physics.md 2, 6
 *   spool_slide      A_L p_c - A_R p_s - F_c + F_flow,x                docs/physics.md 3, 6
 * and the discovered terms of a model beyond the vocabulary at their ports (the table
 * "valve2d/discrepancy", valve_discrepancy.h; docs/physics.md 12),
 * as the forces that land MuJoCo's semi-implicit Euler update on the velocities of the
 * plugin's own step. The chamber pressure follows continuity (turbulent or
 * laminar_transition orifices, leaks), the compressible oil column, and cavitation's clamp
 * at p_v with the cavity volume as a state (docs/physics.md 6.2).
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
#include "valve_discrepancy.h"

/* Plugin state: the valve's state between steps (written to *_NEXT by compute, committed by
 * advance, so that a compute without a step changes nothing), then the step's outputs. */
enum {
  ST_CHAMBER_PRESSURE = 0,  /* p_c of the last step (the state when compressible) [Pa] */
  ST_CAVITY_VOLUME,     /* cavitation: vapour cavity volume V_cav [m^3] */
  ST_EMF_A,             /* voltage_drive: the back-EMF part of the normalised */
  ST_EMF_B,             /*   phase currents */
  ST_ROTOR_VELOCITY,    /* the rotation's last substep velocities [rad/s] */
  ST_SPOOL_VELOCITY,    /*   (MuJoCo's qvel is the step's mean) */
  ST_SLIDE_DV,          /* last step's change of spool velocity */
  ST_SLIDE_THETA_MID,   /* the last slide step's spool angle at mid-step and slopes */
  ST_SLIDE_DFORCE_DE,   /*   (the next step's Newton guess) */
  ST_SLIDE_DGDV,
  ST_SLIPS,             /* number of teeth slipped so far */
  ST_TOOTH_OFFSET,      /* round(Z (theta_m - theta_r) / 2 pi) */
  ST_NCARRIED,
  ST_NEXT = ST_NCARRIED,   /* ST_NEXT + k: slot k at t + h */
  ST_STEPPER_TORQUE = 2 * ST_NCARRIED,   /* electromagnetic torque T_e of the step [N m] */
  ST_BRIDGE_FORCE,      /* physical bridge force A_L p_c - A_R p_s of the step [N] */
  ST_JET_FORCE,         /* flow_force: net jet force F_A - F_B of the step [N] */
  ST_UNSTABLE,          /* set to 1 if a non-finite value appeared */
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
  /* v2d_twist_armature for the last (substep, k_t, J_r, J_s) seen, and the groove's
   * trigonometry for the last beta */
  double twist_key[4], twist_armature, twist_psi;
  double beta_key, cos_beta, sin_beta, tan_beta;
  int discrepancy_adr, discrepancy_size;  /* discovered terms (docs/physics.md 12), -1: none */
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
  int j_rotor = mj_name2id(m, mjOBJ_JOINT, "rotor");
  int j_spool = mj_name2id(m, mjOBJ_JOINT, "spool_rotation");
  int j_slide = mj_name2id(m, mjOBJ_JOINT, "spool_slide");
  if (j_rotor < 0 || j_spool < 0 || j_slide < 0 || m->nuserdata < 4) {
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
  v->beta_key = NAN;
  int id_disc = mj_name2id(m, mjOBJ_NUMERIC, "valve2d/discrepancy");
  v->discrepancy_adr = id_disc < 0 ? -1 : m->numeric_adr[id_disc];
  v->discrepancy_size = id_disc < 0 ? 0 : m->numeric_size[id_disc];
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

static v2d_bridge_params bridge_params(const mjModel* m, valve_instance* v) {
  v2d_bridge_params p;
  p.R = param(m, v, P_R);
  p.r_d = param(m, v, P_r_d);
  p.beta = param(m, v, P_beta);
  if (p.beta != v->beta_key) {
    v->beta_key = p.beta;
    v->cos_beta = cos(p.beta);
    v->sin_beta = sin(p.beta);
    v->tan_beta = tan(p.beta);
  }
  p.h0 = param(m, v, P_h0);
  p.C_d = param(m, v, P_C_d);
  p.rho = param(m, v, P_rho);
  p.p_s = param(m, v, P_p_s);
  p.G_l = param(m, v, P_G_l);
  p.cos_beta = v->cos_beta;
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

/* The step's parameters from the model's numerics and inertias. */
static void valve_params(const mjModel* m, valve_instance* v, v2d_valve_params* p) {
  p->bridge = bridge_params(m, v);
  p->rotation = rotation_params(m, v);
  p->lead = p->bridge.R * v->tan_beta;
  p->sin_beta = v->sin_beta;
  p->slide.bp = &p->bridge;
  p->slide.lead = p->lead;
  /* the slide's inertia: the spool body's mass (it has no child bodies) */
  p->slide.mass = m->body_mass[m->jnt_bodyid[v->jnt_slide]] + m->dof_armature[v->dof_slide];
  p->slide.b_x = m->dof_damping[v->dof_slide];      /* physical b_x, implicit in MuJoCo */
  p->slide.k_a = m->jnt_stiffness[v->jnt_slide];
  p->slide.F_c = param(m, v, P_F_c);
  p->slide.compressible = param(m, v, P_oil_compressible) > 0.5;
  p->slide.cavitation = param(m, v, P_cavitation) > 0.5;
  p->slide.p_v = param(m, v, P_p_v);
  p->L_V = param(m, v, P_L_V);
  p->bulk_modulus = param(m, v, P_bulk_modulus);
  p->tau_e = param(m, v, P_tau_e);
  p->emf_gain = param(m, v, P_emf_gain);
  p->valve_experiment = param(m, v, P_valve_experiment) > 0.5;
  int substeps = (int)lrint(param(m, v, P_substeps));
  int most = (m->nuserdata - 2) / 2;
  if (substeps < 1) substeps = 1;
  /* more substeps than inputs: the step flags the state unstable rather than guess */
  p->substeps = substeps <= most ? substeps : V2D_MAX_SUBSTEPS + 1;
  twist_armature(v, &p->rotation, m->opt.timestep / substeps);
  p->twist_armature = v->twist_armature;
  p->twist_psi = v->twist_psi;
  p->Z = p->rotation.Z;
  /* discovered terms: the table when it holds any (model.py writes n_terms first) */
  p->discrepancy = NULL;
  p->discrepancy_size = 0;
  if (v->discrepancy_adr >= 0 && v->discrepancy_size > 0 && m->numeric_data[v->discrepancy_adr] >= 0.5) {
    p->discrepancy = m->numeric_data + v->discrepancy_adr;
    p->discrepancy_size = v->discrepancy_size;
  }
}

static void read_state(const mjModel* m, const mjData* d, const valve_instance* v,
                       const mjtNum* st, v2d_valve_state* s) {
  s->rotor = d->qpos[v->qpos_rotor];
  s->spool = d->qpos[v->qpos_spool];
  s->x = d->qpos[v->qpos_slide];
  s->w_rotor = d->qvel[v->dof_rotor];
  s->w_spool = d->qvel[v->dof_spool];
  s->v = d->qvel[v->dof_slide];
  s->p_c = st[ST_CHAMBER_PRESSURE];
  s->cavity = st[ST_CAVITY_VOLUME];
  s->emf[0] = st[ST_EMF_A];
  s->emf[1] = st[ST_EMF_B];
  s->w_rotor_sub = st[ST_ROTOR_VELOCITY];
  s->w_spool_sub = st[ST_SPOOL_VELOCITY];
  s->slide_dv = st[ST_SLIDE_DV];
  s->slide_theta_mid = st[ST_SLIDE_THETA_MID];
  s->slide_dforce_de = st[ST_SLIDE_DFORCE_DE];
  s->slide_dgdv = st[ST_SLIDE_DGDV];
  s->slips = st[ST_SLIPS];
  s->tooth_offset = st[ST_TOOTH_OFFSET];
  s->unstable = st[ST_UNSTABLE] > 0.5;
  s->time = d->time;
}

static void valve_compute(const mjModel* m, mjData* d, int instance,
                          int capability_bit) {
  valve_instance* v = (valve_instance*)d->plugin_data[instance];
  mjtNum* st = d->plugin_state + m->plugin_stateadr[instance];
  double h = m->opt.timestep;
  v2d_valve_params p;
  valve_params(m, v, &p);
  v2d_valve_state s0, s;
  read_state(m, d, v, st, &s0);
  s = s0;
  v2d_valve_step(&p, h, d->userdata, &s);

  /* the forces that make MuJoCo's semi-implicit Euler land exactly on the step's velocities:
   * the rotation carries nothing else (the compiled model has no damping, stiffness or
   * tendon force there); the slide has MuJoCo's passive spring -k_a x0 and its implicit
   * damping b_x: (mass + h b_x)(v1 - v0) = h (F - k_a x0 - b_x v0) */
  double f_rotor = p.rotation.J_r * (s.w_rotor - s0.w_rotor) / h;
  double f_spool = p.rotation.J_s * (s.w_spool - s0.w_spool) / h;
  double f_spring = -p.slide.k_a * (s0.x - m->qpos_spring[v->qpos_slide]);
  double f_slide = (s.v - s0.v) * (p.slide.mass + h * p.slide.b_x) / h - f_spring + p.slide.b_x * s0.v;
  d->qfrc_passive[v->dof_rotor] += f_rotor;
  d->qfrc_passive[v->dof_spool] += f_spool;
  d->qfrc_passive[v->dof_slide] += f_slide;

  double carried[ST_NCARRIED] = {s.p_c, s.cavity, s.emf[0], s.emf[1], s.w_rotor_sub,
                                 s.w_spool_sub, s.slide_dv, s.slide_theta_mid,
                                 s.slide_dforce_de, s.slide_dgdv, s.slips, s.tooth_offset};
  memcpy(st + ST_NEXT, carried, sizeof(carried));
  st[ST_STEPPER_TORQUE] = s.stepper_torque;
  st[ST_BRIDGE_FORCE] = s.bridge_force;
  st[ST_JET_FORCE] = s.jet;
  if (s.unstable || !isfinite(f_rotor) || !isfinite(f_spool) || !isfinite(f_slide)) {
    st[ST_UNSTABLE] = 1.0;
  }
}

static void valve_advance(const mjModel* m, mjData* d, int instance) {
  mjtNum* st = d->plugin_state + m->plugin_stateadr[instance];
  memcpy(st, st + ST_NEXT, ST_NCARRIED * sizeof(mjtNum));
}

/* The parameters of a step from a compiled valve2d model, outside MuJoCo's pipeline (the
 * benchmarks' engine-free peers). Returns 0, or -1 if the model is not a valve2d model. */
int v2d_model_params(const mjModel* m, v2d_valve_params* p) {
  valve_instance v;
  memset(&v, 0, sizeof(v));
  for (int k = 0; k < NPARAM; k++) {
    int id = mj_name2id(m, mjOBJ_NUMERIC, kParamNames[k]);
    if (id < 0) return -1;
    v.param_adr[k] = m->numeric_adr[id];
  }
  v.jnt_rotor = mj_name2id(m, mjOBJ_JOINT, "rotor");
  v.jnt_spool = mj_name2id(m, mjOBJ_JOINT, "spool_rotation");
  v.jnt_slide = mj_name2id(m, mjOBJ_JOINT, "spool_slide");
  if (v.jnt_rotor < 0 || v.jnt_spool < 0 || v.jnt_slide < 0) return -1;
  v.dof_slide = m->jnt_dofadr[v.jnt_slide];
  v.beta_key = NAN;
  int id_disc = mj_name2id(m, mjOBJ_NUMERIC, "valve2d/discrepancy");
  v.discrepancy_adr = id_disc < 0 ? -1 : m->numeric_adr[id_disc];
  v.discrepancy_size = id_disc < 0 ? 0 : m->numeric_size[id_disc];
  valve_params(m, &v, p);
  return 0;
}

int v2d_valve_params_size(void) { return (int)sizeof(v2d_valve_params); }

/* A clock that does not run: installed as mjcb_time during valve2d's own rollouts, it turns
 * MuJoCo's per-stage profiling timers (two clock reads per pipeline stage, about 0.6 us of a
 * 1.4 us step of this model, measured) into no-ops. */
double v2d_no_time(void) { return 0.0; }

/* The engine-free fixed-step peer (benchmarks/simulator_benchmark.py): n steps of the same
 * v2d_valve_step as the plugin in a plain C loop. state0: qpos (rotor, spool, slide) and the
 * chamber pressure at rest; inputs: n rows of `stride` (the plugin's userdata). Writes the
 * spool angle and x after each step. Returns 0, 1 if the state blew up, -1 if the model is
 * not a valve2d model or the inputs too narrow. */
int v2d_fixed_step_run(const mjModel* m, int n, const double* inputs, int stride,
                       const double state0[4], double* theta, double* x) {
  v2d_valve_params p;
  if (v2d_model_params(m, &p) != 0 || p.substeps > (stride - 2) / 2) return -1;
  v2d_valve_state s;
  memset(&s, 0, sizeof(s));
  s.rotor = state0[0];
  s.spool = state0[1];
  s.x = state0[2];
  s.p_c = state0[3];
  double h = m->opt.timestep;
  for (int i = 0; i < n; i++) {
    s.time = i * h;
    v2d_valve_step(&p, h, inputs + (size_t)i * stride, &s);
    theta[i] = s.spool;
    x[i] = s.x;
  }
  return s.unstable ? 1 : 0;
}

mjPLUGIN_LIB_INIT(valve2d) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = "valve2d.valve";
  plugin.capabilityflags |= mjPLUGIN_PASSIVE;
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
