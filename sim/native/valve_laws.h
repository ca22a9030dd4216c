/* The physics laws of the 2D digital servo valve, in one place.
 *
 * Every law the simulator uses is defined here once, in C, so that the MuJoCo
 * actuator plugin (valve_plugin.c) and the Python side (valve2d.sim.laws, via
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

/* Root of a strictly decreasing scalar function f (f(ctx, p, &dfdp)) by a
 * safeguarded Newton iteration: the bracket is grown from guess in steps of
 * scale, a Newton step that leaves it is replaced by bisection; it stops when
 * a step is below tol and returns the last point evaluated. */
typedef double (*v2d_decreasing_fn)(const void* ctx, double p, double* dfdp);
double v2d_solve_decreasing(v2d_decreasing_fn f, const void* ctx, double guess,
                            double scale, double tol);

#ifdef __cplusplus
}
#endif

#endif  /* VALVE2D_VALVE_LAWS_H_ */
