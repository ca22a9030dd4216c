/* Terms outside the vocabulary: the discovered discrepancy model of the 2D
 * digital servo valve, evaluated at C speed inside the MuJoCo plugin
 * (docs/physics.md section 12).
 *
 * A discovered model is a small table of terms. Each term acts at one port
 * (a physical place where missing physics enters the model) and is
 *
 *     output_port += coefficient * basis_kind(u; p1, p2),   u = one valve variable
 *
 * with the basis of its kind (docs/physics.md 12.2):
 *
 *   LINEAR       u                      ABS          |u|
 *   SQUARE       u^2                    SIGNED_SQ    u*|u|
 *   CUBE         u^3                    TANH         tanh(u/p1)          (p1 > 0)
 *   DEADZONE     u - clip(u, -p1, p1)   SATURATION   clip(u, -p1, p1)    (p1 >= 0)
 *   SINE         sin(p1*u + p2)         (harmonics of an angle, ripple in time)
 *
 * Ports (SI): ROTOR torque on the rotor hinge [N m]; SPOOL torque on the spool
 * rotation [N m]; SLIDE force on the spool slide [N]; CHAMBER flow into the
 * controlled chamber [m^3/s]; COUPLING torque in the coupling [N m] (the spool
 * gets +T, the rotor -T, as the coupling's own spring torque). Sensor ports
 * (the true-to-measured map of theta and x) are post-processing on the
 * measured signals and live in Python (valve2d.sim.discovery.sensor).
 *
 * The table is the custom numeric "valve2d/discrepancy" of the model:
 *   [n_terms, then per term: port, kind, variable, p1, p2, coefficient]
 * written by valve2d.sim.model from the terms of a run.
 */
#ifndef VALVE2D_VALVE_DISCREPANCY_H_
#define VALVE2D_VALVE_DISCREPANCY_H_

#ifdef __cplusplus
extern "C" {
#endif

enum {
  V2D_PORT_ROTOR = 0,
  V2D_PORT_SPOOL,
  V2D_PORT_SLIDE,
  V2D_PORT_CHAMBER,
  V2D_PORT_COUPLING,
  V2D_NPORT
};

enum {
  V2D_KIND_LINEAR = 0,
  V2D_KIND_ABS,
  V2D_KIND_SQUARE,
  V2D_KIND_SIGNED_SQUARE,
  V2D_KIND_CUBE,
  V2D_KIND_TANH,
  V2D_KIND_DEADZONE,
  V2D_KIND_SATURATION,
  V2D_KIND_SINE,
  V2D_NKIND
};

/* The valve's variables a term may depend on (docs/physics.md 12.1). */
enum {
  V2D_VAR_THETA = 0,        /* spool rotation theta [rad] */
  V2D_VAR_THETA_DOT,        /* theta' [rad/s] */
  V2D_VAR_ROTOR,            /* rotor angle theta_r [rad] */
  V2D_VAR_ROTOR_DOT,        /* theta_r' [rad/s] */
  V2D_VAR_TWIST,            /* theta_r - theta [rad] */
  V2D_VAR_TWIST_DOT,        /* theta_r' - theta' [rad/s] */
  V2D_VAR_X,                /* spool displacement x [m] */
  V2D_VAR_X_DOT,            /* x' [m/s] */
  V2D_VAR_ERROR,            /* servo-screw error e = R tan(beta) theta - x [m] */
  V2D_VAR_OPENING_A,        /* h_A [m] */
  V2D_VAR_OPENING_B,        /* h_B [m] */
  V2D_VAR_PRESSURE,         /* chamber pressure p_c [Pa] */
  V2D_VAR_FIELD_ANGLE,      /* theta_m [rad] */
  V2D_VAR_ELECTRICAL_ANGLE, /* Z theta_r [rad] */
  V2D_VAR_LOAD_ANGLE,       /* Z (theta_m - theta_r) [rad] */
  V2D_VAR_CURRENT_A,        /* normalised phase current i_A [-] */
  V2D_VAR_CURRENT_B,        /* i_B [-] */
  V2D_VAR_TIME,             /* time from the start of the run [s] */
  V2D_NVAR
};

#define V2D_DISCREPANCY_MAX_TERMS 8
#define V2D_DISCREPANCY_ROW 6
#define V2D_DISCREPANCY_SIZE (1 + V2D_DISCREPANCY_MAX_TERMS * V2D_DISCREPANCY_ROW)

/* What the plugin knows at the start of a step; the derived variables (twist,
 * e, openings, electrical and load angles) are computed from it. */
typedef struct {
  double theta, theta_dot, rotor, rotor_dot, x, x_dot, pressure, field_angle;
  double current_a, current_b, time;
  double lead, cos_beta, h0, r_d;   /* R tan(beta), cos(beta), h0, r_d */
  int Z;
} v2d_discrepancy_input;

/* Port outputs of the table, and each port's slope in its own implicit
 * variable (rotor: theta_r', spool: theta', slide: x', chamber: p_c,
 * coupling: theta_r' - theta'), for the plugin's linearly implicit steps. */
typedef struct {
  double port[V2D_NPORT];
  double slope[V2D_NPORT];
} v2d_discrepancy_output;

/* basis_kind(u; p1, p2) and its derivative in u (docs/physics.md 12.2). */
double v2d_discrepancy_basis(int kind, double u, double p1, double p2, double* dbdu);

/* The valve variables of docs/physics.md 12.1 from the plugin's input. */
void v2d_discrepancy_variables(const v2d_discrepancy_input* in, double vars[V2D_NVAR]);

/* Evaluate a table (as stored in the model: table[0] = number of terms).
 * Returns the number of terms evaluated (0: nothing to add), or -1 if the
 * table is malformed (an unknown port, kind or variable). */
int v2d_discrepancy_eval(const double* table, int size, const v2d_discrepancy_input* in,
                         v2d_discrepancy_output* out);

#ifdef __cplusplus
}
#endif

#endif  /* VALVE2D_VALVE_DISCREPANCY_H_ */
