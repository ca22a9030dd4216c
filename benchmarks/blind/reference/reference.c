/* reference.c: a second independent implementation of docs/physics.md (sections 2-4,
 * 6 and 7) in C, for the rig-like blind benchmark (benchmarks/blind/generate_rig.py).
 *
 * Written from docs/physics.md alone (not from sim/native/ or tests/oracle.py), called
 * through ctypes by reference.py. It integrates the valve with an L-stable singly
 * diagonally implicit Runge-Kutta method of order 4 with an embedded order-3 error
 * estimate (Hairer & Wanner, Solving ODEs II, Table IV.6.5, "SDIRK4"; error estimate
 * filtered through (I - h*gamma*J)^-1 as they recommend for stiff problems), adaptive
 * steps at a tight tolerance, a finite-difference Jacobian and simplified Newton
 * iterations. The 2 us hydraulic mode, the regularised frictions and fast phase currents
 * are stiff: the method is L-stable, so they cost accuracy control only. Steps end
 * exactly at every PWM edge, every controller sample, every breakpoint of an imposed
 * input and every output time (a one-step method restarts there for free); the vapour
 * cavity's opening and closing are located as events (a change of the pressure law).
 *
 * Beyond the model of record, the same code carries what the benchmark needs to be a
 * rig rather than the model: terms outside the effect vocabulary ("out of vocabulary",
 * each at its port) and model-form errors (an anti-alias filter on both sensors, PWM
 * edge latency and duty quantisation, a little unmodelled damping). All are zero by
 * default, and with all of them zero the model is docs/physics.md exactly.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Every field is a double, one per line: reference.py reads this block to build its
 * ctypes Structure (the names are the docs/physics.md names where there is one). */
typedef struct {
    /* BEGIN FIELDS */
    double R;            /* spool land radius [m] (section 5) */
    double r_d;          /* hole radius [m] */
    double L_V;          /* chamber depth [m] */
    double p_s;          /* supply pressure [Pa] (supply_pressure replaces it) */
    double beta;         /* groove pitch angle [rad] */
    double h0;           /* crescent overlap at the null [m] */
    double delta;        /* radial clearance [m] */
    double N_0;          /* steps to full stroke */
    double dtheta;       /* step length [rad] */
    double T_m;          /* holding torque [N m] */
    double Z;            /* rotor teeth */
    double J_g;          /* rotor + spool inertia [kg m^2] */
    double T;            /* controller sample period [s] */
    double theta_v;      /* largest command increment per sample [rad] */
    double C_d;          /* discharge coefficient */
    double rho;          /* oil density [kg/m^3] */
    double mu;           /* oil viscosity [Pa s] */
    double bulk_modulus; /* [Pa] */
    double m_s;          /* spool mass [kg] */
    double J_s;          /* spool inertia [kg m^2] */
    double k_t;          /* coupling stiffness [N m/rad] (coupling_compliance replaces it) */
    double c_t;          /* coupling damping [N m s/rad] */
    double k_a;          /* axial centring spring [N/m] */
    double b_x;          /* axial viscous damping [N s/m] */
    double B_r;          /* rotor viscous damping [N m s/rad] */
    double B_s;          /* spool rotary viscous damping [N m s/rad] */
    double T_f;          /* rotary_friction [N m] */
    double T_L;          /* load_torque [N m] */
    double T_d;          /* detent_torque [N m] */
    double tau_e;        /* coil_lag [s] (0: off) */
    double G_l;          /* clearance_leakage [m^3/(s Pa)] */
    double compressible; /* oil_compressibility on (1) or off (0) */
    double F_c;          /* spool_friction [N] */
    double flow_force;   /* flow_force on (1) */
    double phi_j;        /* flow_force jet angle [rad] */
    double k_f;          /* flow_force scale */
    double Re_c;         /* laminar_transition critical Reynolds number (0: off) */
    double l_land;       /* clearance_geometry sealing length [m] (0: off) */
    double voltage_drive;/* voltage_drive on (1) */
    double R_ph;         /* phase resistance [ohm] */
    double L_ph;         /* phase inductance [H] */
    double K_b;          /* back-EMF constant [V s/rad] */
    double K_e;          /* driver current-feedback gain */
    double breakaway;    /* breakaway_friction on (1) */
    double T_s;          /* breakaway torque [N m] */
    double T_fb;         /* breakaway_friction's Coulomb torque [N m] */
    double w_s;          /* Stribeck velocity [rad/s] */
    double b_l;          /* coupling_backlash total width [rad] */
    double f_x;          /* sensor_lowpass corner of x [Hz] (0: off) */
    double f_theta;      /* sensor_lowpass corner of theta [Hz] (0: off) */
    double cavitation;   /* cavitation on (1) */
    double p_v;          /* vapour pressure [Pa] */
    double oov_T2;       /* OOV rotor: T_2*sin(2*Z*(theta_m - theta_r)) added to the field torque [N m] */
    double oov_drag;     /* OOV spool rotation: -c*theta'*|theta'| [N m s^2/rad^2] */
    double oov_F_vib;    /* OOV slide: F_vib*sin(2*pi*f_vib*t + ph_vib) [N] (body vibration) */
    double oov_f_vib;    /* [Hz] */
    double oov_ph_vib;   /* [rad] */
    double oov_R_sup;    /* OOV supply line: p_s,eff = p_s - R_sup*Q_A [Pa s/m^3] */
    double oov_thrust;   /* OOV coupling: axial thrust kappa*T_spring on the slide [1/m] */
    double oov_w_sat;    /* OOV rotor: the driver saturates, the field torque falls as 1/(1 + |theta_r'|/w_sat) [rad/s] (0: off) */
    double oov_F_bind;   /* OOV slide: a spool binding at its stroke ends, -F_bind*(x/x_full)^2*tanh(x'/1e-4) [N] */
    double oov_T_cf;     /* OOV coupling: Coulomb friction in the coupling joint, T_cf*tanh((theta_r' - theta')/0.01) [N m] */
    double oov_phi_soft; /* OOV coupling: a soft centre (elastomer spider): stiffness soft_ratio*k_t for |phi| < phi_soft [rad] */
    double oov_soft_ratio; /* [-] */
    double oov_ripple;   /* OOV supply ripple: p_s*(1 + eps*sin(2*pi*f*t + ph)) [-] */
    double oov_f_rip;    /* [Hz] */
    double oov_ph_rip;   /* [rad] */
    double mf_f_aa;      /* model form: 2nd-order Butterworth anti-alias corner on both sensors [Hz] (0: off) */
    double mf_pwm_delay; /* model form: the field schedule is late by this [s] */
    double mf_pwm_quantum; /* model form: PWM duty quantised to this fraction of T (0: exact) */
    double mf_B_s;       /* model form: extra spool rotary damping [N m s/rad] */
    double mf_b_x;       /* model form: extra axial damping [N s/m] */
    double rtol;         /* relative tolerance */
    double atol_frac;    /* absolute tolerance as a fraction of each state's scale times rtol */
    double preroll;      /* [s] integrate from t = -preroll at the rest command before t = 0 */
    double smooth;       /* controller mode: 1 smooth, 0 pwm */
    double h_max;        /* largest step [s] */
    /* END FIELDS */
} RefParams;

#define NMAX 20
#define PI 3.14159265358979323846
#define FRICTION_SPEED_RAD_S 0.01   /* rotary_friction regularisation (6.1) */
#define FRICTION_SPEED_M_S 1e-4     /* spool_friction regularisation (6.1) */

/* ---------------------------------------------------------------- the model ---- */
typedef struct {
    RefParams p;
    int digital;
    /* derived */
    double lead, cosb, sinb, A_L, A_R, V0, J_r, G_leak, b_x, B_s, tau_e, emf, flow_k, b_half;
    int currents;      /* 0 ideal, 1 coil_lag, 2 voltage_drive */
    int closed_form;   /* turbulent, no leak, no droop: the pressure in closed form */
    /* state layout (-1: absent) */
    int n, iTR, iWR, iTH, iW, iX, iV, iPC, iIA, iIB, iVC, iYT, iYX, iAT, iAX;
    double scale[NMAX];
    /* the imposed spool angle (valve experiment): components of 6 doubles */
    const double *comp; int ncomp;
    double rest_theta;
    /* the controller */
    const double *theta_c; int nk;     /* rate-limited command per sample, k = 0..nk-1 */
    double theta_c0;
    /* the current segment */
    double theta_m, seg_a, seg_b;
    int cavity;
    /* diagnostics */
    long nrhs, nsteps, nreject, njac;
    double max_slip;   /* max |Z (theta_m - theta_r)| / pi */
    char msg[256];
} Model;

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }
static double sgn_sqrt(double v) { return v >= 0 ? sqrt(v) : -sqrt(-v); }

/* crescent of a hole of radius r overlapped to height h (section 3) */
static double seg_area(double h, double r) {
    h = clampd(h, 0.0, 2.0 * r);
    return r * r * acos(clampd(1.0 - h / r, -1.0, 1.0)) - (r - h) * sqrt(fmax(2.0 * r * h - h * h, 0.0));
}
static double seg_perimeter(double h, double r) {
    h = clampd(h, 0.0, 2.0 * r);
    return 2.0 * r * acos(clampd(1.0 - h / r, -1.0, 1.0)) + 2.0 * sqrt(fmax(2.0 * r * h - h * h, 0.0));
}

/* an orifice: Q = k*dp/(dp^2 + p_cr^2)^(1/4), turbulent when p_cr = 0 (section 3, 6.2) */
typedef struct { double k, p_cr, area; } Orifice;

static Orifice orifice(const Model *m, double h) {
    Orifice o;
    o.area = seg_area(h, m->p.r_d);
    o.k = m->p.C_d * o.area * sqrt(2.0 / m->p.rho);
    o.p_cr = 0.0;
    if (m->p.Re_c > 0.0 && o.area > 0.0) {
        double d_h = 4.0 * o.area / seg_perimeter(h, m->p.r_d);
        double v = m->p.Re_c * (m->p.mu / m->p.rho) / (m->p.C_d * d_h);
        o.p_cr = 0.5 * m->p.rho * v * v;
    }
    return o;
}
static double orifice_q(Orifice o, double dp) {
    if (o.p_cr == 0.0) return o.k * sgn_sqrt(dp);
    return o.k * dp / pow(dp * dp + o.p_cr * o.p_cr, 0.25);
}

/* supply pressure at the valve at time t (OOV ripple) */
static double supply_at(const Model *m, double t) {
    double ps = m->p.p_s;
    if (m->p.oov_ripple != 0.0) ps *= 1.0 + m->p.oov_ripple * sin(2 * PI * m->p.oov_f_rip * t + m->p.oov_ph_rip);
    return ps;
}

/* the flow through A with the supply line's droop p_s,eff = ps - R_sup*Q_A (OOV), turbulent */
static double droop_flow_a(double k, double R, double ps, double p) {
    if (k <= 0.0) return 0.0;
    double k2 = k * k;
    if (ps >= p) return 0.5 * (-k2 * R + sqrt(k2 * k2 * R * R + 4.0 * k2 * (ps - p)));
    return 0.5 * (k2 * R - sqrt(k2 * k2 * R * R + 4.0 * k2 * (p - ps)));
}

typedef struct { Orifice a, b; double ps; } Bridge;

static Bridge bridge(const Model *m, double e, double t) {
    Bridge br;
    double de = e * m->cosb;
    br.a = orifice(m, m->p.h0 + de);
    br.b = orifice(m, m->p.h0 - de);
    br.ps = supply_at(m, t);
    return br;
}
static double flow_a(const Model *m, const Bridge *br, double p) {
    if (m->p.oov_R_sup > 0.0) return droop_flow_a(br->a.k, m->p.oov_R_sup, br->ps, p);
    return orifice_q(br->a, br->ps - p);
}
/* Q_A - Q_B - Q_leak */
static double net_inflow(const Model *m, const Bridge *br, double p) {
    return flow_a(m, br, p) - orifice_q(br->b, p) - m->G_leak * p;
}
static double supply_eff(const Model *m, const Bridge *br, double p) {
    return m->p.oov_R_sup > 0.0 ? br->ps - m->p.oov_R_sup * flow_a(m, br, p) : br->ps;
}

/* Brent's root of a decreasing function f(p) - q on a bracket found by expansion */
static double pressure_root(Model *m, const Bridge *br, double q) {
    double ps = br->ps, lo = 0.0, hi = ps, span = ps;
    double flo = net_inflow(m, br, lo) - q, fhi = net_inflow(m, br, hi) - q;
    int guard = 0;
    while (flo < 0.0 && guard++ < 200) { hi = lo; fhi = flo; lo -= span; span *= 2.0; flo = net_inflow(m, br, lo) - q; }
    span = ps; guard = 0;
    while (fhi > 0.0 && guard++ < 200) { lo = hi; flo = fhi; hi += span; span *= 2.0; fhi = net_inflow(m, br, hi) - q; }
    if (flo == 0.0) return lo;
    if (fhi == 0.0) return hi;
    /* Brent (zeroin) */
    double a = lo, b = hi, fa = flo, fb = fhi, c = a, fc = fa, d = b - a, e2 = d;
    for (int it = 0; it < 200; it++) {
        if ((fb > 0 && fc > 0) || (fb < 0 && fc < 0)) { c = a; fc = fa; d = b - a; e2 = d; }
        if (fabs(fc) < fabs(fb)) { a = b; b = c; c = a; fa = fb; fb = fc; fc = fa; }
        double tol = 4.0 * 2.2e-16 * fabs(b) + 1e-12 * ps * 1e-3, xm = 0.5 * (c - b);
        if (fabs(xm) <= tol || fb == 0.0) return b;
        if (fabs(e2) >= tol && fabs(fa) > fabs(fb)) {
            double s = fb / fa, pp, qq, r;
            if (a == c) { pp = 2.0 * xm * s; qq = 1.0 - s; }
            else { qq = fa / fc; r = fb / fc; pp = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0)); qq = (qq - 1.0) * (r - 1.0) * (s - 1.0); }
            if (pp > 0) qq = -qq; else pp = -pp;
            if (2.0 * pp < fmin(3.0 * xm * qq - fabs(tol * qq), fabs(e2 * qq))) { e2 = d; d = pp / qq; }
            else { d = xm; e2 = d; }
        } else { d = xm; e2 = d; }
        a = b; fa = fb;
        b += fabs(d) > tol ? d : (xm > 0 ? tol : -tol);
        fb = net_inflow(m, br, b) - q;
    }
    return b;
}

/* the incompressible chamber pressure: continuity A_L x' = Q_A - Q_B - Q_leak (section 3) */
static double continuity_pressure(Model *m, const Bridge *br, double q) {
    if (m->closed_form) {
        double a = br->a.k, b = br->b.k, ps = br->ps;
        double top = a * sqrt(ps), bottom = -b * sqrt(ps);
        if (q <= top && q >= bottom && a + b > 0.0) {
            double s2 = a * a + b * b;
            double s = (a * sqrt(fmax(s2 * ps - q * q, 0.0)) - q * b) / s2;
            return s * s;
        }
    }
    return pressure_root(m, br, q);
}

/* flow force (6.2): (F_x, T_theta) */
static void flow_force(const Model *m, const Bridge *br, double p, double *fx, double *tq) {
    if (m->flow_k == 0.0) { *fx = 0.0; *tq = 0.0; return; }
    double f_a = m->flow_k * br->a.area * fabs(supply_eff(m, br, p) - p);
    double f_b = m->flow_k * br->b.area * fabs(p);
    *fx = m->cosb * (f_a - f_b);
    *tq = -m->p.R * m->sinb * (f_a - f_b);
}

static double dead_zone(double phi, double a) { return phi > a ? phi - a : (phi < -a ? phi + a : 0.0); }

/* the coupling's spring torque: k_t dz(phi, b_l/2) (6.2), with the OOV soft centre */
static double spring_torque(const Model *m, double phi) {
    double d = dead_zone(phi, m->b_half), a = m->p.oov_phi_soft;
    if (a <= 0.0) return m->p.k_t * d;
    double r = m->p.oov_soft_ratio;
    if (fabs(d) <= a) return r * m->p.k_t * d;
    return m->p.k_t * (d > 0 ? r * a + (d - a) : -r * a + (d + a));
}

static double spool_friction_torque(const Model *m, double w) {
    double tq = 0.0;
    if (m->p.T_f != 0.0) tq -= m->p.T_f * tanh(w / FRICTION_SPEED_RAD_S);
    if (m->p.breakaway > 0.0) {
        double r = w / m->p.w_s;
        tq -= sqrt(2.0 * exp(1.0)) * (m->p.T_s - m->p.T_fb) * exp(-r * r) * r + m->p.T_fb * tanh(10.0 * sqrt(2.0) * r);
    }
    if (m->p.oov_drag != 0.0) tq -= m->p.oov_drag * w * fabs(w);
    return tq;
}

/* the imposed spool angle of a valve experiment */
static double imposed(const Model *m, double t) {
    if (t < 0.0) return m->rest_theta;
    double th = 0.0;
    for (int i = 0; i < m->ncomp; i++) {
        const double *c = m->comp + 6 * i;
        int type = (int)c[0];
        double a = c[1], t0 = c[4], t1 = c[5];
        if (type == 0) { if (t >= t0 && t < t1) th += a; }
        else if (type == 1) { if (t >= t0 && t < t1) th += a * sin(2 * PI * c[2] * (t - t0) + c[3]); }
        else if (type == 2) {
            if (t >= t0 && t < t1) { double tau = t - t0, k = (c[3] - c[2]) / (t1 - t0); th += a * sin(2 * PI * (c[2] * tau + 0.5 * k * tau * tau)); }
        }
        else if (type == 3) { if (t >= t0) th += a; }
        else if (type == 4) { th += a * clampd((t - t0) / (t1 - t0), 0.0, 1.0); }
    }
    return th;
}
/* inside the current segment: a jump at either end belongs to the neighbouring segment */
static double imposed_in_segment(const Model *m, double t) {
    double a = m->seg_a, b = m->seg_b;
    double guard = fmax(1e-12 * (b - a), 1e-15 * fmax(1.0, fmax(fabs(a), fabs(b))));
    if (b - a <= 2.0 * guard) return imposed(m, 0.5 * (a + b));
    return imposed(m, clampd(t, a + guard, b - guard));
}

/* ---------------------------------------------------------- right-hand side ---- */
static void rhs(Model *m, double t, const double *y, double *dy) {
    m->nrhs++;
    const RefParams *P = &m->p;
    memset(dy, 0, sizeof(double) * m->n);
    double x = y[m->iX], v = y[m->iV];
    double th = m->digital ? y[m->iTH] : imposed_in_segment(m, t);
    double e = m->lead * th - x;
    Bridge br = bridge(m, e, t);
    double p;
    if (m->cavity) p = P->p_v;
    else if (m->iPC >= 0) p = y[m->iPC];
    else p = continuity_pressure(m, &br, m->A_L * v);
    double ps_eff = supply_eff(m, &br, p);
    double fx, tflow;
    flow_force(m, &br, p, &fx, &tflow);
    double t_spring = 0.0;
    if (m->digital) t_spring = spring_torque(m, y[m->iTR] - th);
    double slide = m->A_L * p - m->A_R * ps_eff - P->k_a * x - (m->b_x + P->mf_b_x) * v
                   - P->F_c * tanh(v / FRICTION_SPEED_M_S) + fx + P->oov_thrust * t_spring;
    if (P->oov_F_vib != 0.0) slide += P->oov_F_vib * sin(2 * PI * P->oov_f_vib * t + P->oov_ph_vib);
    if (P->oov_F_bind != 0.0) {
        double xr = x / (m->lead * P->N_0 * P->dtheta);
        slide -= P->oov_F_bind * xr * xr * tanh(v / FRICTION_SPEED_M_S);
    }
    dy[m->iX] = v;
    dy[m->iV] = slide / P->m_s;
    if (m->cavity || m->iPC >= 0 || m->iVC >= 0) {
        double inflow = net_inflow(m, &br, p);
        if (m->cavity) dy[m->iVC] = m->A_L * v - inflow;
        else if (m->iPC >= 0) {
            double vol = fmax(m->V0 + m->A_L * x, 1e-3 * m->V0);
            dy[m->iPC] = P->bulk_modulus / vol * (inflow - m->A_L * v);
        }
    }
    if (m->digital) {
        double thr = y[m->iTR], wr = y[m->iWR], w = y[m->iW], Z = P->Z, tm = m->theta_m;
        double te;
        if (m->currents) {
            double ia = y[m->iIA], ib = y[m->iIB];
            te = P->T_m * (ib * cos(Z * thr) - ia * sin(Z * thr));
            dy[m->iIA] = (cos(Z * tm) - ia) / m->tau_e + m->emf * wr * sin(Z * thr);
            dy[m->iIB] = (sin(Z * tm) - ib) / m->tau_e - m->emf * wr * cos(Z * thr);
        } else te = P->T_m * sin(Z * (tm - thr));
        if (P->oov_T2 != 0.0) te += P->oov_T2 * sin(2.0 * Z * (tm - thr));
        if (P->oov_w_sat > 0.0) te /= 1.0 + fabs(wr) / P->oov_w_sat;
        double coupling = t_spring + P->c_t * (wr - w);
        if (P->oov_T_cf != 0.0) coupling += P->oov_T_cf * tanh((wr - w) / FRICTION_SPEED_RAD_S);
        dy[m->iTR] = wr;
        dy[m->iWR] = (te - P->B_r * wr - coupling - P->T_d * sin(4.0 * Z * thr)) / m->J_r;
        dy[m->iTH] = w;
        dy[m->iW] = (coupling - (m->B_s + P->mf_B_s) * w + spool_friction_torque(m, w) - P->T_L + tflow) / P->J_s;
    }
    /* sensors: first-order low-pass (6.2), then the model-form anti-alias filter */
    double wa = 2 * PI * P->mf_f_aa;
    double sens[2] = {th, x};
    int iy[2] = {m->iYT, m->iYX}, ia[2] = {m->iAT, m->iAX};
    double f[2] = {P->f_theta, P->f_x};
    for (int s = 0; s < 2; s++) {
        double u = sens[s];
        if (iy[s] >= 0) { dy[iy[s]] = 2 * PI * f[s] * (u - y[iy[s]]); u = y[iy[s]]; }
        if (ia[s] >= 0) { dy[ia[s]] = y[ia[s] + 1]; dy[ia[s] + 1] = wa * wa * (u - y[ia[s]]) - sqrt(2.0) * wa * y[ia[s] + 1]; }
    }
}

/* the chamber pressure of a state (for outputs and events) */
static double state_pressure(Model *m, double t, const double *y) {
    if (m->cavity) return m->p.p_v;
    if (m->iPC >= 0) return y[m->iPC];
    double th = m->digital ? y[m->iTH] : imposed_in_segment(m, t);
    Bridge br = bridge(m, m->lead * th - y[m->iX], t);
    return continuity_pressure(m, &br, m->A_L * y[m->iV]);
}

/* ------------------------------------------------------------- linear algebra ---- */
static int lu_factor(double *a, int n, int *piv) {
    for (int k = 0; k < n; k++) {
        int p = k; double best = fabs(a[k * n + k]);
        for (int i = k + 1; i < n; i++) if (fabs(a[i * n + k]) > best) { best = fabs(a[i * n + k]); p = i; }
        if (best == 0.0) return -1;
        piv[k] = p;
        if (p != k) for (int j = 0; j < n; j++) { double tmp = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = tmp; }
        for (int i = k + 1; i < n; i++) {
            double f = a[i * n + k] / a[k * n + k];
            a[i * n + k] = f;
            for (int j = k + 1; j < n; j++) a[i * n + j] -= f * a[k * n + j];
        }
    }
    return 0;
}
static void lu_solve(const double *a, int n, const int *piv, double *b) {
    for (int k = 0; k < n; k++) { int p = piv[k]; if (p != k) { double tmp = b[k]; b[k] = b[p]; b[p] = tmp; } }
    for (int i = 0; i < n; i++) for (int j = 0; j < i; j++) b[i] -= a[i * n + j] * b[j];
    for (int i = n - 1; i >= 0; i--) { for (int j = i + 1; j < n; j++) b[i] -= a[i * n + j] * b[j]; b[i] /= a[i * n + i]; }
}

/* ---------------------------------------------------------------- SDIRK4 ---- */
static const double GAM = 0.25;
static const double A_[5][5] = {
    {0.25, 0, 0, 0, 0},
    {0.5, 0.25, 0, 0, 0},
    {17.0 / 50, -1.0 / 25, 0.25, 0, 0},
    {371.0 / 1360, -137.0 / 2720, 15.0 / 544, 0.25, 0},
    {25.0 / 24, -49.0 / 48, 125.0 / 16, -85.0 / 12, 0.25}};
static const double C_[5] = {0.25, 0.75, 11.0 / 20, 0.5, 1.0};
static const double E_[5] = {25.0 / 24 - 59.0 / 48, -49.0 / 48 + 17.0 / 96, 125.0 / 16 - 225.0 / 32, 0.0, 0.25};  /* b - b_hat */

typedef struct {
    double J[NMAX * NMAX], LU[NMAX * NMAX];
    int piv[NMAX];
    double h_lu;      /* h of the factorisation (0: none) */
    int jac_fresh;    /* J evaluated at the current point */
    int have_jac;
    double h;         /* next step */
} Solver;

static void jacobian(Model *m, Solver *s, double t, const double *y) {
    double f0[NMAX], f1[NMAX], yy[NMAX];
    int n = m->n;
    rhs(m, t, y, f0);
    memcpy(yy, y, sizeof(double) * n);
    for (int j = 0; j < n; j++) {
        double d = 1.5e-8 * fmax(fabs(y[j]), m->scale[j]);
        yy[j] = y[j] + d;
        rhs(m, t, yy, f1);
        yy[j] = y[j];
        for (int i = 0; i < n; i++) s->J[i * n + j] = (f1[i] - f0[i]) / d;
    }
    s->have_jac = 1; s->jac_fresh = 1; s->h_lu = 0.0; m->njac++;
}

static int factor(Model *m, Solver *s, double h) {
    int n = m->n;
    for (int i = 0; i < n; i++) for (int j = 0; j < n; j++) s->LU[i * n + j] = (i == j ? 1.0 : 0.0) - h * GAM * s->J[i * n + j];
    if (lu_factor(s->LU, n, s->piv)) return -1;
    s->h_lu = h;
    return 0;
}

static double wnorm(const Model *m, const double *v, const double *y0, const double *y1) {
    double sum = 0.0;
    for (int i = 0; i < m->n; i++) {
        double sc = m->p.atol_frac * m->p.rtol * m->scale[i] + m->p.rtol * fmax(fabs(y0[i]), fabs(y1[i]));
        double r = v[i] / sc;
        sum += r * r;
    }
    return sqrt(sum / m->n);
}

/* one SDIRK4 step of size h from (t, y0): y1, and the scaled error; returns 0 ok,
 * 1 Newton failure */
static int sdirk_step(Model *m, Solver *s, double t, const double *y0, double h, double *y1, double *err_norm) {
    int n = m->n;
    double k[5][NMAX], Y[NMAX], base[NMAX], r[NMAX], f[NMAX];
    if (s->h_lu != h && factor(m, s, h)) return 1;
    for (int i = 0; i < 5; i++) {
        for (int q = 0; q < n; q++) {
            double acc = 0.0;
            for (int j = 0; j < i; j++) acc += A_[i][j] * k[j][q];
            base[q] = y0[q] + h * acc;
            Y[q] = base[q] + h * GAM * (i ? k[i - 1][q] : 0.0);
        }
        if (i == 0) { rhs(m, t, y0, f); for (int q = 0; q < n; q++) Y[q] = y0[q] + h * GAM * f[q]; }
        double prev = 0.0;
        int ok = 0;
        for (int it = 0; it < 8; it++) {
            rhs(m, t + C_[i] * h, Y, f);
            for (int q = 0; q < n; q++) r[q] = -(Y[q] - base[q] - h * GAM * f[q]);
            lu_solve(s->LU, n, s->piv, r);
            for (int q = 0; q < n; q++) Y[q] += r[q];
            double dn = wnorm(m, r, y0, Y);
            if (it > 0 && dn > 0.9 * prev && dn > 1e-3) return 1;   /* diverging or too slow */
            prev = dn;
            if (dn < 1e-3) { ok = 1; break; }
        }
        if (!ok) return 1;
        for (int q = 0; q < n; q++) k[i][q] = (Y[q] - base[q]) / (h * GAM);
    }
    double err[NMAX];
    for (int q = 0; q < n; q++) {
        y1[q] = Y[q];
        double acc = 0.0;
        for (int i = 0; i < 5; i++) acc += E_[i] * k[i][q];
        err[q] = h * acc;
    }
    lu_solve(s->LU, n, s->piv, err);   /* filtered estimate (HW II, IV.8) */
    *err_norm = wnorm(m, err, y0, y1);
    m->nsteps++;
    return 0;
}

/* Event indicators, each changing sign where the right-hand side is not smooth:
 * g[0] the cavity (> 0 keeps the current pressure law; 6.2 cavitation), g[1], g[2] the
 * backlash edges phi = +-b_l/2 (6.2 coupling_backlash). Absent ones are +1. */
#define NIND 3
static void indicators(Model *m, double t, const double *y, double *g) {
    g[0] = g[1] = g[2] = 1.0;
    if (m->p.cavitation > 0.0) {
        if (m->cavity) g[0] = y[m->iVC] + 1e-12 * m->V0;
        else if (m->iPC >= 0) g[0] = y[m->iPC] - m->p.p_v;
        else g[0] = state_pressure(m, t, y) - m->p.p_v;
    }
    if (m->digital && m->b_half > 0.0) {
        double phi = y[m->iTR] - y[m->iTH];
        g[1] = phi - m->b_half;
        g[2] = phi + m->b_half;
    }
}
static int crossed(int i, double before, double after) {
    if (i == 0) return after < 0.0;                       /* the pressure law must change */
    return (before > 0.0 && after <= 0.0) || (before < 0.0 && after >= 0.0);
}

static void switch_cavity(Model *m, double *y, int open) {
    m->cavity = open;
    y[m->iVC] = 0.0;
    if (open && m->iPC >= 0) y[m->iPC] = m->p.p_v;
}

/* integrate from t0 to t1 (no edge inside); returns 0 or -1 */
static int integrate(Model *m, Solver *s, double t0, double t1, double *y) {
    int n = m->n;
    double t = t0, y1[NMAX], g0[NIND], g1[NIND];
    indicators(m, t, y, g0);
    if (m->p.cavitation > 0.0 && !m->cavity && g0[0] < 0.0) { switch_cavity(m, y, 1); indicators(m, t, y, g0); }
    int fails = 0;
    while (t < t1) {
        double h = fmin(s->h, m->p.h_max);
        int last = 0;
        if (t + h >= t1 - 1e-14 * fmax(1.0, fabs(t1))) { h = t1 - t; last = 1; }
        if (!s->have_jac) jacobian(m, s, t, y);
        double en;
        int rc = sdirk_step(m, s, t, y, h, y1, &en);
        if (rc) {
            if (!s->jac_fresh) { jacobian(m, s, t, y); continue; }
            s->h = h * 0.25; m->nreject++;
            if (++fails > 60 || s->h < 1e-15) { snprintf(m->msg, sizeof m->msg, "Newton failed at t = %.9g", t); return -1; }
            continue;
        }
        if (en > 1.0) {
            s->h = h * fmax(0.2, 0.9 * pow(en, -0.25)); m->nreject++;
            if (++fails > 60 || s->h < 1e-15) { snprintf(m->msg, sizeof m->msg, "step size underflow at t = %.9g", t); return -1; }
            continue;
        }
        /* events: shorten the step onto the earliest crossing, landing just past it */
        indicators(m, t + h, y1, g1);
        int hit = -1;
        double h_hit = h;
        for (int i = 0; i < NIND; i++) {
            if (!crossed(i, g0[i], g1[i])) continue;
            double lo = 0.0, hi = h, glo = g0[i], ghi = g1[i];
            if (i == 0 && glo < 0.0) glo = 0.0;
            for (int it = 0; it < 80 && hi - lo > 1e-13 * fmax(h, 1e-9); it++) {
                double hm = (ghi != glo) ? hi - ghi * (hi - lo) / (ghi - glo) : 0.5 * (lo + hi);
                if (!(hm > lo + 0.02 * (hi - lo) && hm < hi - 0.02 * (hi - lo))) hm = 0.5 * (lo + hi);
                double ym[NMAX], e2, gm[NIND];
                if (sdirk_step(m, s, t, y, hm, ym, &e2)) break;
                indicators(m, t + hm, ym, gm);
                if (crossed(i, g0[i], gm[i])) { hi = hm; ghi = gm[i]; } else { lo = hm; glo = gm[i]; }
            }
            if (hi < h_hit) { h_hit = hi; hit = i; }
            else if (hit < 0) hit = i;
        }
        if (hit >= 0) {
            if (h_hit < h) {
                if (sdirk_step(m, s, t, y, h_hit, y1, &en)) { s->h = 0.5 * h_hit; continue; }
                last = 0;
            }
            h = h_hit;
            if (hit == 0) { memcpy(y, y1, sizeof(double) * n); switch_cavity(m, y, !m->cavity); s->have_jac = 0; }
            else memcpy(y, y1, sizeof(double) * n);
            t = (last && h_hit >= t1 - t) ? t1 : t + h;
            indicators(m, t, y, g0);
            s->jac_fresh = 0;
            fails = 0;
            continue;
        }
        memcpy(y, y1, sizeof(double) * n);
        memcpy(g0, g1, sizeof g0);
        t = last ? t1 : t + h;
        s->jac_fresh = 0;
        fails = 0;
        double fac = en > 0.0 ? fmin(4.0, fmax(0.2, 0.9 * pow(en, -0.25))) : 4.0;
        double hn = h * fac;
        if (fac > 0.8 && fac < 1.25) hn = h;   /* keep the factorisation when the change is small */
        if (!last) s->h = hn;
        else if (fac < 1.0) s->h = fmin(s->h, hn);   /* a step cut short onto t1 says little about h */
    }
    return 0;
}

/* ---------------------------------------------------------- the controller ---- */
/* field angle theta_m at time t (docs/physics.md 4; model-form latency and quantisation) */
static double field_at(const Model *m, double t) {
    const RefParams *P = &m->p;
    double tt = t - P->mf_pwm_delay;
    long k = (long)floor(tt / P->T + 1e-12);
    double c = k < 0 ? m->theta_c0 : m->theta_c[k < m->nk ? k : m->nk - 1];
    if (P->smooth > 0.0) return c;
    double q = c / P->dtheta;
    if (fabs(q - floor(q + 0.5)) < 1e-9) q = floor(q + 0.5);
    double nfl = floor(q), d = q - nfl;
    if (P->mf_pwm_quantum > 0.0) d = floor(d / P->mf_pwm_quantum + 0.5) * P->mf_pwm_quantum;
    double edge = (double)k * P->T + d * P->T;
    return (tt < edge) ? (nfl + 1.0) * P->dtheta : nfl * P->dtheta;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* ------------------------------------------------------------ rest state ---- */
/* the coupling twist carrying the spring torque tc (the inverse of spring_torque; play
 * taken up in the direction of the torque, centred without one: docs/physics.md 7) */
static double twist_for(const Model *m, double tc) {
    if (tc == 0.0) return 0.0;
    double k = m->p.k_t, a = m->p.oov_phi_soft, r = m->p.oov_soft_ratio, mag = fabs(tc), d;
    if (a > 0.0 && mag <= r * k * a) d = mag / (r * k);
    else if (a > 0.0) d = a + (mag - r * k * a) / k;
    else d = mag / k;
    return tc > 0 ? d + m->b_half : -(d + m->b_half);
}

static double rotor_rest(Model *m, double thm0, double tc) {
    double Z = m->p.Z, Tm = m->p.T_m, th = thm0;
    for (int l = 1; l <= 20; l++) {
        double lam = l / 20.0;
        for (int it = 0; it < 80; it++) {
            double d = Z * (thm0 - th);
            double g = Tm * sin(d) + lam * (m->p.oov_T2 * sin(2 * d) - m->p.T_d * sin(4 * Z * th) - tc);
            double dg = -Z * Tm * cos(d) + lam * (-2 * Z * m->p.oov_T2 * cos(2 * d) - 4 * Z * m->p.T_d * cos(4 * Z * th));
            if (dg >= 0.0) return NAN;
            double step = g / dg;
            th -= step;
            if (fabs(step) < 1e-16 * fmax(1.0, fabs(th))) break;
        }
    }
    return th;
}

/* the still slide at spool angle theta with a coupling spring torque t_spring: (x, p) */
static int slide_rest(Model *m, double t, double theta, double t_spring, double *x_out, double *p_out) {
    double lo = -m->p.h0 / m->cosb, hi = m->p.h0 / m->cosb, span = (m->p.h0 + 2 * m->p.r_d) / m->cosb;
    double vib = m->p.oov_F_vib != 0.0 ? m->p.oov_F_vib * sin(2 * PI * m->p.oov_f_vib * t + m->p.oov_ph_vib) : 0.0;
#define BALANCE(E, OUT) do { Bridge br_ = bridge(m, (E), t); double p_ = continuity_pressure(m, &br_, 0.0); \
        double fx_, tq_; flow_force(m, &br_, p_, &fx_, &tq_); \
        OUT = m->A_L * p_ - m->A_R * supply_eff(m, &br_, p_) - m->p.k_a * (m->lead * theta - (E)) + fx_ \
              + m->p.oov_thrust * t_spring + vib; } while (0)
    double flo, fhi;
    BALANCE(lo, flo);
    BALANCE(hi, fhi);
    for (int g = 0; flo > 0.0 && g < 64; g++) { lo -= span; BALANCE(lo, flo); }
    for (int g = 0; fhi < 0.0 && g < 64; g++) { hi += span; BALANCE(hi, fhi); }
    if (flo > 0.0 || fhi < 0.0) return -1;
    for (int it = 0; it < 200 && hi - lo > 1e-19; it++) {   /* bisection: the balance increases in e */
        double mid = 0.5 * (lo + hi), fm;
        BALANCE(mid, fm);
        if (fm == 0.0) { lo = hi = mid; break; }
        if (fm < 0.0) lo = mid; else hi = mid;
    }
#undef BALANCE
    double e = 0.5 * (lo + hi);
    Bridge br = bridge(m, e, t);
    *x_out = m->lead * theta - e;
    *p_out = continuity_pressure(m, &br, 0.0);
    return 0;
}

static int rest_state(Model *m, double t_start, double *y) {
    memset(y, 0, sizeof(double) * m->n);
    double theta, x, p;
    if (m->digital) {
        double thm0 = m->theta_c0, tc = m->p.T_L, thr = thm0, phi = 0.0;
        int it;
        for (it = 0; it < 300; it++) {
            thr = rotor_rest(m, thm0, tc);
            if (isnan(thr)) { snprintf(m->msg, sizeof m->msg, "no stable rest angle of the rotor"); return -1; }
            phi = twist_for(m, tc);
            theta = thr - phi;
            if (slide_rest(m, t_start, theta, tc, &x, &p)) { snprintf(m->msg, sizeof m->msg, "no rest of the slide"); return -1; }
            Bridge br = bridge(m, m->lead * theta - x, t_start);
            double fx, tflow;
            flow_force(m, &br, p, &fx, &tflow);
            double nt = m->p.T_L - tflow;
            if (fabs(nt - tc) <= 1e-15 * m->p.T_m) break;
            tc = nt;
        }
        if (it == 300) { snprintf(m->msg, sizeof m->msg, "rest state did not converge"); return -1; }
        y[m->iTR] = thr; y[m->iTH] = theta;
        if (m->currents) { y[m->iIA] = cos(m->p.Z * thm0); y[m->iIB] = sin(m->p.Z * thm0); }
    } else {
        theta = m->rest_theta;
        if (slide_rest(m, t_start, theta, 0.0, &x, &p)) { snprintf(m->msg, sizeof m->msg, "no rest of the slide"); return -1; }
    }
    y[m->iX] = x;
    if (m->iPC >= 0) y[m->iPC] = p;
    double sens[2] = {theta, x};
    int iy[2] = {m->iYT, m->iYX}, ia[2] = {m->iAT, m->iAX};
    for (int s = 0; s < 2; s++) {
        if (iy[s] >= 0) y[iy[s]] = sens[s];
        if (ia[s] >= 0) { y[ia[s]] = sens[s]; y[ia[s] + 1] = 0.0; }
    }
    return 0;
}

/* ------------------------------------------------------------------ setup ---- */
static void setup(Model *m) {
    RefParams *P = &m->p;
    m->lead = P->R * tan(P->beta);
    m->cosb = cos(P->beta); m->sinb = sin(P->beta);
    m->A_L = PI * P->R * P->R; m->A_R = 0.5 * m->A_L; m->V0 = m->A_L * P->L_V;
    m->J_r = P->J_g - P->J_s;
    m->G_leak = P->G_l; m->b_x = P->b_x; m->B_s = P->B_s;
    if (P->l_land > 0.0) {
        double circ = 2 * PI * P->R;
        m->G_leak += circ * pow(P->delta, 3) / (12.0 * P->mu * P->l_land);
        m->b_x = P->mu * circ * P->l_land / P->delta;
        m->B_s = m->b_x * P->R * P->R;
    }
    m->currents = 0; m->tau_e = 0.0; m->emf = 0.0;
    if (P->tau_e > 0.0) { m->currents = 1; m->tau_e = P->tau_e; }
    if (P->voltage_drive > 0.0) {
        m->currents = 2;
        m->tau_e = P->L_ph / (P->R_ph * (1.0 + P->K_e));
        m->emf = P->K_b * P->K_b / (P->L_ph * P->T_m);
    }
    m->flow_k = P->flow_force > 0.0 ? P->k_f * 2.0 * P->C_d * cos(P->phi_j) : 0.0;
    m->b_half = 0.5 * P->b_l;
    m->closed_form = (P->Re_c <= 0.0 && m->G_leak == 0.0 && P->oov_R_sup <= 0.0);
    int n = 0;
    m->iTR = m->iWR = m->iTH = m->iW = m->iPC = m->iIA = m->iIB = m->iVC = m->iYT = m->iYX = m->iAT = m->iAX = -1;
    double stroke = P->N_0 * P->dtheta, xs = m->lead * stroke;
    if (m->digital) {
        m->iTR = n; m->scale[n++] = stroke; m->iWR = n; m->scale[n++] = 100 * stroke;
        m->iTH = n; m->scale[n++] = stroke; m->iW = n; m->scale[n++] = 100 * stroke;
    }
    m->iX = n; m->scale[n++] = xs; m->iV = n; m->scale[n++] = 100 * xs;
    if (P->compressible > 0.0) { m->iPC = n; m->scale[n++] = P->p_s; }
    if (m->digital && m->currents) { m->iIA = n; m->scale[n++] = 1.0; m->iIB = n; m->scale[n++] = 1.0; }
    if (P->cavitation > 0.0) { m->iVC = n; m->scale[n++] = 1e-3 * m->V0; }
    if (P->f_theta > 0.0) { m->iYT = n; m->scale[n++] = stroke; }
    if (P->f_x > 0.0) { m->iYX = n; m->scale[n++] = xs; }
    if (P->mf_f_aa > 0.0) {
        double wa = 2 * PI * P->mf_f_aa;
        m->iAT = n; m->scale[n++] = stroke; m->scale[n++] = wa * stroke;
        m->iAX = n; m->scale[n++] = xs; m->scale[n++] = wa * xs;
    }
    m->n = n;
}

/* Outputs per time (columns): theta_true, x_true, theta_r, p_c, theta_sensed, x_sensed,
 * theta_m, V_cav. theta_sensed/x_sensed: after sensor_lowpass and the anti-alias filter
 * (sensor_gain, sensor_delay and the out-of-vocabulary sensor maps are applied by the
 * caller). Output times may be negative (down to -preroll) and must be sorted.
 * stats[0..5]: rhs calls, steps, rejected, jacobians, max |Z (theta_m - theta_r)|/pi, n states. */
#define NCOL 8
int ref_simulate(const RefParams *params, int digital, const double *u_k, int nk, double rest_command,
                 const double *comp, int ncomp, const double *breaks, int nbreaks,
                 double duration, const double *t_out, int n_out, double *out, double *stats,
                 char *msg, int msg_len) {
    Model *m = calloc(1, sizeof(Model));
    if (!m) return -1;
    m->p = *params;
    m->digital = digital;
    setup(m);
    if (m->n > NMAX) { snprintf(msg, msg_len, "too many states"); free(m); return -1; }
    RefParams *P = &m->p;
    double stroke = P->N_0 * P->dtheta;
    m->comp = comp; m->ncomp = ncomp;
    m->rest_theta = rest_command;
    m->theta_c0 = clampd(rest_command, -stroke, stroke);
    double t_start = -P->preroll;
    /* rate limiter (docs/physics.md 4) */
    double *theta_c = NULL;
    int ret = -1;
    double *edges = NULL;
    long nedges = 0;
    if (digital) {
        theta_c = malloc(sizeof(double) * (nk > 0 ? nk : 1));
        double c = m->theta_c0;
        for (int k = 0; k < nk; k++) {
            c += clampd(u_k[k] - c, -P->theta_v, P->theta_v);
            c = clampd(c, -stroke, stroke);
            theta_c[k] = c;
        }
        m->theta_c = theta_c; m->nk = nk;
        /* switching times: sample instants and PWM edges, from the preroll on */
        long k0 = (long)floor(t_start / P->T) - 1, k1 = (long)ceil(duration / P->T) + 1;
        edges = malloc(sizeof(double) * (2 * (k1 - k0 + 1) + nbreaks + 4));
        for (long k = k0; k <= k1; k++) {
            double ts = k * P->T + P->mf_pwm_delay;
            edges[nedges++] = ts;
            if (P->smooth <= 0.0) {
                double cc = k < 0 ? m->theta_c0 : theta_c[k < nk ? k : nk - 1];
                double q = cc / P->dtheta;
                if (fabs(q - floor(q + 0.5)) < 1e-9) q = floor(q + 0.5);
                double d = q - floor(q);
                if (P->mf_pwm_quantum > 0.0) d = floor(d / P->mf_pwm_quantum + 0.5) * P->mf_pwm_quantum;
                if (d > 1e-12 && d < 1.0 - 1e-12) edges[nedges++] = ts + d * P->T;
            }
        }
    } else {
        edges = malloc(sizeof(double) * (nbreaks + 4));
    }
    for (int i = 0; i < nbreaks; i++) edges[nedges++] = breaks[i];
    edges[nedges++] = 0.0;
    qsort(edges, nedges, sizeof(double), cmp_double);

    double y[NMAX];
    if (rest_state(m, t_start, y)) { snprintf(msg, msg_len, "%s", m->msg); goto done; }
    Solver s;
    memset(&s, 0, sizeof s);
    s.h = 1e-7;
    if (P->h_max <= 0.0) P->h_max = P->T / 4;
    double t = t_start;
    long ie = 0;
    int io = 0;
    while (ie < nedges && edges[ie] <= t) ie++;
    if (n_out > 0 && t_out[0] < t - 1e-13 * fmax(1.0, fabs(t))) {
        snprintf(msg, msg_len, "output time %.9g before the start %.9g", t_out[0], t); goto done;
    }
    m->seg_a = t; m->seg_b = t + 1e-9;
    m->theta_m = digital ? field_at(m, t + 1e-12) : 0.0;
    int started = 0;
    for (;;) {
        /* record every output at the current time (an imposed input at its right limit) */
        m->seg_a = t; m->seg_b = t + 1e-9;
        if (m->p.cavitation > 0.0 && !m->cavity) {   /* a cavity that opens here is open at t */
            double g[NIND];
            indicators(m, t, y, g);
            if (g[0] < 0.0) switch_cavity(m, y, 1);
        }
        while (io < n_out && fabs(t_out[io] - t) <= 1e-13 * fmax(1.0, fabs(t))) {
            double *o = out + (long)io * NCOL;
            o[0] = digital ? y[m->iTH] : imposed_in_segment(m, t);
            o[1] = y[m->iX];
            o[2] = digital ? y[m->iTR] : 0.0;
            o[3] = state_pressure(m, t, y);
            o[4] = m->iAT >= 0 ? y[m->iAT] : (m->iYT >= 0 ? y[m->iYT] : o[0]);
            o[5] = m->iAX >= 0 ? y[m->iAX] : (m->iYX >= 0 ? y[m->iYX] : o[1]);
            o[6] = m->theta_m;
            o[7] = m->iVC >= 0 ? y[m->iVC] : 0.0;
            io++;
        }
        if (t >= duration - 1e-15 && io >= n_out) break;
        if (t >= duration + 1e-12) break;
        double tn = duration;
        while (ie < nedges && edges[ie] <= t + 1e-15) ie++;
        int at_edge = 0;
        if (ie < nedges && edges[ie] < tn) { tn = edges[ie]; at_edge = 1; }
        if (io < n_out && t_out[io] < tn) { tn = t_out[io]; at_edge = 0; }
        if (tn <= t) { if (t >= duration) break; tn = fmin(duration, t + 1e-9); }
        double mid = 0.5 * (t + tn);
        double new_field = digital ? field_at(m, mid) : 0.0;
        if (!started || (digital && new_field != m->theta_m)) s.have_jac = 0;
        started = 1;
        m->theta_m = new_field;
        m->seg_a = t; m->seg_b = tn;
        if (integrate(m, &s, t, tn, y)) { snprintf(msg, msg_len, "%s", m->msg); goto done; }
        if (digital) {
            double slip = fabs(P->Z * (m->theta_m - y[m->iTR])) / PI;
            if (slip > m->max_slip) m->max_slip = slip;
        }
        t = tn;
        if (at_edge) s.have_jac = 0;
        if (!isfinite(y[m->iX])) { snprintf(msg, msg_len, "non-finite state at t = %.9g", t); goto done; }
    }
    if (io < n_out) { snprintf(msg, msg_len, "outputs beyond the run (%d of %d written)", io, n_out); goto done; }
    ret = 0;
done:
    if (stats) {
        stats[0] = (double)m->nrhs; stats[1] = (double)m->nsteps; stats[2] = (double)m->nreject;
        stats[3] = (double)m->njac; stats[4] = m->max_slip; stats[5] = m->n;
    }
    free(theta_c);
    free(edges);
    free(m);
    return ret;
}
