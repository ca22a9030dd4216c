/* The physics laws of the 2D digital servo valve (see valve_laws.h). */
#include "valve_laws.h"

#include <math.h>
#include <stddef.h>

static double clip(double v, double lo, double hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

double v2d_crescent_area(double h, double r_d) {
  h = clip(h, 0.0, 2.0 * r_d);
  double s = 2.0 * r_d * h - h * h;
  if (s < 0.0) s = 0.0;
  return r_d * r_d * acos(clip(1.0 - h / r_d, -1.0, 1.0)) - (r_d - h) * sqrt(s);
}

double v2d_crescent_chord(double h, double r_d) {
  if (h <= 0.0 || h >= 2.0 * r_d) return 0.0;
  return 2.0 * sqrt(2.0 * r_d * h - h * h);
}

void v2d_opening_heights(const v2d_bridge_params* p, double e,
                         double* h_a, double* h_b) {
  double de = e * p->cos_beta;
  *h_a = clip(p->h0 + de, 0.0, 2.0 * p->r_d);
  *h_b = clip(p->h0 - de, 0.0, 2.0 * p->r_d);
}

double v2d_orifice_flow(double C_d, double area, double dp, double rho) {
  double q = C_d * area * sqrt(2.0 * fabs(dp) / rho);
  return dp >= 0.0 ? q : -q;
}

/* d/d(dp) of the orifice flow: C_d A / (rho sqrt(2|dp|/rho)); the sqrt law has
 * an infinite slope at dp = 0, so the slope (used only by Newton and for the
 * implicit damping coefficient, never for the flow itself) is evaluated at
 * |dp| >= 1 Pa. */
static double orifice_slope(double C_d, double area, double dp, double rho) {
  double a = fabs(dp);
  if (a < 1.0) a = 1.0;
  return C_d * area / (rho * sqrt(2.0 * a / rho));
}

double v2d_crescent_perimeter(double h, double r_d) {
  h = clip(h, 0.0, 2.0 * r_d);
  return 2.0 * r_d * acos(clip(1.0 - h / r_d, -1.0, 1.0)) + v2d_crescent_chord(h, r_d);
}

/* One crescent under laminar_transition (docs/physics.md 6.2): the flow
 *   Q = C_d A sqrt(2/rho) dp / (dp^2 + p_cr^2)^(1/4),
 *   p_cr = (rho/2) (Re_c nu / (C_d D_H))^2,  D_H = 4 A(h) / P(h),
 * and its partial derivatives in dp and in the opening h (h clipped to
 * [0, 2 r_d]; the derivative in h is 0 at the clip ends). */
static double laminar_crescent_flow(const v2d_bridge_params* p, double h,
                                    double dp, double* dq_ddp, double* dq_dh) {
  double r = p->r_d;
  h = clip(h, 0.0, 2.0 * r);
  double area = v2d_crescent_area(h, r);
  if (area <= 0.0) {
    if (dq_ddp) *dq_ddp = 0.0;
    if (dq_dh) *dq_dh = 0.0;
    return 0.0;
  }
  double chord = v2d_crescent_chord(h, r);
  double perimeter = 2.0 * r * acos(clip(1.0 - h / r, -1.0, 1.0)) + chord;
  double d_h = 4.0 * area / perimeter;
  double c = p->Re_c * (p->mu / p->rho) / (p->C_d * d_h);
  double p_cr = 0.5 * p->rho * c * c;
  double k = p->C_d * sqrt(2.0 / p->rho);
  double s = dp * dp + p_cr * p_cr;
  double s14 = sqrt(sqrt(s));                   /* s^(1/4) */
  if (dq_ddp) *dq_ddp = k * area * (0.5 * dp * dp + p_cr * p_cr) / (s * s14);
  if (dq_dh) {
    *dq_dh = 0.0;
    if (h > 0.0 && h < 2.0 * r) {
      /* dP/dh = 2 (2 r_d - h) / sqrt(2 r_d h - h^2); dD_H/dh = 4 (c P - A dP/dh) / P^2;
       * dp_cr/dh = -2 p_cr / D_H dD_H/dh */
      double d_perimeter = 4.0 * (2.0 * r - h) / chord;
      double d_dh = 4.0 * (chord * perimeter - area * d_perimeter) / (perimeter * perimeter);
      double d_pcr = -2.0 * p_cr / d_h * d_dh;
      *dq_dh = k * dp * (chord / s14 - 0.5 * area * p_cr * d_pcr / (s * s14));
    }
  }
  return k * area * dp / s14;
}

double v2d_orifice_flow_laminar(double C_d, double area, double perimeter,
                                double dp, double rho, double mu, double Re_c) {
  if (area <= 0.0 || perimeter <= 0.0) return 0.0;
  double d_h = 4.0 * area / perimeter;
  double c = Re_c * (mu / rho) / (C_d * d_h);
  double p_cr = 0.5 * rho * c * c;
  return C_d * area * sqrt(2.0 / rho) * dp / sqrt(sqrt(dp * dp + p_cr * p_cr));
}

/* Q_A - Q_B - G_l p_c with laminar_transition, its derivative in p_c and the
 * flow gain d(Q_A - Q_B)/de at fixed p_c. */
static double laminar_net_inflow(const v2d_bridge_params* p, double e, double p_c,
                                 double* d_inflow_d_pc, double* flow_gain) {
  double h_a, h_b, sa, sb, ga, gb;
  v2d_opening_heights(p, e, &h_a, &h_b);
  double q_a = laminar_crescent_flow(p, h_a, p->p_s - p_c, &sa, &ga);
  double q_b = laminar_crescent_flow(p, h_b, p_c, &sb, &gb);
  if (d_inflow_d_pc) *d_inflow_d_pc = -sa - sb - p->G_l;
  /* dh_A/de = cos(beta), dh_B/de = -cos(beta); dQ/dh is 0 at the clip ends */
  if (flow_gain) *flow_gain = p->cos_beta * (ga + gb);
  return q_a - q_b - p->G_l * p_c;
}

double v2d_chamber_net_inflow(const v2d_bridge_params* p, double e, double p_c,
                              double* d_inflow_d_pc) {
  if (p->Re_c > 0.0) return laminar_net_inflow(p, e, p_c, d_inflow_d_pc, NULL);
  double h_a, h_b;
  v2d_opening_heights(p, e, &h_a, &h_b);
  double a_a = v2d_crescent_area(h_a, p->r_d);
  double a_b = v2d_crescent_area(h_b, p->r_d);
  double q_a = v2d_orifice_flow(p->C_d, a_a, p->p_s - p_c, p->rho);
  double q_b = v2d_orifice_flow(p->C_d, a_b, p_c, p->rho);
  if (d_inflow_d_pc) {
    *d_inflow_d_pc = -orifice_slope(p->C_d, a_a, p->p_s - p_c, p->rho)
                     - orifice_slope(p->C_d, a_b, p_c, p->rho) - p->G_l;
  }
  return q_a - q_b - p->G_l * p_c;
}

double v2d_chamber_flow_gain(const v2d_bridge_params* p, double e, double p_c) {
  if (p->Re_c > 0.0) {
    double k_x;
    laminar_net_inflow(p, e, p_c, NULL, &k_x);
    return k_x;
  }
  double h_a, h_b;
  v2d_opening_heights(p, e, &h_a, &h_b);
  double ca = v2d_crescent_chord(h_a, p->r_d), cb = v2d_crescent_chord(h_b, p->r_d);
  double qa = v2d_orifice_flow(p->C_d, ca, p->p_s - p_c, p->rho);
  double qb = v2d_orifice_flow(p->C_d, cb, p_c, p->rho);
  return p->cos_beta * (qa + qb);
}

/* Safeguarded Newton for a strictly decreasing scalar function f(p) = 0. */
double v2d_solve_decreasing_step(v2d_decreasing_fn f, const void* ctx, double guess,
                                 double scale, double tol, double* last_step) {
  double lo = -INFINITY, hi = INFINITY, d = 0.0;
  double x = guess, step = scale;
  *last_step = 0.0;
  for (int k = 0; k < 200; k++) {
    double fx = f(ctx, x, &d);
    if (fx == 0.0) {
      *last_step = 0.0;
      return x;
    }
    if (fx > 0.0) lo = x; else hi = x;
    double newton = (d < 0.0) ? x - fx / d : NAN;
    if (fabs(newton - x) <= tol) {         /* converged (also where the step is below the
                                              resolution of x, which the bracket would refuse) */
      *last_step = newton - x;
      return x;
    }
    double next = newton;
    if (!(next > lo && next < hi)) {
      if (isinf(lo) || isinf(hi)) {      /* grow the bracket */
        next = isinf(hi) ? x + step : x - step;
        step *= 2.0;
      } else {
        next = 0.5 * (lo + hi);            /* bisect */
      }
    }
    if (fabs(next - x) <= tol) return x;   /* x: the last point evaluated (bracket closed) */
    x = next;
  }
  return x;
}

double v2d_solve_decreasing(v2d_decreasing_fn f, const void* ctx, double guess,
                            double scale, double tol) {
  double last;
  return v2d_solve_decreasing_step(f, ctx, guess, scale, tol, &last);
}

typedef struct {
  const v2d_bridge_params* p;
  double e, target, k_h, p_now;
} chamber_ctx;

static double incompressible_residual(const void* vctx, double pc, double* d) {
  const chamber_ctx* c = (const chamber_ctx*)vctx;
  return v2d_chamber_net_inflow(c->p, c->e, pc, d) - c->target;
}

/* Closed form of the leak-free incompressible bridge. With a = C_d A_A
 * sqrt(2/rho), b = C_d A_B sqrt(2/rho), q = A_L x', continuity reads
 *   a sgn(p_s - p) sqrt|p_s - p| - b sgn(p) sqrt|p| = q.
 * For 0 <= p <= p_s put s = sqrt(p), r = sqrt(p_s - p): the line a r - b s = q
 * meets the circle r^2 + s^2 = p_s at
 *   s = (a sqrt((a^2 + b^2) p_s - q^2) - q b) / (a^2 + b^2).
 * Outside [0, p_s] (a fast spool drawing the chamber below tank or above
 * supply) one root of a quadratic in the same way. Returns 0 when it cannot
 * (both holes shut), leaving the iterative solver to it. */
static int leak_free_pressure(const v2d_bridge_params* p, double a_a,
                              double a_b, double q, double* pc) {
  double k = p->C_d * sqrt(2.0 / p->rho);
  double a = k * a_a, b = k * a_b, ps = p->p_s;
  double a2 = a * a, b2 = b * b;
  if (a2 + b2 <= 0.0) return 0;
  double q_at_0 = a * sqrt(ps);    /* flow demand met with p = 0 */
  double q_at_ps = -b * sqrt(ps);  /* ... with p = p_s */
  if (q <= q_at_0 && q >= q_at_ps) {
    double disc = (a2 + b2) * ps - q * q;
    double s = (a * sqrt(disc > 0.0 ? disc : 0.0) - q * b) / (a2 + b2);
    *pc = s * s;
    return 1;
  }
  if (q > q_at_0) {
    /* p < 0: a sqrt(ps + w) + b sqrt(w) = q with w = -p >= 0 */
    if (a2 == b2) {
      double w = (q * q - a2 * ps) * (q * q - a2 * ps) / (4.0 * a2 * q * q);
      *pc = -w;
      return 1;
    }
    /* sqrt(w) = y: a sqrt(ps + y^2) = q - b y -> (a2 - b2) y^2 + 2 q b y + a2 ps - q^2 = 0 */
    double A = a2 - b2, B = 2.0 * q * b, C = a2 * ps - q * q;
    double disc = B * B - 4.0 * A * C;
    if (disc < 0.0) return 0;
    double y1 = (-B + sqrt(disc)) / (2.0 * A), y2 = (-B - sqrt(disc)) / (2.0 * A);
    double y = -1.0;
    if (y1 >= 0.0 && q - b * y1 >= 0.0) y = y1;
    if (y2 >= 0.0 && q - b * y2 >= 0.0 && (y < 0.0 || y2 < y)) y = y2;
    if (y < 0.0) return 0;
    *pc = -y * y;
    return 1;
  }
  /* p > p_s: -a sqrt(w) - b sqrt(ps + w) = q with w = p - ps >= 0, q < 0 */
  double qq = -q;
  if (a2 == b2) {
    double w = (qq * qq - b2 * ps) * (qq * qq - b2 * ps) / (4.0 * b2 * qq * qq);
    *pc = ps + w;
    return 1;
  }
  double A = b2 - a2, B = 2.0 * qq * a, C = b2 * ps - qq * qq;
  double disc = B * B - 4.0 * A * C;
  if (disc < 0.0) return 0;
  double y1 = (-B + sqrt(disc)) / (2.0 * A), y2 = (-B - sqrt(disc)) / (2.0 * A);
  double y = -1.0;
  if (y1 >= 0.0 && qq - a * y1 >= 0.0) y = y1;
  if (y2 >= 0.0 && qq - a * y2 >= 0.0 && (y < 0.0 || y2 < y)) y = y2;
  if (y < 0.0) return 0;
  *pc = ps + y * y;
  return 1;
}

double v2d_bridge_operating_point(const v2d_bridge_params* p, double e,
                                  double spool_velocity, double p_guess,
                                  double* flow_pressure_coef, double* flow_gain) {
  if (p->G_l > 0.0 || p->Re_c > 0.0) {
    double kc, pc = v2d_chamber_pressure(p, e, spool_velocity, p_guess, &kc);
    *flow_pressure_coef = kc;
    *flow_gain = v2d_chamber_flow_gain(p, e, pc);
    return pc;
  }
  double r = p->r_d, de = e * p->cos_beta;
  double h_a = clip(p->h0 + de, 0.0, 2.0 * r), h_b = clip(p->h0 - de, 0.0, 2.0 * r);
  double s_a = 2.0 * r * h_a - h_a * h_a, s_b = 2.0 * r * h_b - h_b * h_b;
  double q_a = sqrt(s_a > 0.0 ? s_a : 0.0), q_b = sqrt(s_b > 0.0 ? s_b : 0.0);
  double a_a = r * r * acos(clip(1.0 - h_a / r, -1.0, 1.0)) - (r - h_a) * q_a;
  double a_b = r * r * acos(clip(1.0 - h_b / r, -1.0, 1.0)) - (r - h_b) * q_b;
  double area_l = M_PI * p->R * p->R, pc;
  if (!leak_free_pressure(p, a_a, a_b, area_l * spool_velocity, &pc)) {
    double kc;
    pc = v2d_chamber_pressure(p, e, spool_velocity, p_guess, &kc);
  }
  double k = p->C_d * sqrt(2.0 / p->rho);
  double ra = sqrt(fabs(p->p_s - pc)), rb = sqrt(fabs(pc));
  /* orifice slopes C_d A / sqrt(2 rho |dp|), evaluated at |dp| >= 1 Pa */
  *flow_pressure_coef = 0.5 * k * (a_a / (ra > 1.0 ? ra : 1.0) + a_b / (rb > 1.0 ? rb : 1.0));
  /* chords 2 q: d(Q_A - Q_B)/de = cos(beta) k (chord_A sgn sqrt|p_s - p| + chord_B sgn sqrt|p|) */
  *flow_gain = p->cos_beta * k * (2.0 * q_a * (pc <= p->p_s ? ra : -ra) + 2.0 * q_b * (pc >= 0.0 ? rb : -rb));
  return pc;
}

double v2d_chamber_pressure(const v2d_bridge_params* p, double e,
                            double spool_velocity, double p_guess,
                            double* flow_pressure_coef) {
  double area_l = M_PI * p->R * p->R;
  double q = area_l * spool_velocity;
  double h_a, h_b, pc;
  v2d_opening_heights(p, e, &h_a, &h_b);
  double a_a = v2d_crescent_area(h_a, p->r_d);
  double a_b = v2d_crescent_area(h_b, p->r_d);
  int closed = leak_free_pressure(p, a_a, a_b, q, &pc);
  if (!closed || p->G_l > 0.0 || p->Re_c > 0.0) {
    /* the turbulent leak-free root is a close guess for the laminar law too */
    chamber_ctx c = {p, e, q, 0.0, 0.0};
    pc = v2d_solve_decreasing(incompressible_residual, &c, closed ? pc : p_guess,
                              0.5 * p->p_s, 1e-12 * p->p_s);
  }
  if (flow_pressure_coef && p->Re_c > 0.0) {
    double d;
    laminar_net_inflow(p, e, pc, &d, NULL);
    *flow_pressure_coef = -d;
  } else if (flow_pressure_coef) {
    *flow_pressure_coef = orifice_slope(p->C_d, a_a, p->p_s - pc, p->rho) +
                          orifice_slope(p->C_d, a_b, pc, p->rho) + p->G_l;
  }
  return pc;
}

/* residual of backward Euler, written as a decreasing function of p1:
 *   k_h h (net(p1) - A_L v) - (p1 - p_now) */
static double compressible_residual(const void* vctx, double p1, double* d) {
  const chamber_ctx* c = (const chamber_ctx*)vctx;
  double dn;
  double r = c->k_h * (v2d_chamber_net_inflow(c->p, c->e, p1, &dn) - c->target)
             - (p1 - c->p_now);
  *d = c->k_h * dn - 1.0;
  return r;
}

double v2d_chamber_pressure_step(const v2d_bridge_params* p, double e,
                                 double spool_velocity, double p_now,
                                 double bulk_modulus, double volume, double h) {
  double area_l = M_PI * p->R * p->R;
  chamber_ctx c = {p, e, area_l * spool_velocity, h * bulk_modulus / volume,
                   p_now};
  return v2d_solve_decreasing(compressible_residual, &c, p_now, 0.5 * p->p_s,
                              1e-12 * p->p_s);
}

double v2d_cavitating_pressure(const v2d_bridge_params* p, double e,
                               double spool_velocity, double cavity_volume,
                               double h, double p_v, double p_guess,
                               double* flow_pressure_coef, double* flow_gain,
                               double* cavity_volume_next) {
  double area_l = M_PI * p->R * p->R;
  /* the cavity's volume V_cav0 is refilled first: demand q = A_L v + V_cav0/h */
  double v_eff = spool_velocity + cavity_volume / (h * area_l);
  double pc = v2d_bridge_operating_point(p, e, v_eff, p_guess, flow_pressure_coef,
                                         flow_gain);
  if (pc >= p_v) {
    *cavity_volume_next = 0.0;
    return pc;
  }
  double v1 = h * (area_l * v_eff - v2d_chamber_net_inflow(p, e, p_v, NULL));
  *cavity_volume_next = v1 > 0.0 ? v1 : 0.0;   /* > 0 but for rounding */
  *flow_pressure_coef = INFINITY;
  *flow_gain = v2d_chamber_flow_gain(p, e, p_v);
  return p_v;
}

double v2d_chamber_pressure_step_cavitating(const v2d_bridge_params* p, double e,
                                            double spool_velocity, double p_now,
                                            double bulk_modulus, double volume,
                                            double h, double p_v,
                                            double cavity_volume,
                                            double* cavity_volume_next) {
  double area_l = M_PI * p->R * p->R;
  /* (V_l/B) p' = net - A_L x' + V_cav', backward Euler, first with the cavity closed */
  chamber_ctx c = {p, e, area_l * spool_velocity + cavity_volume / h,
                   h * bulk_modulus / volume, p_now};
  double p1 = v2d_solve_decreasing(compressible_residual, &c, p_now, 0.5 * p->p_s,
                                   1e-12 * p->p_s);
  if (p1 >= p_v) {
    *cavity_volume_next = 0.0;
    return p1;
  }
  /* held at p_v: the cavity takes what the holes and the oil's compliance do not give */
  double net = v2d_chamber_net_inflow(p, e, p_v, NULL);
  double v1 = cavity_volume + h * (area_l * spool_velocity - net) +
              (p_v - p_now) * volume / bulk_modulus;
  *cavity_volume_next = v1 > 0.0 ? v1 : 0.0;
  return p_v;
}

double v2d_jet_force(const v2d_bridge_params* p, double e, double p_c,
                     double* d_de, double* d_dpc) {
  double h_a, h_b;
  v2d_opening_heights(p, e, &h_a, &h_b);
  double k = p->jet_coef, dp_a = p->p_s - p_c;
  double a_a = v2d_crescent_area(h_a, p->r_d), a_b = v2d_crescent_area(h_b, p->r_d);
  if (d_de) {
    /* dh_A/de = cos(beta), dh_B/de = -cos(beta) inside the clip range (chord 0 outside) */
    *d_de = k * p->cos_beta * (v2d_crescent_chord(h_a, p->r_d) * fabs(dp_a) +
                               v2d_crescent_chord(h_b, p->r_d) * fabs(p_c));
  }
  if (d_dpc) {
    *d_dpc = -k * (a_a * (dp_a >= 0.0 ? 1.0 : -1.0) + a_b * (p_c >= 0.0 ? 1.0 : -1.0));
  }
  return k * (a_a * fabs(dp_a) - a_b * fabs(p_c));
}

double v2d_stepper_torque(double T_m, int Z, double i_a, double i_b,
                          double rotor_angle) {
  double za = Z * rotor_angle;
  return T_m * (i_b * cos(za) - i_a * sin(za));
}

double v2d_coulomb(double F, double v, double v_scale, double* slope) {
  double t = tanh(v / v_scale);
  if (slope) *slope = F / v_scale * (1.0 - t * t);
  return -F * t;
}

double v2d_breakaway_friction(double T_s, double T_f, double w_s, double w,
                              double* slope) {
  static const double kCoulomb = 14.142135623730951;   /* 10 sqrt(2) */
  double u = w / w_s, g = exp(-u * u);
  double a = sqrt(2.0 * M_E) * (T_s - T_f);
  double t = tanh(kCoulomb * u);
  if (slope) *slope = (a * g * (1.0 - 2.0 * u * u) + T_f * kCoulomb * (1.0 - t * t)) / w_s;
  return -(a * g * u + T_f * t);
}

/* ln cosh(x) without overflow: |x| + log1p(exp(-2|x|)) - ln 2 */
static double log_cosh(double x) {
  double a = fabs(x);
  return a + log1p(exp(-2.0 * a)) - M_LN2;
}

double v2d_coulomb_work(double F, double w, double v_scale) {
  return -F * v_scale * log_cosh(w / v_scale);
}

double v2d_breakaway_friction_work(double T_s, double T_f, double w_s, double w) {
  static const double kCoulomb = 14.142135623730951;   /* 10 sqrt(2) */
  double u = w / w_s;
  return sqrt(2.0 * M_E) * (T_s - T_f) * 0.5 * w_s * exp(-u * u) -
         T_f * (w_s / kCoulomb) * log_cosh(kCoulomb * u);
}

double v2d_dead_zone(double phi, double a) {
  if (phi > a) return phi - a;
  if (phi < -a) return phi + a;
  return 0.0;
}

/* second antiderivative of dz(., a), zero on the dead band */
static double dead_zone_integral2(double phi, double a) {
  double d = v2d_dead_zone(phi, a);
  return d * d * d / 6.0;
}

double v2d_dead_zone_hat_correction(double phi0, double dphi, double a) {
  double d = fabs(dphi), lo = phi0 - d, hi = phi0 + d;
  int crosses = (lo < a && hi > a) || (lo < -a && hi > -a);
  if (!crosses) return 0.0;
  /* <f(phi0 + s d)>_hat = (F2(phi0 + d) - 2 F2(phi0) + F2(phi0 - d)) / d^2, F2'' = f */
  double mean = (dead_zone_integral2(hi, a) - 2.0 * dead_zone_integral2(phi0, a) +
                 dead_zone_integral2(lo, a)) / (d * d);
  return mean - v2d_dead_zone(phi0, a);
}

void v2d_clearance_geometry(double R, double delta, double mu, double l_land,
                            double* G, double* b_x, double* B_s) {
  double circumference = M_PI * 2.0 * R;
  *G = circumference * delta * delta * delta / (12.0 * mu * l_land);
  *b_x = mu * circumference * l_land / delta;
  *B_s = *b_x * R * R;
}

void v2d_phase_currents(double tau_e, double h, const double i_cmd[2],
                        const double emf[2], const double i_now[2],
                        double i_next[2], double i_mean[2]) {
  if (tau_e <= 0.0) {             /* ideal current drive */
    for (int k = 0; k < 2; k++) i_next[k] = i_mean[k] = i_cmd[k];
    return;
  }
  double a = exp(-h / tau_e);
  double w = tau_e / h * (1.0 - a);   /* mean of exp(-s/tau_e) over the step */
  for (int k = 0; k < 2; k++) {
    double base = i_cmd[k] + tau_e * emf[k];
    i_next[k] = base + (i_now[k] - base) * a;
    i_mean[k] = base + (i_now[k] - base) * w;
  }
}

void v2d_back_emf(double emf_gain, int Z, double rotor_angle,
                  double rotor_velocity, double g[2]) {
  double za = Z * rotor_angle, k = emf_gain * rotor_velocity;
  g[0] = k * sin(za);
  g[1] = -k * cos(za);
}
