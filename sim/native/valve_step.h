/* One integration step of the 2D digital servo valve: the numerics (not the
 * physics) of docs/physics.md section 8, shared by the MuJoCo plugin
 * (valve_plugin.c) and the plain fixed-step C integrator (v2d_fixed_step_run,
 * the benchmarks' engine-free peer).
 *
 * The physics laws called here are those of valve_laws.c. The state follows
 * MuJoCo's semi-implicit Euler: positions q at t_n and, for each joint, the
 * velocity v_{n+1/2} over the step, so that q_{n+1} = q_n + h v_{n+1/2}: the
 * Stormer-Verlet (leapfrog) reading, in which a force evaluated at q_n stands
 * for the step's window [t_n - h/2, t_n + h/2] of velocity change and for the
 * window [t_n - h, t_n + h] (hat-weighted) of position change.
 */
#ifndef VALVE2D_VALVE_STEP_H_
#define VALVE2D_VALVE_STEP_H_

#include "valve_laws.h"

#ifdef __cplusplus
extern "C" {
#endif

/* The most substeps of the rotation a step takes (the MJCF's userdata holds their inputs). */
#define V2D_MAX_SUBSTEPS 16

/* The rotor-coupling-spool chain (docs/physics.md sections 2 and 6). */
typedef struct {
  double J_r, J_s;        /* rotor and spool inertias [kg m^2] */
  double k_t, c_t;        /* coupling stiffness [N m/rad] and damping [N m s/rad] */
  double B_r, B_s;        /* rotor and spool viscous dampings [N m s/rad] */
  double half_play;       /* coupling_backlash: b_l/2 [rad] (0: none) */
  double T_m;             /* holding torque [N m] */
  int Z;                  /* rotor teeth */
  double T_d;             /* detent_torque [N m] */
  double T_L;             /* load_torque [N m] */
  double T_f;             /* rotary_friction [N m] */
  double T_s, T_bf, w_s;  /* breakaway_friction: T_s, T_f [N m], w_s [rad/s] */
} v2d_rotation_params;

/* Inertia added to the coupling's twist theta_r - theta so that the leapfrog step
 * h integrates the free torsional mode w = sqrt(k_t (1/J_r + 1/J_s)) at its exact
 * frequency: Gautschi's trigonometric method for that mode,
 *   a = (1/psi - 1) J_red,  psi = (sin(w h/2) / (w h/2))^2,  J_red = J_r J_s/(J_r + J_s).
 * It leaves the rigid rotation (rotor and spool together) and every static
 * deflection unchanged (the stiffness is not touched). A mode the step cannot
 * resolve (w h/2 > 1.2: a stiff coupling) is slowed to the discrete frequency 2.4/h
 * instead (psi = (sin(1.2)/(w h/2))^2): stable at any step, its static twist kept.
 * *twist_psi receives psi. */
double v2d_twist_armature(double k_t, double J_r, double J_s, double h, double* twist_psi);

/* Rotation state of the step: angles at t_n and the (sub)step velocities. */
typedef struct {
  double rotor, spool;       /* theta_r, theta [rad] */
  double w_rotor, w_spool;   /* velocities of the last (sub)step [rad/s] */
} v2d_rotation_state;

/* Advance the chain over one step h in `substeps` leapfrog substeps h/substeps.
 * currents: the hat-weighted means of the normalised phase currents (i_A, i_B)
 * over each substep's window [t_k - h_s, t_k + h_s], 2 per substep;
 * rotor_torque, spool_torque: extra torques on the rotor and on the spool held over
 * the step (flow_force's jets, discovered terms); armature, twist_psi: v2d_twist_armature for the substep.
 * Per substep: the forces at q_k (stepper torque, detent, the coupling's spring
 * with backlash's kink averaged over the hat window, load), the coupling's
 * twist with the armature above and its damping c_t/psi (the mode's damping rate
 * kept), the viscous dampings by the trapezoidal rule, and the frictions on the
 * spool averaged over the substep's velocity ramp,
 *   <T> = (W(w1) - W(w0)) / (w1 - w0),   W' = T  (the friction's work per angle),
 * solved implicitly (a monotone scalar equation in w1; exact for a reversal of a
 * linearly changing speed, which is what leaves a backward-Euler friction only
 * first-order). Returns the step's mean velocities (q_{n+1} - q_n)/h in
 * mean_velocity[2] and the mean electromagnetic torque in *stepper_torque. */
void v2d_rotation_step(const v2d_rotation_params* p, double h, int substeps,
                       double armature, double twist_psi, const double* currents,
                       double rotor_torque, double spool_torque, v2d_rotation_state* s,
                       double mean_velocity[2], double* stepper_torque);

/* The slide's implicit step (docs/physics.md 3, 8). With the spool velocity v1
 * over the step [t, t+h] (x1 = x0 + h v1) and the servo-screw error at the step's
 * midpoint e(v1) = lead theta_mid - (x0 + h v1/2),
 *   m (v1 - v0)/h = A_L p_c(e(v1), v1) - A_R p_s + F_spring(x0) - b_x v1
 *                   - F_c tanh(v1/1e-4) + cos(beta) F_jet(e, p_c)
 * is solved for v1: the implicit midpoint rule for the valve's slow first-order
 * mode, backward Euler for the stiff hydraulic damping (m K_c/A_L^2 ~ 2 us). */
typedef struct {
  const v2d_bridge_params* bp;
  double lead;               /* R tan(beta) */
  double mass, b_x, k_a;     /* spool mass, axial damping, centring spring */
  double F_c;                /* spool_friction [N] */
  int compressible;          /* oil_compressibility: p_c is a state (held over the step) */
  int cavitation;            /* cavitation: p_c >= p_v with a cavity volume */
  double p_v;                /* vapour pressure [Pa] */
  /* discovered terms (docs/physics.md 12), held over the step: a force on the slide with its
   * slope in x' (<= 0, implicit), and an inflow into the chamber [m^3/s] */
  double f_extra, f_slope, q_in;
} v2d_slide_params;

typedef struct {
  double v1;          /* spool velocity over the step [m/s] */
  double p_c;         /* chamber pressure of the step [Pa] */
  double jet;         /* flow_force: F_A - F_B of the step [N] */
  double cavity1;     /* cavitation (incompressible): V_cav at t + h [m^3] */
  double dforce_de;   /* the slide's force's slope in e at fixed v1 [N/m] */
  double dgdv;        /* the step equation's slope in v1 (< 0) [N s/m] */
} v2d_slide_result;

/* Solve the slide's step from x0, v0 with the spool angle theta_mid at t + h/2;
 * p_guess: the last step's p_c (the state when compressible); cavity0: V_cav(t);
 * v_guess: the Newton start (v2d_valve_step carries the last step's solution to this
 * step's inputs with the slopes dforce_de, dgdv). */
void v2d_slide_step(const v2d_slide_params* p, double h, double theta_mid,
                    double x0, double v0, double p_guess, double cavity0,
                    double v_guess, v2d_slide_result* out);

/* ---- one step of the whole valve -------------------------------------------------- */

/* Everything a step needs (docs/physics.md 2-3, 6; the numerics of 8). */
typedef struct {
  v2d_rotation_params rotation;
  v2d_bridge_params bridge;
  double lead, sin_beta;       /* R tan(beta), sin(beta) */
  v2d_slide_params slide;      /* slide.bp points at bridge (set by v2d_valve_step) */
  double L_V, bulk_modulus;    /* oil_compressibility's chamber */
  double tau_e, emf_gain;      /* coil_lag / voltage_drive: the currents' lag, back-EMF gain */
  int valve_experiment;        /* the spool's rotation imposed (inputs[1]) */
  int substeps;                /* of the rotation */
  double twist_armature, twist_psi;   /* v2d_twist_armature for the substep */
  int Z;                       /* rotor teeth (the discovered terms' electrical angle) */
  const double* discrepancy;   /* discovered terms (valve_discrepancy.h; docs/physics.md 12),
                                  NULL: none */
  int discrepancy_size;
} v2d_valve_params;

/* The valve's state at t_n. Velocities are MuJoCo's: each the mean over the last step
 * (q_{n+1} = q_n + h v); the rotation's last substep velocities are kept apart. */
typedef struct {
  double rotor, spool, x;            /* theta_r, theta, x */
  double w_rotor, w_spool, v;        /* the last step's mean velocities */
  double w_rotor_sub, w_spool_sub;   /* the last substep's velocities (substeps > 1) */
  double p_c;                        /* the last step's chamber pressure (the state when compressible) */
  double cavity;                     /* cavitation: V_cav */
  double emf[2];                     /* voltage_drive: the back-EMF part of the currents */
  double slide_dv;                   /* the last step's change of the slide velocity */
  double slide_theta_mid, slide_dforce_de, slide_dgdv;   /* the last slide step's theta_mid and
                                                            slopes (its Newton guess) */
  double slips, tooth_offset;        /* teeth slipped; round(Z (theta_m - theta_r) / 2 pi) */
  /* outputs of the step */
  double stepper_torque, bridge_force, jet;
  int unstable;
  double time;                       /* t_n [s] (the discovered terms' time variable) */
} v2d_valve_state;

/* Inputs of a step (the plugin's userdata): [0] the field angle's mean (slip check), [1] the
 * imposed spool angle at t + h/2 (valve experiment), [2 + 2k], [3 + 2k] the hat-weighted
 * phase currents (i_A, i_B) of substep k. Advances s by one step h: the rotation (or the
 * imposed angle), slip count, back-EMF currents, the slide's implicit step at the spool
 * angle of the step's midpoint, the positions, and the compressible chamber or the cavity
 * with the new positions. */
void v2d_valve_step(const v2d_valve_params* p, double h, const double* inputs, v2d_valve_state* s);

/* The continuous-time model of the same parameters for an ODE solver (the benchmarks'
 * solve_ivp peer): the state y = (theta_r, theta_r', theta, theta', x, x'), the field at
 * theta_m held, the ideal drive, incompressible oil (p_c by continuity at every call), and
 * the effects that enter p (frictions, load, detent, backlash, leaks, laminar orifices, the
 * jets); not the phase-current, compressible or cavitation states. Writes dy/dt. */
void v2d_valve_rhs(const v2d_valve_params* p, double theta_m, const double y[6], double dydt[6]);

/* Hat-weighted window means of the normalised phase currents (i_A, i_B) and of the
 * field angle, for windows [c_k - w, c_k + w] (weight (w - |t - c_k|)/w^2), the
 * exact input of a leapfrog step (docs/physics.md 8).
 * The field theta_m is piecewise constant: angle[j] on [bp[j], bp[j+1]),
 * j < npieces. With tau_e = 0 (ideal drive) the currents are
 * (cos Z theta_m, sin Z theta_m); with tau_e > 0 (coil_lag, and the command part of
 * voltage_drive) they follow i' = (i_cmd - i)/tau_e exactly from rest[] at t = 0,
 * rest[] before. Centres increasing. out: 3 per window (i_A, i_B, theta_m). */
void v2d_phasor_hat_means(const double* bp, const double* angle, int npieces, int Z,
                          double tau_e, const double rest[2], const double* centres,
                          int nwindows, double w, double* out);

#ifdef __cplusplus
}
#endif

#endif  /* VALVE2D_VALVE_STEP_H_ */
