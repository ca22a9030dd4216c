/* One integration step of the 2D digital servo valve (see valve_step.h). */
#include "valve_step.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>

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

/* the friction torque T(w) and its slope dT/dw */
static double friction_torque(const v2d_rotation_params* p, double w, double* slope) {
  double t = 0.0, s = 0.0, ds;
  if (p->T_f != 0.0) {
    t += v2d_coulomb(p->T_f, w, 0.01, &ds);   /* ds: -dT/dw */
    s -= ds;
  }
  if (p->T_s != 0.0) {
    t += v2d_breakaway_friction(p->T_s, p->T_bf, p->w_s, w, &ds);
    s -= ds;
  }
  if (slope) *slope = s;
  return t;
}

static double friction_work(const v2d_rotation_params* p, double w) {
  double W = 0.0;
  if (p->T_f != 0.0) W += v2d_coulomb_work(p->T_f, w, 0.01);
  if (p->T_s != 0.0) W += v2d_breakaway_friction_work(p->T_s, p->T_bf, p->w_s, w);
  return W;
}

/* smallest velocity scale of the frictions on: below a small fraction of it the
 * mean over [w0, w1] is taken at the midpoint (the difference of W would cancel) */
static double friction_scale(const v2d_rotation_params* p) {
  double s = INFINITY;
  if (p->T_f != 0.0) s = 0.01;
  if (p->T_s != 0.0 && p->w_s / 14.142135623730951 < s) s = p->w_s / 14.142135623730951;
  return s;
}

/* <T> over a ramp w0 -> w1 and its derivative in w1 */
static double friction_mean(const v2d_rotation_params* p, double w0, double w1,
                            double* dmean_dw1) {
  double d = w1 - w0;
  if (fabs(d) < 1e-4 * friction_scale(p)) {
    double slope, t = friction_torque(p, 0.5 * (w0 + w1), &slope);
    *dmean_dw1 = 0.5 * slope;
    return t;
  }
  double mean = (friction_work(p, w1) - friction_work(p, w0)) / d;
  *dmean_dw1 = (friction_torque(p, w1, NULL) - mean) / d;
  return mean;
}

/* the spool's substep equation S (w1 - w0) - <T>(w0, w1) = b, written decreasing */
typedef struct {
  const v2d_rotation_params* p;
  double S, b, w0;
} spool_friction_step;

static double spool_friction_residual(const void* vctx, double w1, double* dgdw) {
  const spool_friction_step* c = (const spool_friction_step*)vctx;
  double dmean, mean = friction_mean(c->p, c->w0, w1, &dmean);
  *dgdw = -(c->S - dmean);
  return -(c->S * (w1 - c->w0) - mean - c->b);
}

/* ---- the rotation chain ---------------------------------------------------------- */

static void rotation_substep(const v2d_rotation_params* p, double h, double armature,
                             double twist_damping, double i_a, double i_b,
                             double spool_torque, v2d_rotation_state* s,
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
  double f_r = t_e - spring - d_rr * s->w_rotor + c * s->w_spool;
  double f_s = spring - p->T_L + spool_torque - d_ss * s->w_spool + c * s->w_rotor;
  double a_rr = (p->J_r + armature) / h + 0.5 * d_rr;
  double a_ss = (p->J_s + armature) / h + 0.5 * d_ss;
  double a_rs = -armature / h - 0.5 * c;
  double dv_r, dv_s;
  if (has_friction(p)) {
    /* eliminate the rotor: S dv_s = b + <T>(w0, w0 + dv_s) */
    spool_friction_step e = {p, a_ss - a_rs * a_rs / a_rr, f_s - a_rs * f_r / a_rr, s->w_spool};
    double t0 = friction_torque(p, s->w_spool, NULL);
    double tmax = fabs(p->T_f) + fabs(p->T_s) + 1e-12;
    double w1 = v2d_solve_decreasing(spool_friction_residual, &e,
                                     s->w_spool + (e.b + t0) / e.S, tmax / e.S,
                                     1e-12 * (1.0 + fabs(s->w_spool)));
    dv_s = w1 - s->w_spool;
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
                       double spool_torque, v2d_rotation_state* s,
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
                     spool_torque, s, &t_e);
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
  double p_c, k_c;           /* p_c: guess in; outputs at the last evaluation */
  double cavity1, jet;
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
    p = v2d_cavitating_pressure(bp, e, v1, c->cavity0, c->h, sp->p_v, c->p_c,
                                &k_c, &k_x, &c->cavity1);
  } else {
    p = v2d_bridge_operating_point(bp, e, v1, c->p_c, &k_c, &k_x);
  }
  double s_fric = 0.0, f_fric = 0.0;
  if (sp->F_c != 0.0) f_fric = v2d_coulomb(sp->F_c, v1, 1e-4, &s_fric);
  c->p_c = p;
  c->k_c = k_c;
  double force = area_l * p - 0.5 * area_l * bp->p_s + c->f_spring - sp->b_x * v1 + f_fric;
  /* exact slope d/dv1 of (force - inertia): dp/dv1 = -(A_L + K_x h/2)/K_c */
  double dp_dv = -(area_l + 0.5 * c->h * k_x) / k_c;
  *dgdv = -(sp->mass / c->h + sp->b_x + area_l * (area_l + 0.5 * c->h * k_x) / k_c + s_fric);
  if (bp->jet_coef != 0.0) {
    /* flow_force, axial part cos(beta) (F_A - F_B), inside the implicit step */
    double dj_de, dj_dp;
    c->jet = v2d_jet_force(bp, e, p, &dj_de, &dj_dp);
    force += bp->cos_beta * c->jet;
    *dgdv += bp->cos_beta * (-0.5 * c->h * dj_de + dj_dp * dp_dv);
  }
  return force - sp->mass * (v1 - c->v0) / c->h;
}

void v2d_slide_step(const v2d_slide_params* p, double h, double theta_mid,
                    double x0, double v0, double p_guess, double cavity0,
                    double v_guess, v2d_slide_result* out) {
  slide_ctx c = {p, h, theta_mid, x0, v0, -p->k_a * x0, cavity0, p_guess, 0.0, 0.0, 0.0};
  if (!isfinite(v_guess)) v_guess = v0;
  /* Newton converges quadratically, so stopping when a step is below 1e-7 m/s leaves an
   * error far below that (x moves 2.5e-12 m a step at most: nothing measurable) */
  out->v1 = v2d_solve_decreasing(slide_residual, &c, v_guess, 0.01, 1e-7);
  out->p_c = c.p_c;                 /* c holds the outputs at v1 */
  out->jet = c.jet;
  out->cavity1 = c.cavity1;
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
