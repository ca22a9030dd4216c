/* MuJoCo actuator plugin "valve2d.valve": the stepper torque law and the
 * hydraulic-bridge force of the 2D digital servo valve, at C speed.
 *
 * One plugin instance drives three actuators of models/valve2d/valve.xml:
 *   stepper        (rotor hinge)      T_e (ideal, coil_lag or voltage_drive
 *                                     currents) + detent torque         docs/physics.md 2, 6
 *   bridge         (spool slide)      A_L p_c - A_R p_s - F_c + F_flow,x docs/physics.md 3, 6
 *   spool_torque   (spool hinge)      rotary and breakaway frictions, -T_L,
 *                                     T_flow,theta (not on the valve rig) docs/physics.md 6
 * The chamber pressure follows continuity (turbulent or laminar_transition
 * orifices, leaks), the compressible oil column, and cavitation's clamp at p_v
 * with the cavity volume as a state (docs/physics.md 6.2). coupling_backlash
 * is not here: it is the coupling tendon's own spring dead band.
 *
 * Inputs (mjData.userdata, written by valve2d.controllers for every step):
 *   [0] phase_current_a, [1] phase_current_b : the drive's normalised phase
 *       currents cos(Z theta_m), sin(Z theta_m), averaged over the step window
 *       [t - h/2, t + h/2] (so a PWM edge inside a step is averaged exactly);
 *   [2] field_angle: mean field angle theta_m over that window (slip check);
 *   [3] imposed_spool_angle: theta at t + h/2 for the `valve` experiment.
 *
 * Parameters are custom numerics named "valve2d/<docs/physics.md name>", written
 * into the compiled model by valve2d.sim.model from one parameter object; the
 * plugin reads them every step, so a model's parameters can be changed
 * without recompiling.
 *
 * Numerics (not physics):
 * - The bridge's hydraulic damping A_L^2/K_c (~2e4 N s/m on a 30 g spool: a
 *   2 us time constant) is stiff. The plugin solves the slide's implicit step
 *   itself (slide_residual: backward Euler for that fast mode, implicit
 *   midpoint for the valve's slow first-order mode, the full nonlinear
 *   crescent areas and load-dependent chamber pressure kept) and applies the
 *   force that makes MuJoCo's update land on that velocity. Measured: an
 *   implicit damping linearised at the old velocity overshoots 5x on a large
 *   imposed step (one hole shut, p_c at p_s, slope ~0).
 * - The spool's regularised Coulomb friction (rotary_friction) is stiff in
 *   velocity on a hinge coupled to the rotor: its exact local slope is written
 *   each step into the ctrl of a native affine-gain "damping" actuator (force =
 *   -ctrl * qvel) whose velocity derivative MuJoCo's implicitfast integrator
 *   includes. MuJoCo has already evaluated that native force with the ctrl
 *   found on entry (measured: native actuators are computed before plugin
 *   ones), so the plugin adds that same entry value times qvel back: the total
 *   torque is exactly the physical one, the implicit matrix uses the slope at
 *   the current state.
 *
 * - breakaway_friction's slope joins that implicit channel where it is >= 0;
 *   the falling Stribeck branch stays explicit (a negative implicit damping
 *   could make the step's matrix indefinite).
 * - flow_force's axial part and laminar_transition are inside the slide's
 *   implicit step (exact slopes); the jets' torque on the spool uses that
 *   step's solution. Cavitation is the step's complementarity: with the demand
 *   A_L v1 + V_cav/h, p_c = max(continuity root, p_v), the cavity taking the rest.
 * - Phase currents (coil_lag, voltage_drive) are integrated exactly over the
 *   step with voltage_drive's back-EMF frozen at the step's start.
 *
 * The rotor and spool viscous dampings B_r, B_s and the coupling's c_t are not
 * stiff; they are integrated by the trapezoidal rule (second order): the
 * model's joint and tendon damping hold B/2 (implicit, on the new velocity)
 * and the plugin applies the other B/2 on the current velocity. Fully implicit damping would act like an extra
 * inertia B h/2 (4 % of J_g at h = 50 us) and shift the stepper resonance.
 */
#include <math.h>
#include <string.h>
#include <stdlib.h>
#include <stdint.h>

#include <mujoco/mujoco.h>

#include "valve_laws.h"
#include "valve_discrepancy.h"

enum {
  ST_CURRENT_A = 0,     /* phase currents (coil_lag state) */
  ST_CURRENT_B,
  ST_CHAMBER_PRESSURE,  /* p_c: state when compressible, else last solution */
  ST_SLIPS,             /* number of teeth slipped so far */
  ST_TOOTH_OFFSET,      /* round(Z (theta_m - theta_r) / 2 pi) */
  ST_BRIDGE_FORCE,      /* physical bridge force A_L p_c - A_R p_s [N] */
  ST_STEPPER_TORQUE,    /* electromagnetic torque T_e [N m] */
  ST_UNSTABLE,          /* set to 1 if a non-finite value appeared */
  ST_SLIDE_DV,          /* last step's change of spool velocity (Newton guess) */
  ST_CAVITY_VOLUME,     /* cavitation: vapour cavity volume V_cav at t [m^3] */
  ST_CAVITY_NEXT,       /* ... at t + h, found by the slide step (copied in advance) */
  ST_EMF_A,             /* voltage_drive: back-EMF drive of the currents, frozen */
  ST_EMF_B,             /*   at the step's start (used by advance) [1/s] */
  ST_JET_FORCE,         /* flow_force: net jet force F_A - F_B of the step [N] */
  NSTATE
};

enum {
  P_R = 0, P_r_d, P_beta, P_h0, P_C_d, P_rho, P_p_s, P_G_l, P_L_V,
  P_bulk_modulus, P_oil_compressible, P_F_c, P_T_m, P_Z, P_T_d, P_tau_e,
  P_T_f, P_T_L, P_valve_experiment,
  /* fidelity options, docs/physics.md 6.2 (0 = off) */
  P_Re_c, P_mu, P_jet_coef, P_emf_gain, P_T_s, P_T_bf, P_w_s, P_cavitation, P_p_v,
  P_backlash_half,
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
  "valve2d/cavitation", "valve2d/p_v", "valve2d/backlash_half"};

typedef struct {
  int param_adr[NPARAM];
  int act_stepper, act_bridge, act_spool, act_spool_damping;
  int dof_rotor, dof_spool, dof_slide;   /* qvel addresses */
  int qpos_rotor, qpos_spool, qpos_slide;
  int coupling;                          /* tendon id of the elastic coupling */
  int jnt_slide;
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
  v->act_stepper = find_actuator(m, "stepper");
  v->act_bridge = find_actuator(m, "bridge");
  v->act_spool = find_actuator(m, "spool_torque");
  v->act_spool_damping = find_actuator(m, "spool_rotation_damping");
  int j_rotor = mj_name2id(m, mjOBJ_JOINT, "rotor");
  int j_spool = mj_name2id(m, mjOBJ_JOINT, "spool_rotation");
  int j_slide = mj_name2id(m, mjOBJ_JOINT, "spool_slide");
  if (v->act_stepper < 0 || v->act_bridge < 0 || v->act_spool < 0 ||
      v->act_spool_damping < 0 || j_rotor < 0 ||
      j_spool < 0 || j_slide < 0 || m->nuserdata < 4) {
    mju_warning("valve2d.valve: model lacks the valve's joints/actuators");
    free(v);
    return -1;
  }
  v->coupling = mj_name2id(m, mjOBJ_TENDON, "coupling");
  if (v->coupling < 0) {
    mju_warning("valve2d.valve: model lacks the coupling tendon");
    free(v);
    return -1;
  }
  v->dof_rotor = m->jnt_dofadr[j_rotor];
  v->dof_spool = m->jnt_dofadr[j_spool];
  v->dof_slide = m->jnt_dofadr[j_slide];
  v->jnt_slide = j_slide;
  v->qpos_rotor = m->jnt_qposadr[j_rotor];
  v->qpos_spool = m->jnt_qposadr[j_spool];
  v->qpos_slide = m->jnt_qposadr[j_slide];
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
  state[ST_CURRENT_A] = 1.0;  /* field at theta_m = 0 */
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

/* mean phase current over the step window: ideal drive, or the first-order
 * lag i' = (i_cmd - i)/tau_e + g of coil_lag / voltage_drive integrated exactly
 * over the step, with the back-EMF drive g (voltage_drive) frozen at the
 * step's start and kept in the state for advance. */
static void window_currents(const mjModel* m, const valve_instance* v,
                            const mjData* d, mjtNum* st, int Z, double rotor,
                            double* i_a, double* i_b) {
  double tau = param(m, v, P_tau_e);
  double cmd_a = d->userdata[0], cmd_b = d->userdata[1];
  if (tau <= 0.0) {
    *i_a = cmd_a;
    *i_b = cmd_b;
    return;
  }
  double emf[2] = {0.0, 0.0}, emf_gain = param(m, v, P_emf_gain);
  if (emf_gain != 0.0) v2d_back_emf(emf_gain, Z, rotor, d->qvel[v->dof_rotor], emf);
  st[ST_EMF_A] = emf[0];
  st[ST_EMF_B] = emf[1];
  double cmd[2] = {cmd_a, cmd_b}, now[2] = {st[ST_CURRENT_A], st[ST_CURRENT_B]};
  double next[2], mean[2];
  v2d_phase_currents(tau, m->opt.timestep, cmd, emf, now, next, mean);
  *i_a = mean[0];
  *i_b = mean[1];
}

/* Spool angle at the middle of the step, t + h/2: imposed (valve experiment)
 * or predicted with the current velocity. */
static double spool_angle_mid(const mjModel* m, const valve_instance* v,
                              const mjData* d) {
  if (param(m, v, P_valve_experiment) > 0.5) return d->userdata[3];
  return d->qpos[v->qpos_spool] + 0.5 * m->opt.timestep * d->qvel[v->dof_spool];
}

/* The slide's implicit step, incompressible oil. With the spool velocity v1
 * over the step [t, t+h] (MuJoCo: x1 = x0 + h v1) the servo-screw error at the
 * step's midpoint is e(v1) = lead theta_mid - (x0 + h v1 / 2) and
 *   m (v1 - v0)/h = A_L p_c(e(v1), v1) - A_R p_s + F_spring(x0) - b_x v1
 *                   - F_c tanh(v1/1e-4)
 * is solved for v1 (strictly increasing in v1: a unique root). This is the
 * implicit midpoint rule for the valve's slow first-order mode and backward
 * Euler for the stiff hydraulic damping (time constant m A_L^-2 K_c ~ 2 us),
 * exact however far the bridge is from its null. */
typedef struct {
  const v2d_bridge_params* bp;
  double lead, theta_mid, x0, v0, mass, h, f_spring, b_x, F_c;
  double q_in, f_slope;      /* discovered chamber inflow [m^3/s], slide force slope (<= 0) */
  double p_c, k_c, s_fric;   /* p_c: guess in; outputs at the last evaluation */
  int compressible;          /* oil_compressibility: p_c is a state, held fixed */
  int cavitation;            /* cavitation: p_c >= p_v with a cavity volume */
  double p_v, cavity0;       /* vapour pressure, cavity volume at the step's start */
  double cavity1, jet;       /* outputs: cavity volume at t+h, jet force F_A - F_B */
} slide_step;

static double slide_residual(const void* vctx, double v1, double* dgdv) {
  slide_step* c = (slide_step*)vctx;
  double area_l = M_PI * c->bp->R * c->bp->R;
  double e = c->lead * c->theta_mid - (c->x0 + 0.5 * c->h * v1);
  double k_c = INFINITY, k_x = 0.0, p = c->p_c;
  if (c->compressible) {
    /* p_c is the oil column's state */
  } else if (c->cavitation) {
    p = v2d_cavitating_pressure(c->bp, e, v1 - c->q_in / area_l, c->cavity0, c->h, c->p_v, c->p_c,
                                &k_c, &k_x, &c->cavity1);
  } else {
    p = v2d_bridge_operating_point(c->bp, e, v1 - c->q_in / area_l, c->p_c, &k_c, &k_x);
  }
  double s_fric = 0.0, f_fric = 0.0;
  if (c->F_c != 0.0) f_fric = v2d_coulomb(c->F_c, v1, 1e-4, &s_fric);
  c->p_c = p;
  c->k_c = k_c;
  c->s_fric = s_fric;
  double force = area_l * p - 0.5 * area_l * c->bp->p_s + c->f_spring -
                 c->b_x * v1 + f_fric + c->f_slope * (v1 - c->v0);
  /* exact slope d/dv1 of (force - inertia): dp/dv1 = -(A_L + K_x h/2)/K_c */
  double dp_dv = -(area_l + 0.5 * c->h * k_x) / k_c;
  *dgdv = -(c->mass / c->h + c->b_x + area_l * (area_l + 0.5 * c->h * k_x) / k_c + s_fric) + c->f_slope;
  if (c->bp->jet_coef != 0.0) {
    /* flow_force, axial part cos(beta) (F_A - F_B), inside the implicit step */
    double dj_de, dj_dp;
    c->jet = v2d_jet_force(c->bp, e, p, &dj_de, &dj_dp);
    force += c->bp->cos_beta * c->jet;
    *dgdv += c->bp->cos_beta * (-0.5 * c->h * dj_de + dj_dp * dp_dv);
  }
  return force - c->mass * (v1 - c->v0) / c->h;
}

/* Discovered terms (docs/physics.md 12, valve_discrepancy.c) at the step's
 * start. Where a term dissipates, its slope is made implicit (linearly):
 * on the spool rotation through the implicit damping channel, on the slide in
 * its Newton step, and for a chamber flow Q(p) ~ Q(p0) + g (p - p0), g < 0,
 * as the inflow *q_in plus the leak conductance *g_leak = -g joining G_l. */
static void discrepancy(const mjModel* m, const valve_instance* v, const mjData* d,
                        const mjtNum* st, double i_a, double i_b,
                        v2d_discrepancy_output* out, double* q_in, double* g_leak) {
  memset(out, 0, sizeof(*out));
  *q_in = *g_leak = 0.0;
  if (v->discrepancy_adr < 0 || m->numeric_data[v->discrepancy_adr] < 0.5) return;  /* no terms */
  int valve_exp = param(m, v, P_valve_experiment) > 0.5;
  v2d_discrepancy_input in = {
      valve_exp ? d->userdata[3] : d->qpos[v->qpos_spool], valve_exp ? 0.0 : d->qvel[v->dof_spool],
      d->qpos[v->qpos_rotor], d->qvel[v->dof_rotor], d->qpos[v->qpos_slide], d->qvel[v->dof_slide],
      st[ST_CHAMBER_PRESSURE], d->userdata[2], i_a, i_b, d->time,
      param(m, v, P_R) * tan(param(m, v, P_beta)), cos(param(m, v, P_beta)), param(m, v, P_h0),
      param(m, v, P_r_d), (int)lrint(param(m, v, P_Z))};
  if (v2d_discrepancy_eval(m->numeric_data + v->discrepancy_adr, v->discrepancy_size, &in, out) < 0) {
    return;   /* a malformed table adds nothing (model.py never writes one) */
  }
  double g = out->slope[V2D_PORT_CHAMBER] < 0.0 ? out->slope[V2D_PORT_CHAMBER] : 0.0;
  *g_leak = -g;
  *q_in = out->port[V2D_PORT_CHAMBER] - g * st[ST_CHAMBER_PRESSURE];
}

static void valve_compute(const mjModel* m, mjData* d, int instance,
                          int capability_bit) {
  const valve_instance* v = (const valve_instance*)d->plugin_data[instance];
  mjtNum* st = d->plugin_state + m->plugin_stateadr[instance];
  v2d_bridge_params bp = bridge_params(m, v);
  double area_l = M_PI * bp.R * bp.R, area_r = 0.5 * area_l;
  double lead = bp.R * tan(bp.beta);
  int valve_experiment = param(m, v, P_valve_experiment) > 0.5;

  /* --- stepper: torque law (Eq. 5), detent (section 6), slip detection --- */
  int Z = (int)lrint(param(m, v, P_Z));
  double rotor = d->qpos[v->qpos_rotor];
  double i_a, i_b;
  window_currents(m, v, d, st, Z, rotor, &i_a, &i_b);
  double t_e = v2d_stepper_torque(param(m, v, P_T_m), Z, i_a, i_b, rotor);
  v2d_discrepancy_output dq;
  double q_in, g_leak;
  discrepancy(m, v, d, st, i_a, i_b, &dq, &q_in, &g_leak);
  bp.G_l += g_leak;
  double T_d = param(m, v, P_T_d);
  double t_detent = T_d != 0.0 ? -T_d * sin(4.0 * Z * rotor) : 0.0;
  double w_rotor = d->qvel[v->dof_rotor];
  double w_twist = w_rotor - d->qvel[v->dof_spool];
  double coupling_half = m->tendon_damping[v->coupling] * w_twist;
  double half_play = param(m, v, P_backlash_half);
  if (half_play > 0.0) {
    /* coupling_backlash: the tendon's dead-band spring acts at the step's start; a step
     * that crosses an edge of the play gets the kink's exact mean over the step */
    double twist = rotor - d->qpos[v->qpos_spool];
    coupling_half += m->tendon_stiffness[v->coupling] *
        v2d_dead_zone_kink_correction(twist, m->opt.timestep * w_twist, half_play);
  }
  d->actuator_force[v->act_stepper] = t_e + t_detent -
      m->dof_damping[v->dof_rotor] * w_rotor - coupling_half +
      dq.port[V2D_PORT_ROTOR] - dq.port[V2D_PORT_COUPLING];
  st[ST_STEPPER_TORQUE] = t_e;
  if (!valve_experiment) {
    double lag = Z * (d->userdata[2] - rotor);
    double teeth = nearbyint(lag / (2.0 * M_PI));
    if (teeth != st[ST_TOOTH_OFFSET]) {
      st[ST_SLIPS] += fabs(teeth - st[ST_TOOTH_OFFSET]);
      st[ST_TOOTH_OFFSET] = teeth;
    }
  }

  /* --- hydraulic bridge on the spool slide (section 3) --- */
  double h = m->opt.timestep;
  double x0 = d->qpos[v->qpos_slide], v0 = d->qvel[v->dof_slide];
  /* the slide's inertia: the spool body's mass (it has no child bodies) */
  double mass = m->body_mass[m->jnt_bodyid[v->jnt_slide]] +
                m->dof_armature[v->dof_slide];
  double b_x = m->dof_damping[v->dof_slide];      /* physical b_x, implicit */
  double f_spring = -m->jnt_stiffness[v->jnt_slide] *
                    (x0 - m->qpos_spring[v->qpos_slide]);
  double F_c = param(m, v, P_F_c);
  int compressible = param(m, v, P_oil_compressible) > 0.5;
  int cavitation = param(m, v, P_cavitation) > 0.5;
  slide_step c = {&bp, lead, spool_angle_mid(m, v, d), x0, v0, mass, h,
                  f_spring + dq.port[V2D_PORT_SLIDE], b_x, F_c, q_in,
                  dq.slope[V2D_PORT_SLIDE] < 0.0 ? dq.slope[V2D_PORT_SLIDE] : 0.0,
                  st[ST_CHAMBER_PRESSURE], 0.0, 0.0,
                  compressible, cavitation, param(m, v, P_p_v),
                  st[ST_CAVITY_VOLUME], 0.0, 0.0};
  /* guess: the last step's velocity change carried on; Newton converges
   * quadratically, so stopping when a step is below 1e-7 m/s leaves an error
   * far below that (x moves 2.5e-12 m a step at most: nothing measurable) */
  double guess = v0 + st[ST_SLIDE_DV];
  if (!isfinite(guess)) guess = v0;
  double v1 = v2d_solve_decreasing(slide_residual, &c, guess, 0.01, 1e-7);
  st[ST_SLIDE_DV] = v1 - v0;
  double p_c = c.p_c;                      /* c holds the outputs at v1 */
  if (!compressible) st[ST_CHAMBER_PRESSURE] = p_c;
  if (cavitation && !compressible) st[ST_CAVITY_NEXT] = c.cavity1;
  /* the force that makes MuJoCo's update land exactly on v1:
   * (mass + h b_x) (v1 - v0) = h (F + f_spring - b_x v0) */
  d->actuator_force[v->act_bridge] =
      (v1 - v0) * (mass + h * b_x) / h - f_spring + b_x * v0;
  st[ST_BRIDGE_FORCE] = area_l * p_c - area_r * bp.p_s;

  /* --- spool rotation: frictions, load torque, flow-force torque (section 6);
   * on the valve experiment the spool's rotation is imposed (the rig takes these
   * torques) and the hinge only carries the idle stepper --- */
  double w_spool = d->qvel[v->dof_spool];
  double s_rot = 0.0, t_fric = 0.0, T_f = valve_experiment ? 0.0 : param(m, v, P_T_f);
  double T_L = valve_experiment ? 0.0 : param(m, v, P_T_L);
  if (T_f != 0.0) t_fric = v2d_coulomb(T_f, w_spool, 0.01, &s_rot);
  double T_s = valve_experiment ? 0.0 : param(m, v, P_T_s);
  if (T_s != 0.0) {
    /* breakaway_friction: its slope goes implicit where it is >= 0 (the
     * falling Stribeck branch stays explicit: a negative implicit damping
     * could make the step's matrix indefinite) */
    double s_bf;
    t_fric += v2d_breakaway_friction(T_s, param(m, v, P_T_bf), param(m, v, P_w_s),
                                     w_spool, &s_bf);
    s_rot += s_bf;
    if (s_rot < 0.0) s_rot = 0.0;
  }
  double t_jet = 0.0;
  if (bp.jet_coef != 0.0) {
    st[ST_JET_FORCE] = c.jet;
    if (!valve_experiment) t_jet = -bp.R * sin(bp.beta) * c.jet;
  }
  if (dq.slope[V2D_PORT_SPOOL] < 0.0) s_rot -= dq.slope[V2D_PORT_SPOOL];   /* discovered, dissipative */
  double s_rot_used = d->ctrl[v->act_spool_damping];
  d->ctrl[v->act_spool_damping] = s_rot;
  d->actuator_force[v->act_spool] =
      t_fric - T_L + t_jet + s_rot_used * w_spool -
      m->dof_damping[v->dof_spool] * w_spool + coupling_half +
      dq.port[V2D_PORT_SPOOL] + dq.port[V2D_PORT_COUPLING];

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
  double tau = param(m, v, P_tau_e);
  if (tau > 0.0) {
    double cmd[2] = {d->userdata[0], d->userdata[1]};
    double emf[2] = {st[ST_EMF_A], st[ST_EMF_B]};
    double now[2] = {st[ST_CURRENT_A], st[ST_CURRENT_B]}, next[2], mean[2];
    v2d_phase_currents(tau, h, cmd, emf, now, next, mean);
    st[ST_CURRENT_A] = next[0];
    st[ST_CURRENT_B] = next[1];
  } else {
    st[ST_CURRENT_A] = d->userdata[0];
    st[ST_CURRENT_B] = d->userdata[1];
  }
  int cavitation = param(m, v, P_cavitation) > 0.5;
  int compressible = param(m, v, P_oil_compressible) > 0.5;
  if (cavitation && !compressible) st[ST_CAVITY_VOLUME] = st[ST_CAVITY_NEXT];
  if (compressible) {
    v2d_bridge_params bp = bridge_params(m, v);
    double area_l = M_PI * bp.R * bp.R;
    double lead = bp.R * tan(bp.beta);
    double theta = param(m, v, P_valve_experiment) > 0.5
                       ? d->userdata[3] : d->qpos[v->qpos_spool];
    double x = d->qpos[v->qpos_slide];
    v2d_discrepancy_output dq;
    double q_in, g_leak;
    discrepancy(m, v, d, st, st[ST_CURRENT_A], st[ST_CURRENT_B], &dq, &q_in, &g_leak);
    bp.G_l += g_leak;
    double volume = area_l * (param(m, v, P_L_V) + x);
    if (volume < 1e-3 * area_l * param(m, v, P_L_V)) {
      volume = 1e-3 * area_l * param(m, v, P_L_V);
    }
    if (cavitation) {
      double next;
      st[ST_CHAMBER_PRESSURE] = v2d_chamber_pressure_step_cavitating(
          &bp, lead * theta - x, d->qvel[v->dof_slide] - q_in / area_l, st[ST_CHAMBER_PRESSURE],
          param(m, v, P_bulk_modulus), volume, h, param(m, v, P_p_v),
          st[ST_CAVITY_VOLUME], &next);
      st[ST_CAVITY_VOLUME] = next;
    } else {
      st[ST_CHAMBER_PRESSURE] = v2d_chamber_pressure_step(
          &bp, lead * theta - x, d->qvel[v->dof_slide] - q_in / area_l, st[ST_CHAMBER_PRESSURE],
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
