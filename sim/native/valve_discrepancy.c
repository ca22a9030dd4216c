/* Terms outside the vocabulary (see valve_discrepancy.h; docs/physics.md 12). */
#include "valve_discrepancy.h"

#include <math.h>
#include <string.h>

/* the variable each port's implicit treatment differentiates by */
static const int kOwnVariable[V2D_NPORT] = {V2D_VAR_ROTOR_DOT, V2D_VAR_THETA_DOT, V2D_VAR_X_DOT,
                                            V2D_VAR_PRESSURE, V2D_VAR_TWIST_DOT};

static double clip(double v, double lo, double hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}

double v2d_discrepancy_basis(int kind, double u, double p1, double p2, double* dbdu) {
  double b = 0.0, d = 0.0;
  switch (kind) {
    case V2D_KIND_LINEAR: b = u; d = 1.0; break;
    case V2D_KIND_ABS: b = fabs(u); d = u > 0.0 ? 1.0 : (u < 0.0 ? -1.0 : 0.0); break;
    case V2D_KIND_SQUARE: b = u * u; d = 2.0 * u; break;
    case V2D_KIND_SIGNED_SQUARE: b = u * fabs(u); d = 2.0 * fabs(u); break;
    case V2D_KIND_CUBE: b = u * u * u; d = 3.0 * u * u; break;
    case V2D_KIND_TANH:
      if (p1 > 0.0) {
        double t = tanh(u / p1);
        b = t;
        d = (1.0 - t * t) / p1;
      } else {
        b = u > 0.0 ? 1.0 : (u < 0.0 ? -1.0 : 0.0);
      }
      break;
    case V2D_KIND_DEADZONE:
      b = u - clip(u, -p1, p1);
      d = fabs(u) > p1 ? 1.0 : 0.0;
      break;
    case V2D_KIND_SATURATION:
      b = clip(u, -p1, p1);
      d = fabs(u) > p1 ? 0.0 : 1.0;
      break;
    case V2D_KIND_SINE: b = sin(p1 * u + p2); d = p1 * cos(p1 * u + p2); break;
    default: break;
  }
  if (dbdu) *dbdu = d;
  return b;
}

void v2d_discrepancy_variables(const v2d_discrepancy_input* in, double vars[V2D_NVAR]) {
  double e = in->lead * in->theta - in->x;
  vars[V2D_VAR_THETA] = in->theta;
  vars[V2D_VAR_THETA_DOT] = in->theta_dot;
  vars[V2D_VAR_ROTOR] = in->rotor;
  vars[V2D_VAR_ROTOR_DOT] = in->rotor_dot;
  vars[V2D_VAR_TWIST] = in->rotor - in->theta;
  vars[V2D_VAR_TWIST_DOT] = in->rotor_dot - in->theta_dot;
  vars[V2D_VAR_X] = in->x;
  vars[V2D_VAR_X_DOT] = in->x_dot;
  vars[V2D_VAR_ERROR] = e;
  /* opening heights of docs/physics.md section 3 */
  vars[V2D_VAR_OPENING_A] = clip(in->h0 + e * in->cos_beta, 0.0, 2.0 * in->r_d);
  vars[V2D_VAR_OPENING_B] = clip(in->h0 - e * in->cos_beta, 0.0, 2.0 * in->r_d);
  vars[V2D_VAR_PRESSURE] = in->pressure;
  vars[V2D_VAR_FIELD_ANGLE] = in->field_angle;
  vars[V2D_VAR_ELECTRICAL_ANGLE] = in->Z * in->rotor;
  vars[V2D_VAR_LOAD_ANGLE] = in->Z * (in->field_angle - in->rotor);
  vars[V2D_VAR_CURRENT_A] = in->current_a;
  vars[V2D_VAR_CURRENT_B] = in->current_b;
  vars[V2D_VAR_TIME] = in->time;
}

int v2d_discrepancy_eval(const double* table, int size, const v2d_discrepancy_input* in,
                         v2d_discrepancy_output* out) {
  memset(out, 0, sizeof(*out));
  if (!table || size < 1) return 0;
  int n = (int)lrint(table[0]);
  if (n <= 0) return 0;
  if (n > V2D_DISCREPANCY_MAX_TERMS || 1 + n * V2D_DISCREPANCY_ROW > size) return -1;
  double vars[V2D_NVAR];
  v2d_discrepancy_variables(in, vars);
  for (int k = 0; k < n; k++) {
    const double* row = table + 1 + k * V2D_DISCREPANCY_ROW;
    int port = (int)lrint(row[0]), kind = (int)lrint(row[1]), var = (int)lrint(row[2]);
    if (port < 0 || port >= V2D_NPORT || kind < 0 || kind >= V2D_NKIND || var < 0 ||
        var >= V2D_NVAR) {
      memset(out, 0, sizeof(*out));
      return -1;
    }
    double dbdu;
    double b = v2d_discrepancy_basis(kind, vars[var], row[3], row[4], &dbdu);
    out->port[port] += row[5] * b;
    if (var == kOwnVariable[port]) out->slope[port] += row[5] * dbdu;
  }
  return n;
}
