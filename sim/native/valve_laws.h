/* The physics laws of the 2D digital servo valve, in one place.
 *
 * Every law the simulator uses is defined here once, in C, so that the MuJoCo
 * plugin (valve_plugin.c) and the Python side (valve2d.sim.laws, via
 * ctypes) evaluate the very same code. Equations are those of docs/physics.md; the
 * paper's equation numbers are given where the paper has one.
 *
 * All quantities SI, angles in radians.
 */
#ifndef VALVE2D_VALVE_LAWS_H_
#define VALVE2D_VALVE_LAWS_H_

#ifdef __cplusplus
extern "C" {
#endif

/* Parameters of the pilot hydraulic bridge (docs/physics.md section 3). */
typedef struct {
  double R;            /* spool land radius [m] */
  double r_d;          /* radius of holes A and B [m] */
  double beta;         /* pitch angle of the spiral groove [rad] */
  double h0;           /* overlap height of the crescents at the null [m] */
  double C_d;          /* orifice discharge coefficient [-] */
  double rho;          /* oil density [kg/m^3] */
  double p_s;          /* supply pressure [Pa] */
  double G_l;          /* laminar clearance leakage chamber->tank [m^3/(s Pa)] */
  double cos_beta;     /* cos(beta), cached by the caller */
  /* fidelity options of docs/physics.md 6.2 (0 = off) */
  double Re_c;         /* laminar_transition: critical Reynolds number [-] */
  double mu;           /* oil dynamic viscosity [Pa s] (laminar_transition) */
  double jet_coef;     /* flow_force: k_f 2 C_d cos(phi_j) [-] */
} v2d_bridge_params;

/* Crescent (circular-segment) area of a hole of radius r_d overlapped to
 * height h (clipped to [0, 2 r_d]):
 *   A(h) = r_d^2 acos(1 - h/r_d) - (r_d - h) sqrt(2 r_d h - h^2)
 * (docs/physics.md section 3; paper Eq. 3 relates it to a rectangle via K_lambda). */
double v2d_crescent_area(double h, double r_d);

/* dA/dh: the chord of the crescent, 2 sqrt(2 r_d h - h^2). */
double v2d_crescent_chord(double h, double r_d);

/* Opening heights of holes A (supply->chamber) and B (chamber->tank), measured
 * normal to the groove edge, for the servo-screw error
 *   e = R tan(beta) theta - x:
 *   h_A = clip(h0 + e cos(beta), 0, 2 r_d),  h_B = clip(h0 - e cos(beta), 0, 2 r_d). */
void v2d_opening_heights(const v2d_bridge_params* p, double e,
                         double* h_a, double* h_b);

/* Turbulent orifice flow C_d A sign(dp) sqrt(2 |dp| / rho) [m^3/s], and its
 * derivative with respect to dp (infinite at dp = 0 is capped by a tiny
 * laminar floor, see the .c file). */
double v2d_orifice_flow(double C_d, double area, double dp, double rho);

/* Wetted perimeter of the crescent, arc plus chord:
 *   P(h) = 2 r_d acos(1 - h/r_d) + 2 sqrt(2 r_d h - h^2)   (docs/physics.md 3). */
double v2d_crescent_perimeter(double h, double r_d);

/* Orifice flow with the laminar transition of laminar_transition
 * (docs/physics.md 6.2; Simscape Fluids' orifices, transition by Reynolds number):
 *   Q = C_d A sqrt(2/rho) dp / (dp^2 + p_cr^2)^(1/4),
 *   p_cr = (rho/2) (Re_c nu / (C_d D_H))^2,  nu = mu/rho,  D_H = 4 A / P.
 * Linear law 2 C_d^2 D_H A dp / (Re_c mu) for dp << p_cr, turbulent for
 * dp >> p_cr. A zero area gives no flow. */
double v2d_orifice_flow_laminar(double C_d, double area, double perimeter,
                                double dp, double rho, double mu, double Re_c);

/* Net inflow into the controlled chamber at chamber pressure p_c:
 *   Q_A - Q_B - G_l p_c  (docs/physics.md section 3, clearance_leakage of section 6). */
double v2d_chamber_net_inflow(const v2d_bridge_params* p, double e, double p_c,
                              double* d_inflow_d_pc);

/* Flow gain of the bridge at fixed chamber pressure:
 *   K_x = d(Q_A - Q_B)/de = C_d cos(beta) [chord(h_A) sgn(p_s - p_c) sqrt(2|p_s - p_c|/rho)
 *                                         + chord(h_B) sgn(p_c) sqrt(2|p_c|/rho)]
 * (at the null: K_q cos(beta) of docs/physics.md section 3, paper Eq. 2). */
double v2d_chamber_flow_gain(const v2d_bridge_params* p, double e, double p_c);

/* The bridge's operating point in one pass (the plugin's inner loop): the
 * incompressible chamber pressure p_c for error e and spool velocity v (as
 * v2d_chamber_pressure), K_c = -d(net inflow)/dp_c and the flow gain
 * K_x = d(Q_A - Q_B)/de at that p_c, sharing the square roots. */
double v2d_bridge_operating_point(const v2d_bridge_params* p, double e,
                                  double spool_velocity, double p_guess,
                                  double* flow_pressure_coef, double* flow_gain);

/* Chamber pressure of the incompressible bridge: the root p_c of
 *   A_L x' = Q_A(p_c) - Q_B(p_c) - G_l p_c        (continuity, docs/physics.md 3)
 * found by a safeguarded Newton iteration from the guess p_guess.
 * Returns p_c; *flow_pressure_coef receives K_c = -d(net inflow)/d p_c > 0 at
 * the root, so that the bridge's hydraulic damping is A_L^2 / K_c. */
double v2d_chamber_pressure(const v2d_bridge_params* p, double e,
                            double spool_velocity, double p_guess,
                            double* flow_pressure_coef);

/* One backward-Euler step of the compressible chamber (oil_compressibility):
 *   p_c' = bulk_modulus / (V_0 + A_L x) (Q_A - Q_B - G_l p_c - A_L x')
 * solved for p_c(t+h) with the new x, x'. */
double v2d_chamber_pressure_step(const v2d_bridge_params* p, double e,
                                 double spool_velocity, double p_now,
                                 double bulk_modulus, double volume, double h);

/* Net steady-state jet (Bernoulli) force of the two crescents, flow_force
 * (docs/physics.md 6.2; Merritt 5-3 with the velocity coefficient 1):
 *   F_A - F_B,  F_A = jet_coef A(h_A) |p_s - p_c|,  F_B = jet_coef A(h_B) |p_c|,
 * jet_coef = k_f 2 C_d cos(phi_j); each pushes its hole towards closing. The
 * valve feels  F_flow,x = cos(beta) (F_A - F_B)  on the slide and
 * T_flow,theta = -R sin(beta) (F_A - F_B)  on the spool rotation.
 * *d_de, *d_dpc (if not NULL) receive its partial derivatives in e and p_c. */
double v2d_jet_force(const v2d_bridge_params* p, double e, double p_c,
                     double* d_de, double* d_dpc);

/* Chamber pressure under cavitation (docs/physics.md 6.2) for one backward-Euler
 * step of the cavity volume: with the demand q = A_L v + V_cav0/h, p* solves
 * continuity net(p*) = q; then p_c = p*, V_cav1 = 0 if p* >= p_v, else
 * p_c = p_v, V_cav1 = h (q - net(p_v)) > 0 (the complementarity
 * V_cav >= 0, p_c >= p_v, (p_c - p_v) V_cav = 0). Returns p_c; *cavity_volume
 * receives V_cav1, *flow_pressure_coef K_c (INFINITY while cavitating: p_c no
 * longer depends on the flows) and *flow_gain K_x at p_c. */
double v2d_cavitating_pressure(const v2d_bridge_params* p, double e,
                               double spool_velocity, double cavity_volume,
                               double h, double p_v, double p_guess,
                               double* flow_pressure_coef, double* flow_gain,
                               double* cavity_volume_next);

/* Backward-Euler step of the compressible chamber with cavitation: as
 * v2d_chamber_pressure_step with the cavity's volume V_cav0 refilled first;
 * if the pressure would fall below p_v it is held at p_v and the cavity takes
 * the volume (*cavity_volume_next >= 0). */
double v2d_chamber_pressure_step_cavitating(const v2d_bridge_params* p, double e,
                                            double spool_velocity, double p_now,
                                            double bulk_modulus, double volume,
                                            double h, double p_v,
                                            double cavity_volume,
                                            double* cavity_volume_next);

/* Stepper electromagnetic torque from the two phase currents normalised by
 * their amplitude (docs/physics.md 2, coil_lag of section 6; paper Eq. 5):
 *   T_e = T_m (i_B cos(Z theta_r) - i_A sin(Z theta_r))
 * With ideal current drive i_A = cos(Z theta_m), i_B = sin(Z theta_m) and this
 * is T_m sin(Z (theta_m - theta_r)). */
double v2d_stepper_torque(double T_m, int Z, double i_a, double i_b,
                          double rotor_angle);

/* Regularised Coulomb friction -F tanh(v / v_scale) and its slope magnitude
 * F/v_scale * sech^2(v/v_scale) (rotary_friction, spool_friction). */
double v2d_coulomb(double F, double v, double v_scale, double* slope);

/* Breakaway friction with a Stribeck velocity, breakaway_friction
 * (docs/physics.md 6.2; Simscape "Rotational Friction" without its viscous part):
 *   T(w) = -[sqrt(2 e) (T_s - T_f) exp(-(w/w_s)^2) (w/w_s) + T_f tanh(10 sqrt(2) w / w_s)]
 * *slope (if not NULL) receives -dT/dw, positive where the torque resists
 * harder with speed, negative on the falling Stribeck branch. */
double v2d_breakaway_friction(double T_s, double T_f, double w_s, double w,
                              double* slope);

/* The frictions' work per angle, W(w) = integral_0^w T(u) du (W' = T), used to average
 * a friction over a step's velocity ramp (docs/physics.md 8):
 *   rotary/spool Coulomb:  W = -F v_scale ln cosh(w / v_scale)
 *   breakaway_friction:    W = sqrt(2 e) (T_s - T_f) (w_s/2) exp(-(w/w_s)^2)
 *                              - T_f (w_s / (10 sqrt 2)) ln cosh(10 sqrt(2) w / w_s)
 * (W(0) = 0 for the Coulomb law; the breakaway W has the constant of its Gaussian,
 * irrelevant in a difference). */
double v2d_coulomb_work(double F, double w, double v_scale);
double v2d_breakaway_friction_work(double T_s, double T_f, double w_s, double w);

/* Dead zone of half-width a, coupling_backlash (docs/physics.md 6.2):
 *   dz(phi, a) = phi - a (phi > a), 0 (|phi| <= a), phi + a (phi < -a).
 * The coupling's spring torque is k_t dz(theta_r - theta, b_l/2). */
double v2d_dead_zone(double phi, double a);

/* The dead zone's kink averaged over a step, coupling_backlash (the treatment of a PWM
 * edge inside a step, applied to the edges of the play; docs/physics.md 8): in the leapfrog
 * reading of MuJoCo's semi-implicit Euler a force evaluated at phi0 moves the positions as
 * its hat-weighted mean over [t - h, t + h] (weight 1 - |s|, s in [-1, 1]); with the twist
 * moving by dphi per step, the kink's exact contribution is
 *   <dz(phi0 + s dphi)>_hat - dz(phi0),
 * zero unless an edge +-a lies within phi0 +- |dphi|. Added to the spring at phi0 it makes
 * a step that crosses an edge exact for that motion and leaves every other step alone. */
double v2d_dead_zone_hat_correction(double phi0, double dphi, double a);

/* Laminar annulus leak and Couette shear of the land's oil film,
 * clearance_geometry (docs/physics.md 6.2; Merritt 4-5):
 *   G = pi (2R) delta^3 / (12 mu l_land),  b_x = mu pi (2R) l_land / delta,
 *   B_s = b_x R^2. */
void v2d_clearance_geometry(double R, double delta, double mu, double l_land,
                            double* G, double* b_x, double* B_s);

/* Phase currents over one step [t, t+h], coil_lag and voltage_drive
 * (docs/physics.md 6.1, 6.2): i' = (i_cmd - i)/tau_e + g with the command
 * i_cmd and the back-EMF drive g held over the step (EMF frozen at the step's
 * start), integrated exactly:
 *   i(s) = i_cmd + tau_e g + (i(0) - i_cmd - tau_e g) exp(-s/tau_e).
 * Writes the value at t+h and the mean over the step (for the torque). */
void v2d_phase_currents(double tau_e, double h, const double i_cmd[2],
                        const double emf[2], const double i_now[2],
                        double i_next[2], double i_mean[2]);

/* Back-EMF drive of the normalised phase currents, voltage_drive (loop 3):
 *   g = emf_gain theta_r' (sin(Z theta_r), -cos(Z theta_r)),
 *   emf_gain = K_b^2 / (L_ph T_m). */
void v2d_back_emf(double emf_gain, int Z, double rotor_angle,
                  double rotor_velocity, double g[2]);

/* Root of a strictly decreasing scalar function f (f(ctx, p, &dfdp)) by a
 * safeguarded Newton iteration: the bracket is grown from guess in steps of
 * scale, a Newton step that leaves it is replaced by bisection; it stops when
 * a step is below tol and returns the last point evaluated. */
typedef double (*v2d_decreasing_fn)(const void* ctx, double p, double* dfdp);
double v2d_solve_decreasing(v2d_decreasing_fn f, const void* ctx, double guess,
                            double scale, double tol);

/* The same, also giving the Newton step computed at the returned point (0 if the last
 * step was a bisection or growth): adding it gives the root to about the square of tol
 * times the function's relative curvature. */
double v2d_solve_decreasing_step(v2d_decreasing_fn f, const void* ctx, double guess,
                                 double scale, double tol, double* last_step);

#ifdef __cplusplus
}
#endif

#endif  /* VALVE2D_VALVE_LAWS_H_ */
