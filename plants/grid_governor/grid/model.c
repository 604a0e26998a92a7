/*
 * Equations of the `grid14` component of power_grid_14_governor: the swing equations of plants/power_grid/model.c
 * (kept in step with it) with machine 1's mechanical power Pm1 + u[U_Pm_gov], the governor's input
 * (the swing equations are our reconstruction from the ANDES dynamic test cases; see plants/power_grid/twin.py and docs/benchmarks.md).
 * Sizes and parameter / channel offsets come from plant_config.h (generated from the twin's SPEC), the network
 * (omega_s, E, G, B) from power_grid_case.h (generated from cases/<case>.json); the glue adds the process
 * noise w_i to dx_i/dt. State x = [delta_1, omega_1, ..., delta_m, omega_m] (rad, rad/s):
 *   d delta_i/dt = omega_i
 *   d omega_i/dt = omega_s (Pm_i - Pe_i) / M_i - D_i omega_i / M_i,   Pm_1 = Pm1 + Pm_gov
 *   Pe_i = sum_j E_i E_j (G_ij cos(delta_i - delta_j) + B_ij sin(delta_i - delta_j))
 *        = c_i (G c - B s)_i + s_i (G s + B c)_i  with c = E cos(delta), s = E sin(delta)
 * Outputs: delta_i - delta_1 (i = 2..m), omega_i, Pe_i.
 */
#include <math.h>

#include "glue.h"
#include "power_grid_case.h"

#if NX != 2 * PG_M
#error "grid14: plant_config.h and power_grid_case.h disagree on the number of machines"
#endif

static void electrical_power(const double x[], double pe[]) {
    double c[PG_M], s[PG_M];
    int i, j;
    for (i = 0; i < PG_M; i++) {
        c[i] = PG_E[i] * cos(x[2 * i]);
        s[i] = PG_E[i] * sin(x[2 * i]);
    }
    for (i = 0; i < PG_M; i++) {
        const double *g = PG_G + i * PG_M;
        const double *b = PG_B + i * PG_M;
        double gc = 0.0, bs = 0.0, gs = 0.0, bc = 0.0;
        for (j = 0; j < PG_M; j++) {
            gc += g[j] * c[j];
            bs += b[j] * s[j];
            gs += g[j] * s[j];
            bc += b[j] * c[j];
        }
        pe[i] = c[i] * (gc - bs) + s[i] * (gs + bc);
    }
}

void model_derivatives(const double x[], const double p[], const double u[], double dx[]) {
    double pe[PG_M];
    int i;
    electrical_power(x, pe);
    for (i = 0; i < PG_M; i++) {
        const double M = p[PG_P_M + i], D = p[PG_P_D + i];
        const double Pm = p[PG_P_PM + i] + (i == 0 ? u[U_Pm_gov] : 0.0);   /* machine 1: the governor's change */
        const double omega = x[2 * i + 1];
        dx[2 * i] = omega;
        dx[2 * i + 1] = PG_OMEGA_S * (Pm - pe[i]) / M - D * omega / M;
    }
}

void model_outputs(const double x[], const double p[], const double u[], double y[]) {
    double pe[PG_M];
    int i;
    (void)p;
    (void)u;
    electrical_power(x, pe);
    for (i = 1; i < PG_M; i++) y[PG_Y_DELTA + i - 1] = x[2 * i] - x[0];
    for (i = 0; i < PG_M; i++) {
        y[PG_Y_OMEGA + i] = x[2 * i + 1];
        y[PG_Y_PE + i] = pe[i];
    }
}

const char *model_check_parameters(const double p[]) {
    int i;
    for (i = 0; i < PG_M; i++)
        if (!(p[PG_P_M + i] > 0.0)) return PG_M_MESSAGE[i];
    return 0;
}
