/*
 * Equations of the `governor` component of power_grid_14_governor (names from plant_config.h, generated from
 * plants/grid_governor/components.py:GOVERNOR): a droop governor with a first-order turbine on one machine,
 * its speed deviation omega [rad/s] in, its change of mechanical power Pg [p.u.] out (a state: no direct
 * feed-through); the glue adds the process noise w1 to dPg/dt.
 *   T dPg/dt = -Pg - omega / (omega_s R)
 */
#include "glue.h"

void model_derivatives(const double x[], const double p[], const double u[], double dx[]) {
    dx[X_Pg] = (-x[X_Pg] - u[U_omega] / (p[P_omega_s] * p[P_R])) / p[P_T];
}

void model_outputs(const double x[], const double p[], const double u[], double y[]) {
    (void)p;
    (void)u;
    y[Y_h_Pg] = x[X_Pg];
}

const char *model_check_parameters(const double p[]) {
    if (!(p[P_T] > 0.0)) return "T must be > 0 s";
    if (!(p[P_R] > 0.0)) return "R must be > 0";
    if (!(p[P_omega_s] > 0.0)) return "omega_s must be > 0 rad/s";
    return 0;
}
