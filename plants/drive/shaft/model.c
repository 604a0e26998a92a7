/*
 * Equations of the `shaft` component: a massless spring-damper between flange a and flange b, no state
 * (names from plant_config.h, generated from plants/drive/components.py:SHAFT). Its outputs depend directly
 * on its inputs (direct feed-through; the model description declares it):
 *   twist = th_a - th_b,   tau = k twist + d (omega_a - omega_b),   tau_a = -tau (on a),   tau_b = +tau (on b)
 */
#include "glue.h"

void model_derivatives(const double x[], const double p[], const double u[], double dx[]) {
    (void)x;
    (void)p;
    (void)u;
    (void)dx;  /* no state */
}

void model_outputs(const double x[], const double p[], const double u[], double y[]) {
    (void)x;
    const double twist = u[U_th_a] - u[U_th_b];
    const double tau = p[P_k] * twist + p[P_d] * (u[U_omega_a] - u[U_omega_b]);
    y[Y_tau_a] = -tau;
    y[Y_tau_b] = tau;
    y[Y_twist] = twist;
}

const char *model_check_parameters(const double p[]) {
    (void)p;
    return 0;
}
