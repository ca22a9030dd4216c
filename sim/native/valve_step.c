/* One integration step of the 2D digital servo valve (see valve_step.h). */
#include "valve_step.h"
#include "valve_discrepancy.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

double v2d_twist_armature(double k_t, double J_r, double J_s, double h, double* twist_psi) {
  /* beyond w h/2 = 1.2 (a mode faster than the step resolves) the mode is slowed to the
   * discrete frequency 2.4/h instead: stable for any step, the static twist kept */
  static const double kMaxHalfAngle = 1.2;
  double s = 1.0 / J_r + 1.0 / J_s;
  double half = 0.5 * h * sqrt(k_t * s);
  double psi = 1.0;
  if (half > 1e-8) {
    double r = sin(half < kMaxHalfAngle ? half : kMaxHalfAngle) / half;
    psi = r * r;
  }
  if (twist_psi) *twist_psi = psi;
  return (1.0 / psi - 1.0) / s;
}

/* ---- frictions on the spool rotation, averaged over a velocity ramp ----------- */

static int has_friction(const v2d_rotation_params* p) {
  return p->T_f != 0.0 || p->T_s != 0.0;
}

/* The frictions' work W(w) (W' = T), torque T(w) and slope dT/dw at w, sharing their
 * exponentials: the laws of valve_laws.c (v2d_coulomb, v2d_breakaway_friction and their
 * _work), evaluated together. */
static void friction_at(const v2d_rotation_params* p, double w, double* W, double* T, double* dT) {
  static const double kCoulomb = 14.142135623730951;   /* 10 sqrt(2) */
  double work = 0.0, torque = 0.0, slope = 0.0;
  if (p->T_f != 0.0) {      /* -T_f tanh(w/0.01) */
    double x = w / 0.01, ax = fabs(x), e = exp(-2.0 * ax), t = (1.0 - e) / (1.0 + e);
    if (x < 0.0) t = -t;
    work -= p->T_f * 0.01 * (ax + log1p(e) - M_LN2);
    torque -= p->T_f * t;
    slope -= p->T_f / 0.01 * (1.0 - t * t);
  }
  if (p->T_s != 0.0) {      /* breakaway_friction */
    double u = w / p->w_s, g = exp(-u * u), a = sqrt(2.0 * M_E) * (p->T_s - p->T_bf);
    double x = kCoulomb * u, ax = fabs(x), e = exp(-2.0 * ax), t = (1.0 - e) / (1.0 + e);
    if (x < 0.0) t = -t;
    work += a * 0.5 * p->w_s * g - p->T_bf * (p->w_s / kCoulomb) * (ax + log1p(e) - M_LN2);
    torque -= a * g * u + p->T_bf * t;
    slope -= (a * g * (1.0 - 2.0 * u * u) + p->T_bf * kCoulomb * (1.0 - t * t)) / p->w_s;
  }
  *W = work;
  *T = torque;
  *dT = slope;
}

/* smallest velocity scale of the frictions on: below a small fraction of it the
 * mean over [w0, w1] is taken at the midpoint (the difference of W would cancel) */
static double friction_scale(const v2d_rotation_params* p) {
  double s = INFINITY;
  if (p->T_f != 0.0) s = 0.01;
  if (p->T_s != 0.0 && p->w_s / 14.142135623730951 < s) s = p->w_s / 14.142135623730951;
  return s;
}

/* the spool's substep equation S (w1 - w0) - <T>(w0, w1) = b, <T> the frictions' mean over
 * the ramp w0 -> w1, (W(w1) - W(w0))/(w1 - w0) */
typedef struct {
  const v2d_rotation_params* p;
  double S, b, w0, W0, small;
} spool_friction_step;

static double spool_friction_residual(const void* vctx, double w1, double* dgdw) {
  const spool_friction_step* c = (const spool_friction_step*)vctx;
  double d = w1 - c->w0, W, T, dT, mean, dmean;
  if (fabs(d) < c->small) {
    friction_at(c->p, 0.5 * (c->w0 + w1), &W, &T, &dT);
    mean = T;
    dmean = 0.5 * dT;
  } else {
    friction_at(c->p, w1, &W, &T, &dT);
    mean = (W - c->W0) / d;
    dmean = (T - mean) / d;
  }
  *dgdw = -(c->S - dmean);
  return -(c->S * d - mean - c->b);
}

/* w1 of the spool's substep: the root lies within b +- max|T| over S, where the function is
 * decreasing for S above the frictions' steepest fall; safeguarded Newton from the explicit
 * guess, stopped at a step below 1e-9 rad/s which is then added */
static double spool_friction_solve(const v2d_rotation_params* p, double S, double b, double w0) {
  double W0, T0, dT0;
  friction_at(p, w0, &W0, &T0, &dT0);
  spool_friction_step c = {p, S, b, w0, W0, 1e-4 * friction_scale(p)};
  double tmax = fabs(p->T_f) + fabs(p->T_s) + 1e-12;
  double step, w1 = v2d_solve_decreasing_step(spool_friction_residual, &c, w0 + (b + T0) / S,
                                              tmax / S, 1e-9, &step);
  return w1 + step;
}

/* ---- the rotation chain ---------------------------------------------------------- */

static void rotation_substep(const v2d_rotation_params* p, double h, double armature,
                             double twist_damping, double i_a, double i_b,
                             double rotor_torque, double spool_torque, v2d_rotation_state* s,
                             double* stepper_torque) {
  double za = p->Z * s->rotor;
  double t_e = p->T_m * (i_b * cos(za) - i_a * sin(za));
  *stepper_torque = t_e;
  if (p->T_d != 0.0) t_e -= p->T_d * sin(4.0 * za);
  double twist = s->rotor - s->spool;
  double spring;
  if (p->half_play > 0.0) {
    /* coupling_backlash: the dead zone's spring, its kink averaged over the hat window */
    spring = p->k_t * (v2d_dead_zone(twist, p->half_play) +
                       v2d_dead_zone_hat_correction(twist, h * (s->w_rotor - s->w_spool),
                                                    p->half_play));
  } else {
    spring = p->k_t * twist;
  }
  /* dampings D = [[B_r + c, -c], [-c, B_s + c]] by the trapezoidal rule: the system
   * (M'/h + D/2) dv = F - D v0, with M' = M + armature [[1, -1], [-1, 1]] */
  double c = twist_damping;
  double d_rr = p->B_r + c, d_ss = p->B_s + c;
  double f_r = t_e + rotor_torque - spring - d_rr * s->w_rotor + c * s->w_spool;
  double f_s = spring - p->T_L + spool_torque - d_ss * s->w_spool + c * s->w_rotor;
  double a_rr = (p->J_r + armature) / h + 0.5 * d_rr;
  double a_ss = (p->J_s + armature) / h + 0.5 * d_ss;
  double a_rs = -armature / h - 0.5 * c;
  double dv_r, dv_s;
  if (has_friction(p)) {
    /* eliminate the rotor: S dv_s = b + <T>(w0, w0 + dv_s) */
    double S = a_ss - a_rs * a_rs / a_rr;
    dv_s = spool_friction_solve(p, S, f_s - a_rs * f_r / a_rr, s->w_spool) - s->w_spool;
    dv_r = (f_r - a_rs * dv_s) / a_rr;
  } else {
    double det = a_rr * a_ss - a_rs * a_rs;
    dv_r = (a_ss * f_r - a_rs * f_s) / det;
    dv_s = (a_rr * f_s - a_rs * f_r) / det;
  }
  s->w_rotor += dv_r;
  s->w_spool += dv_s;
  s->rotor += h * s->w_rotor;
  s->spool += h * s->w_spool;
}

void v2d_rotation_step(const v2d_rotation_params* p, double h, int substeps,
                       double armature, double twist_psi, const double* currents,
                       double rotor_torque, double spool_torque, v2d_rotation_state* s,
                       double mean_velocity[2], double* stepper_torque) {
  if (substeps < 1) substeps = 1;
  double hs = h / substeps;
  /* the twist mode's damping rate kept with the added armature: c_t/psi plus the part of
   * B_r, B_s acting on the twist, scaled alike (modal damping over modal mass) */
  double sum = 1.0 / p->J_r + 1.0 / p->J_s;
  double twist_damping = p->c_t / twist_psi +
      (1.0 / twist_psi - 1.0) * (p->B_r / (p->J_r * p->J_r) + p->B_s / (p->J_s * p->J_s)) /
      (sum * sum);
  double rotor0 = s->rotor, spool0 = s->spool, torque = 0.0;
  for (int k = 0; k < substeps; k++) {
    double t_e;
    rotation_substep(p, hs, armature, twist_damping, currents[2 * k], currents[2 * k + 1],
                     rotor_torque, spool_torque, s, &t_e);
    torque += t_e;
  }
  mean_velocity[0] = (s->rotor - rotor0) / h;
  mean_velocity[1] = (s->spool - spool0) / h;
  *stepper_torque = torque / substeps;
}

/* ---- the slide ------------------------------------------------------------------- */

typedef struct {
  const v2d_slide_params* p;
  double h, theta_mid, x0, v0, f_spring, cavity0;
  /* at the last evaluation: p_c (the guess on entry), the cavity at t + h, the jet force, and
   * the slopes d/dv1 of p_c and of the jet force, d/de of the force at fixed v1 */
  double p_c, cavity1, jet, dp_dv, djet_dv, dforce_de, dgdv;
} slide_ctx;

static double slide_residual(const void* vctx, double v1, double* dgdv) {
  slide_ctx* c = (slide_ctx*)vctx;
  const v2d_slide_params* sp = c->p;
  const v2d_bridge_params* bp = sp->bp;
  double area_l = M_PI * bp->R * bp->R;
  double e = sp->lead * c->theta_mid - (c->x0 + 0.5 * c->h * v1);
  double k_c = INFINITY, k_x = 0.0, p = c->p_c;
  if (sp->compressible) {
    /* p_c is the oil column's state */
  } else if (sp->cavitation) {
    p = v2d_cavitating_pressure(bp, e, v1 - sp->q_in / area_l, c->cavity0, c->h, sp->p_v, c->p_c,
                                &k_c, &k_x, &c->cavity1);
  } else {
    p = v2d_bridge_operating_point(bp, e, v1 - sp->q_in / area_l, c->p_c, &k_c, &k_x);
  }
  double s_fric = 0.0, f_fric = 0.0;
  if (sp->F_c != 0.0) f_fric = v2d_coulomb(sp->F_c, v1, 1e-4, &s_fric);
  c->p_c = p;
  double force = area_l * p - 0.5 * area_l * bp->p_s + c->f_spring - sp->b_x * v1 + f_fric +
                 sp->f_extra + sp->f_slope * (v1 - c->v0);
  /* exact slopes: dp/de = K_x/K_c at fixed v1, dp/dv1 = -(A_L + K_x h/2)/K_c */
  double dp_de = k_x / k_c;
  double dp_dv = -(area_l + 0.5 * c->h * k_x) / k_c;
  c->dp_dv = dp_dv;
  c->dforce_de = area_l * dp_de;
  c->djet_dv = 0.0;
  *dgdv = -(sp->mass / c->h + sp->b_x + area_l * (area_l + 0.5 * c->h * k_x) / k_c + s_fric) +
          sp->f_slope;
  if (bp->jet_coef != 0.0) {
    /* flow_force, axial part cos(beta) (F_A - F_B), inside the implicit step */
    double dj_de, dj_dp;
    c->jet = v2d_jet_force(bp, e, p, &dj_de, &dj_dp);
    force += bp->cos_beta * c->jet;
    c->djet_dv = -0.5 * c->h * dj_de + dj_dp * dp_dv;
    c->dforce_de += bp->cos_beta * (dj_de + dj_dp * dp_de);
    *dgdv += bp->cos_beta * c->djet_dv;
  }
  c->dgdv = *dgdv;
  return force - sp->mass * (v1 - c->v0) / c->h;
}

void v2d_slide_step(const v2d_slide_params* p, double h, double theta_mid,
                    double x0, double v0, double p_guess, double cavity0,
                    double v_guess, v2d_slide_result* out) {
  slide_ctx c = {p, h, theta_mid, x0, v0, -p->k_a * x0, cavity0, p_guess, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  if (!isfinite(v_guess)) v_guess = v0;
  /* safeguarded Newton stopped at a step below 1e-4 m/s, which is then added: the error
   * left is about the square of that times the residual's relative curvature (~10 s/m for
   * the default bridge, 1e-7 m/s: x moves 5e-12 m a step for it). From the carried guess
   * one evaluation a step suffices (measured on a 25 % sine at 150 Hz: 1.0 on average). */
  double step, v1 = v2d_solve_decreasing_step(slide_residual, &c, v_guess, 0.01, 1e-4, &step);
  out->v1 = v1 + step;
  out->p_c = c.p_c + c.dp_dv * step;   /* c holds the outputs at v1: carried to v1 + step */
  out->jet = c.jet + c.djet_dv * step;
  out->cavity1 = c.cavity1;
  out->dforce_de = c.dforce_de;
  out->dgdv = c.dgdv;
}

/* ---- one step of the whole valve -------------------------------------------------- */

/* The discovered terms (docs/physics.md 12, valve_discrepancy.c) at the step's start. Where a
 * term dissipates its slope is made implicit (linearly): on the spool rotation as a viscous
 * damping of the trapezoidal rule, on the slide in its Newton step, and for a chamber flow
 * Q(p) ~ Q(p0) + g (p - p0), g < 0, as an inflow plus the leak conductance -g joining G_l. */
static int discrepancy_at(const v2d_valve_params* p, const double* inputs, const v2d_valve_state* s,
                          v2d_discrepancy_output* out) {
  memset(out, 0, sizeof(*out));
  if (p->discrepancy == NULL) return 0;
  const v2d_bridge_params* bp = &p->bridge;
  v2d_discrepancy_input in = {
      p->valve_experiment ? inputs[1] : s->spool, p->valve_experiment ? 0.0 : s->w_spool,
      s->rotor, s->w_rotor, s->x, s->v, s->p_c, inputs[0],
      inputs[2] + s->emf[0], inputs[3] + s->emf[1], s->time,
      p->lead, bp->cos_beta, bp->h0, bp->r_d, p->Z};
  return v2d_discrepancy_eval(p->discrepancy, p->discrepancy_size, &in, out) < 0 ? 0 : 1;
}

void v2d_valve_step(const v2d_valve_params* p, double h, const double* inputs, v2d_valve_state* s) {
  v2d_bridge_params bridge = p->bridge;
  const v2d_bridge_params* bp = &bridge;
  v2d_slide_params sp = p->slide;
  sp.bp = bp;
  double area_l = M_PI * bp->R * bp->R;
  v2d_discrepancy_output dq;
  double rotor_torque = 0.0, spool_torque = 0.0, spool_slope = 0.0;
  sp.f_extra = sp.f_slope = sp.q_in = 0.0;
  if (discrepancy_at(p, inputs, s, &dq)) {
    rotor_torque = dq.port[V2D_PORT_ROTOR] - dq.port[V2D_PORT_COUPLING];
    spool_torque = dq.port[V2D_PORT_SPOOL] + dq.port[V2D_PORT_COUPLING];
    spool_slope = dq.slope[V2D_PORT_SPOOL] < 0.0 ? dq.slope[V2D_PORT_SPOOL] : 0.0;
    sp.f_extra = dq.port[V2D_PORT_SLIDE];
    sp.f_slope = dq.slope[V2D_PORT_SLIDE] < 0.0 ? dq.slope[V2D_PORT_SLIDE] : 0.0;
    double g = dq.slope[V2D_PORT_CHAMBER] < 0.0 ? dq.slope[V2D_PORT_CHAMBER] : 0.0;
    bridge.G_l -= g;
    sp.q_in = dq.port[V2D_PORT_CHAMBER] - g * s->p_c;
  }
  double theta_mid, w_rotor = 0.0, w_spool = 0.0;
  s->stepper_torque = 0.0;
  if (p->valve_experiment) {
    /* the spool's rotation is imposed (the rig takes every torque on it); the idle stepper
     * stays at rest */
    theta_mid = inputs[1];
  } else {
    v2d_rotation_params rot = p->rotation;
    const v2d_rotation_params* r = &rot;
    int n = p->substeps < 1 ? 1 : p->substeps;
    double currents[2 * V2D_MAX_SUBSTEPS];
    if (n > V2D_MAX_SUBSTEPS) {
      n = V2D_MAX_SUBSTEPS;
      s->unstable = 1;   /* flagged rather than guessed */
    }
    for (int k = 0; k < n; k++) {   /* voltage_drive: the back-EMF part, held over the step */
      currents[2 * k] = inputs[2 + 2 * k] + s->emf[0];
      currents[2 * k + 1] = inputs[3 + 2 * k] + s->emf[1];
    }
    /* flow_force's jets on the spool at the step's start: the error e(t) and the chamber
     * pressure of the last step */
    double t_jet = 0.0;
    if (bp->jet_coef != 0.0) {
      t_jet = -bp->R * p->sin_beta * v2d_jet_force(bp, p->lead * s->spool - s->x, s->p_c, NULL, NULL);
    }
    v2d_rotation_state rs = {s->rotor, s->spool, s->w_rotor, s->w_spool};
    if (n > 1) {
      rs.w_rotor = s->w_rotor_sub;
      rs.w_spool = s->w_spool_sub;
    }
    if (spool_slope != 0.0) {
      /* a dissipative discovered torque T(w0) + g (w - w0): its slope as the spool's damping */
      rot.B_s -= spool_slope;
      spool_torque -= spool_slope * rs.w_spool;
    }
    double mean[2];
    v2d_rotation_step(r, h, n, p->twist_armature, p->twist_psi, currents, rotor_torque,
                      t_jet + spool_torque, &rs, mean, &s->stepper_torque);
    w_rotor = mean[0];
    w_spool = mean[1];
    s->w_rotor_sub = rs.w_rotor;
    s->w_spool_sub = rs.w_spool;
    /* slip detection: the rotor more than half a tooth pitch from the field */
    double teeth = nearbyint(r->Z * (inputs[0] - s->rotor) / (2.0 * M_PI));
    if (teeth != s->tooth_offset) {
      s->slips += fabs(teeth - s->tooth_offset);
      s->tooth_offset = teeth;
    }
    if (p->emf_gain != 0.0 && p->tau_e > 0.0) {
      /* the back-EMF part of the currents to t + h, driven at the step's rotor speed and
       * mid-step angle: i' = -i/tau_e + g */
      double g[2], zero[2] = {0.0, 0.0}, next[2], avg[2];
      v2d_back_emf(p->emf_gain, r->Z, s->rotor + 0.5 * h * w_rotor, w_rotor, g);
      v2d_phase_currents(p->tau_e, h, zero, g, s->emf, next, avg);
      s->emf[0] = next[0];
      s->emf[1] = next[1];
    }
    theta_mid = s->spool + 0.5 * h * w_spool;
  }

  /* the slide's implicit step (section 3) */
  v2d_slide_result sr;
  double guess = s->v + s->slide_dv;
  if (s->slide_dgdv < 0.0) {
    /* the last step's solution carried to this step's inputs by its own linearisation: the
     * change of theta_mid, of x0 (by h v0) and of v0 (by the last change) */
    double change = s->slide_dforce_de * (p->lead * (theta_mid - s->slide_theta_mid) - h * s->v) -
                    sp.k_a * h * s->v + sp.mass / h * s->slide_dv;
    guess = s->v - change / s->slide_dgdv;
  }
  v2d_slide_step(&sp, h, theta_mid, s->x, s->v, s->p_c, s->cavity, guess, &sr);
  s->slide_dv = sr.v1 - s->v;
  s->slide_theta_mid = theta_mid;
  s->slide_dforce_de = sr.dforce_de;
  s->slide_dgdv = sr.dgdv;
  if (!sp.compressible) s->p_c = sr.p_c;
  if (sp.cavitation && !sp.compressible) s->cavity = sr.cavity1;
  s->jet = sr.jet;
  s->bridge_force = area_l * sr.p_c - 0.5 * area_l * bp->p_s;

  /* positions: MuJoCo's q_{n+1} = q_n + h v_{n+1} */
  s->w_rotor = w_rotor;
  s->w_spool = w_spool;
  s->v = sr.v1;
  s->rotor += h * w_rotor;
  s->spool += h * w_spool;
  s->x += h * sr.v1;

  if (sp.compressible) {
    /* the oil column's backward-Euler step with the new x, x' (and the cavity's) */
    double theta = p->valve_experiment ? inputs[1] : s->spool;
    double v0 = area_l * p->L_V, volume = area_l * (p->L_V + s->x);
    if (volume < 1e-3 * v0) volume = 1e-3 * v0;
    double e = p->lead * theta - s->x;
    if (sp.cavitation) {
      double next;
      s->p_c = v2d_chamber_pressure_step_cavitating(bp, e, s->v - sp.q_in / area_l, s->p_c, p->bulk_modulus, volume, h,
                                                    sp.p_v, s->cavity, &next);
      s->cavity = next;
    } else {
      s->p_c = v2d_chamber_pressure_step(bp, e, s->v - sp.q_in / area_l, s->p_c, p->bulk_modulus,
                                         volume, h);
    }
  }
  if (!isfinite(s->x) || !isfinite(s->rotor) || !isfinite(s->spool) || !isfinite(s->p_c)) {
    s->unstable = 1;
  }
}

/* ---- the continuous-time model (for ODE solvers) --------------------------------- */

void v2d_valve_rhs(const v2d_valve_params* p, double theta_m, const double y[6], double dydt[6]) {
  const v2d_rotation_params* r = &p->rotation;
  const v2d_bridge_params* bp = &p->bridge;
  double rotor = y[0], w_r = y[1], spool = y[2], w_s = y[3], x = y[4], v = y[5];
  double za = r->Z * theta_m;
  double t_e = v2d_stepper_torque(r->T_m, r->Z, cos(za), sin(za), rotor);
  if (r->T_d != 0.0) t_e -= r->T_d * sin(4.0 * r->Z * rotor);
  double twist = rotor - spool;
  double coupling = r->k_t * (r->half_play > 0.0 ? v2d_dead_zone(twist, r->half_play) : twist) +
                    r->c_t * (w_r - w_s);
  double fric = 0.0, slope;
  if (r->T_f != 0.0) fric += v2d_coulomb(r->T_f, w_s, 0.01, &slope);
  if (r->T_s != 0.0) fric += v2d_breakaway_friction(r->T_s, r->T_bf, r->w_s, w_s, &slope);
  double area_l = M_PI * bp->R * bp->R, e = p->lead * spool - x, k_c;
  double p_c = v2d_chamber_pressure(bp, e, v, 0.5 * bp->p_s, &k_c);
  double jet = bp->jet_coef != 0.0 ? v2d_jet_force(bp, e, p_c, NULL, NULL) : 0.0;
  double f_slide = area_l * p_c - 0.5 * area_l * bp->p_s - p->slide.k_a * x - p->slide.b_x * v +
                   bp->cos_beta * jet;
  if (p->slide.F_c != 0.0) f_slide += v2d_coulomb(p->slide.F_c, v, 1e-4, &slope);
  dydt[0] = w_r;
  dydt[1] = (t_e - r->B_r * w_r - coupling) / r->J_r;
  dydt[2] = w_s;
  dydt[3] = (coupling - r->B_s * w_s + fric - r->T_L - bp->R * p->sin_beta * jet) / r->J_s;
  dydt[4] = v;
  dydt[5] = f_slide / p->slide.mass;
}

/* ---- the drive's phase currents over hat windows --------------------------------- */

/* integral over [u0, u1] of the weight l(t) (linear, l0 = l(u0), slope beta) times
 * C + D exp(-(t - s)/tau) (D = 0: a constant) */
static double weighted_piece(double u0, double u1, double l0, double beta, double C, double D,
                             double s, double tau) {
  double du = u1 - u0;
  if (du <= 0.0) return 0.0;
  double l1 = l0 + beta * du;
  double out = C * 0.5 * du * (l0 + l1);
  if (D != 0.0) {
    double e0 = exp(-(u0 - s) / tau), m = expm1(-du / tau);   /* e1 = e0 (1 + m) */
    /* integral of l E = [-tau l E - tau^2 beta E]_{u0}^{u1} */
    out += D * e0 * (-tau * beta * du - tau * (l1 + tau * beta) * m);
  }
  return out;
}

typedef struct {
  double start, end;     /* the piece [start, end) */
  double C[3];           /* constant part (i_A, i_B, theta_m) */
  double D[2];           /* exponential part of the currents at start */
} hat_piece;

/* adds the hat-weighted integral of the piece over window [c - w, c + w] to acc[ncomp] */
static void hat_accumulate(const hat_piece* q, double c, double w, double tau, int ncomp,
                           int offset, double* acc) {
  double w2 = w * w;
  /* rising half [c - w, c]: l(t) = (t - c + w)/w^2 */
  double u0 = fmax(q->start, c - w), u1 = fmin(q->end, c);
  /* falling half [c, c + w]: l(t) = (c + w - t)/w^2 */
  double v0 = fmax(q->start, c), v1 = fmin(q->end, c + w);
  for (int k = 0; k < ncomp; k++) {
    double C = q->C[offset + k];
    double D = (offset + k < 2) ? q->D[offset + k] : 0.0;
    double sum = 0.0;
    if (u1 > u0) sum += weighted_piece(u0, u1, (u0 - c + w) / w2, 1.0 / w2, C, D, q->start, tau);
    if (v1 > v0) sum += weighted_piece(v0, v1, (c + w - v0) / w2, -1.0 / w2, C, D, q->start, tau);
    acc[k] += sum;
  }
}

static void hat_sweep(const hat_piece* pieces, int n, const double* centres, int nwindows,
                      double w, double tau, int ncomp, int offset, double* out) {
  int first = 0;
  for (int i = 0; i < nwindows; i++) {
    double c = centres[i], acc[3] = {0.0, 0.0, 0.0};
    while (first < n - 1 && pieces[first].end <= c - w) first++;
    for (int j = first; j < n && pieces[j].start < c + w; j++) {
      hat_accumulate(&pieces[j], c, w, tau, ncomp, offset, acc);
    }
    for (int k = 0; k < ncomp; k++) out[3 * i + offset + k] = acc[k];
  }
}

void v2d_phasor_hat_means(const double* bp, const double* angle, int npieces, int Z,
                          double tau_e, const double rest[2], const double* centres,
                          int nwindows, double w, double* out) {
  hat_piece* pieces = (hat_piece*)malloc((size_t)(npieces + 1) * sizeof(hat_piece));
  if (!pieces) return;
  /* the field as given (the first piece from -inf, the last to +inf): theta_m, and the
   * ideal drive's currents */
  for (int j = 0; j < npieces; j++) {
    hat_piece* q = &pieces[j];
    q->start = j == 0 ? -INFINITY : bp[j];
    q->end = j == npieces - 1 ? INFINITY : bp[j + 1];
    q->C[0] = cos(Z * angle[j]);
    q->C[1] = sin(Z * angle[j]);
    q->C[2] = angle[j];
    q->D[0] = q->D[1] = 0.0;
  }
  if (tau_e <= 0.0) {
    hat_sweep(pieces, npieces, centres, nwindows, w, 1.0, 3, 0, out);
    free(pieces);
    return;
  }
  hat_sweep(pieces, npieces, centres, nwindows, w, 1.0, 1, 2, out);
  /* the lagged currents: rest[] before t = 0, then i' = (i_cmd - i)/tau_e exactly */
  hat_piece* lag = (hat_piece*)malloc((size_t)(npieces + 1) * sizeof(hat_piece));
  if (!lag) {
    free(pieces);
    return;
  }
  int n = 0;
  double now[2] = {rest[0], rest[1]};
  lag[n++] = (hat_piece){-INFINITY, 0.0, {rest[0], rest[1], 0.0}, {0.0, 0.0}};
  for (int j = 0; j < npieces; j++) {
    double start = fmax(pieces[j].start, 0.0), end = pieces[j].end;
    if (!(end > start)) continue;
    hat_piece q = {start, end, {pieces[j].C[0], pieces[j].C[1], 0.0}, {0.0, 0.0}};
    for (int k = 0; k < 2; k++) {
      q.D[k] = now[k] - q.C[k];
      now[k] = isfinite(end) ? q.C[k] + q.D[k] * exp(-(end - start) / tau_e) : q.C[k];
    }
    lag[n++] = q;
  }
  hat_sweep(lag, n, centres, nwindows, w, tau_e, 2, 0, out);
  free(lag);
  free(pieces);
}
