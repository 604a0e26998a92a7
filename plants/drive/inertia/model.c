/*
 * Equations of the `inertia` component: one rigid inertia J driven by the torques of the shafts on its left
 * and right flanges and an external torque u (names from plant_config.h, generated from
 * plants/drive/components.py:INERTIA); the glue adds the process noise w_i to dx_i/dt.
 *   dth/dt = omega,   J domega/dt = tau_l + tau_r + u
 */
#include "glue.h"

void model_derivatives(const double x[], const double p[], const double u[], double dx[]) {
    dx[X_th] = x[X_omega];
    dx[X_omega] = (u[U_tau_l] + u[U_tau_r] + u[U_u]) / p[P_J];
}

void model_outputs(const double x[], const double p[], const double u[], double y[]) {
    (void)x;
    (void)p;
    (void)u;
    (void)y;  /* no outputs beyond the states th and omega */
}

const char *model_check_parameters(const double p[]) {
    if (!(p[P_J] > 0.0)) return "J must be > 0 kg.m2";
    return 0;
}
