/*
 * dcukf FMI glue, version-independent core: variable access by value reference, mode checks,
 * Model Exchange evaluation, the Co-Simulation RK4 integrator and FMU state handling.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "glue.h"

#define STATE_MAGIC "dcukfST1"
#define TOKEN_LEN 64

/* a saved FMU state: magic + token of the FMU that made it + the values */
typedef struct {
    char magic[8];
    char token[TOKEN_LEN];
    GlueValues v;
} GlueSavedState;

static const double X_START[NX_ALLOC] = X_START_VALUES;
static const double P_DEFAULT[NP] = P_DEFAULT_VALUES;

static const char *mode_name(GlueMode mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INIT: return "Initialization Mode";
    case MODE_EVENT: return "Event Mode";
    case MODE_CONTINUOUS: return "Continuous-Time Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_TERMINATED: return "Terminated";
    }
    return "unknown mode";
}

GlueInstance *glue_new(const char *name, GlueInterface iface) {
    GlueInstance *inst = (GlueInstance *)calloc(1, sizeof(GlueInstance));
    size_t len;
    if (!inst) return NULL;
    if (!name) name = "";
    len = strlen(name);
    inst->name = (char *)malloc(len + 1);
    if (!inst->name) {
        free(inst);
        return NULL;
    }
    memcpy(inst->name, name, len + 1);
    inst->iface = iface;
    glue_reset(inst);
    return inst;
}

void glue_free(GlueInstance *inst) {
    if (!inst) return;
    free(inst->fmi_callbacks);
    free(inst->name);
    free(inst);
}

void glue_reset(GlueInstance *inst) {
    memset(&inst->v, 0, sizeof(GlueValues));
    memcpy(inst->v.x, X_START, sizeof(X_START));
    memcpy(inst->v.p, P_DEFAULT, sizeof(P_DEFAULT));
    inst->v.max_step = MAX_STEP_DEFAULT;
    inst->mode = MODE_INSTANTIATED;
}

void glue_log(GlueInstance *inst, GlueStatus status, const char *fmt, ...) {
    char message[1024];
    va_list args;
    if (!inst || !inst->logger) return;
    if (status == GLUE_OK && !inst->logging_on) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof(message), fmt, args);
    va_end(args);
    inst->logger(inst, status, status == GLUE_OK ? "logAll" : "logStatusError", message);
}

GlueStatus glue_check_mode(GlueInstance *inst, const char *function, int allowed) {
    if ((int)inst->mode & allowed) return GLUE_OK;
    glue_log(inst, GLUE_ERROR, "%s is not allowed in %s.", function, mode_name(inst->mode));
    return GLUE_ERROR;
}

GlueStatus glue_check_interface(GlueInstance *inst, const char *function, GlueInterface iface) {
    if (inst->iface == iface) return GLUE_OK;
    glue_log(inst, GLUE_ERROR, "%s needs a %s instance, but this instance was instantiated for %s.", function,
             iface == GLUE_CS ? "Co-Simulation" : "Model Exchange",
             inst->iface == GLUE_CS ? "Co-Simulation" : "Model Exchange");
    return GLUE_ERROR;
}

GlueStatus glue_unsupported(GlueInstance *inst, const char *function) {
    glue_log(inst, GLUE_ERROR, "%s is not supported by this FMU.", function);
    return GLUE_ERROR;
}

GlueStatus glue_no_variables_of_type(GlueInstance *inst, const char *type, const unsigned int vr[], size_t n) {
    if (n == 0) return GLUE_OK;
    glue_log(inst, GLUE_ERROR, "this FMU has no %s variable (valueReference %u): all its variables are Real/Float64.",
             type, vr ? vr[0] : 0u);
    return GLUE_ERROR;
}

GlueStatus glue_check_parameters(GlueInstance *inst) {
    const char *problem = model_check_parameters(inst->v.p);
    if (problem) {
        glue_log(inst, GLUE_ERROR, "invalid parameters: %s", problem);
        return GLUE_ERROR;
    }
    if (!(inst->v.max_step > 0.0) || !isfinite(inst->v.max_step)) {
        glue_log(inst, GLUE_ERROR, "invalid parameter max_step = %g: it must be a finite value > 0 s.",
                 inst->v.max_step);
        return GLUE_ERROR;
    }
    return GLUE_OK;
}

static void evaluate_f(const GlueValues *v, const double x[], double dx[]) {
    int i;
    model_derivatives(x, v->p, v->u, dx);
    for (i = 0; i < NX; i++) dx[i] += v->w[i];
}

GlueStatus glue_get_real(GlueInstance *inst, const unsigned int vr[], size_t n, double values[]) {
    size_t k;
    double y[NY_ALLOC];
    double dx[NX_ALLOC];
    int have_y = 0, have_dx = 0;
    if (n > 0 && (!vr || !values)) {
        glue_log(inst, GLUE_ERROR, "get: NULL value-reference or value array.");
        return GLUE_ERROR;
    }
    for (k = 0; k < n; k++) {
        unsigned int r = vr[k];
        if (r == VR_TIME) {
            values[k] = inst->v.time;
        } else if (r >= VR_X && r < VR_X + NX) {
            values[k] = inst->v.x[r - VR_X];
        } else if (r >= VR_P && r < VR_P + NP) {
            values[k] = inst->v.p[r - VR_P];
        } else if (r == VR_MAX_STEP) {
            values[k] = inst->v.max_step;
        } else if (NU > 0 && r >= VR_U && r < VR_U + NU) {
            values[k] = inst->v.u[r - VR_U];
        } else if (r >= VR_W && r < VR_W + NX) {
            values[k] = inst->v.w[r - VR_W];
        } else if (r >= VR_Y && r < VR_Y + NY) {
            if (!have_y) {
                model_outputs(inst->v.x, inst->v.p, inst->v.u, y);
                have_y = 1;
            }
            values[k] = y[r - VR_Y];
        } else if (r >= VR_DX && r < VR_DX + NX) {
            if (!have_dx) {
                evaluate_f(&inst->v, inst->v.x, dx);
                have_dx = 1;
            }
            values[k] = dx[r - VR_DX];
        } else {
            glue_log(inst, GLUE_ERROR, "get: unknown valueReference %u (valid: 0..%u).", r, (unsigned)(VR_COUNT - 1));
            return GLUE_ERROR;
        }
    }
    return GLUE_OK;
}

GlueStatus glue_set_real(GlueInstance *inst, const unsigned int vr[], size_t n, const double values[]) {
    size_t k;
    GlueValues next;
    int params_changed = 0;
    if (n > 0 && (!vr || !values)) {
        glue_log(inst, GLUE_ERROR, "set: NULL value-reference or value array.");
        return GLUE_ERROR;
    }
    next = inst->v; /* commit only if every value is acceptable */
    for (k = 0; k < n; k++) {
        unsigned int r = vr[k];
        double value = values[k];
        if (r >= VR_X && r < VR_X + NX) {
            if (glue_check_mode(inst, "setting a state start value", MODE_INSTANTIATED | MODE_INIT) != GLUE_OK)
                return GLUE_ERROR;
            next.x[r - VR_X] = value;
        } else if ((r >= VR_P && r < VR_P + NP) || r == VR_MAX_STEP) {
            if (glue_check_mode(inst, "setting a tunable parameter",
                                MODE_INSTANTIATED | MODE_INIT | MODE_EVENT | MODE_STEP) != GLUE_OK)
                return GLUE_ERROR;
            if (r == VR_MAX_STEP) next.max_step = value;
            else next.p[r - VR_P] = value;
            params_changed = 1;
        } else if ((NU > 0 && r >= VR_U && r < VR_U + NU) || (r >= VR_W && r < VR_W + NX)) {
            if (glue_check_mode(inst, "setting an input", MODE_ANY & ~MODE_TERMINATED) != GLUE_OK)
                return GLUE_ERROR;
            if (r >= VR_W && r < VR_W + NX) next.w[r - VR_W] = value;
            else next.u[r - VR_U] = value;
        } else if (r < VR_COUNT) {
            glue_log(inst, GLUE_ERROR,
                     "set: valueReference %u is the time, a sensor output or a derivative and cannot be set.", r);
            return GLUE_ERROR;
        } else {
            glue_log(inst, GLUE_ERROR, "set: unknown valueReference %u (valid: 0..%u).", r, (unsigned)(VR_COUNT - 1));
            return GLUE_ERROR;
        }
        if (!isfinite(value)) {
            glue_log(inst, GLUE_ERROR, "set: valueReference %u got the non-finite value %g.", r, value);
            return GLUE_ERROR;
        }
    }
    if (params_changed && inst->mode != MODE_INSTANTIATED && inst->mode != MODE_INIT) {
        GlueValues saved = inst->v;
        inst->v = next;
        if (glue_check_parameters(inst) != GLUE_OK) {
            inst->v = saved;
            return GLUE_ERROR;
        }
        return GLUE_OK;
    }
    inst->v = next;
    return GLUE_OK;
}

static GlueStatus check_nx(GlueInstance *inst, const char *function, size_t nx, const void *array) {
    if (nx != NX) {
        glue_log(inst, GLUE_ERROR, "%s: got %u states, this FMU has %d.", function, (unsigned)nx, NX);
        return GLUE_ERROR;
    }
    if (!array) {
        glue_log(inst, GLUE_ERROR, "%s: NULL array.", function);
        return GLUE_ERROR;
    }
    return GLUE_OK;
}

GlueStatus glue_set_states(GlueInstance *inst, const double x[], size_t nx) {
    if (check_nx(inst, "setContinuousStates", nx, x) != GLUE_OK) return GLUE_ERROR;
    memcpy(inst->v.x, x, sizeof(double) * NX);
    return GLUE_OK;
}

GlueStatus glue_get_states(GlueInstance *inst, double x[], size_t nx) {
    if (check_nx(inst, "getContinuousStates", nx, x) != GLUE_OK) return GLUE_ERROR;
    memcpy(x, inst->v.x, sizeof(double) * NX);
    return GLUE_OK;
}

GlueStatus glue_get_derivatives(GlueInstance *inst, double dx[], size_t nx) {
    if (check_nx(inst, "getDerivatives", nx, dx) != GLUE_OK) return GLUE_ERROR;
    evaluate_f(&inst->v, inst->v.x, dx);
    return GLUE_OK;
}

GlueStatus glue_get_nominals(GlueInstance *inst, double nominals[], size_t nx) {
    int i;
    if (check_nx(inst, "getNominalsOfContinuousStates", nx, nominals) != GLUE_OK) return GLUE_ERROR;
    for (i = 0; i < NX; i++) nominals[i] = 1.0;
    return GLUE_OK;
}

GlueStatus glue_do_step(GlueInstance *inst, double t, double h) {
    const double tolerance = 1e-9 * (1.0 + fabs(inst->v.time));
    double steps, dt;
    long m, k;
    int i;
    double *x = inst->v.x;
    double k1[NX_ALLOC], k2[NX_ALLOC], k3[NX_ALLOC], k4[NX_ALLOC], tmp[NX_ALLOC];

    if (fabs(t - inst->v.time) > tolerance) {
        glue_log(inst, GLUE_ERROR,
                 "doStep: currentCommunicationPoint %.17g does not match the FMU time %.17g (tolerance %.3g s).", t,
                 inst->v.time, tolerance);
        return GLUE_ERROR;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        glue_log(inst, GLUE_ERROR, "doStep: communicationStepSize %g must be finite and > 0.", h);
        return GLUE_ERROR;
    }
    steps = ceil(h / inst->v.max_step * (1.0 - 1e-12));
    if (steps > 1e9) {
        glue_log(inst, GLUE_ERROR, "doStep: step %g s with max_step %g s needs more than 1e9 RK4 sub-steps.", h,
                 inst->v.max_step);
        return GLUE_ERROR;
    }
    m = steps < 1.0 ? 1 : (long)steps;
    dt = h / (double)m;
    for (k = 0; k < m; k++) {
        evaluate_f(&inst->v, x, k1);
        for (i = 0; i < NX; i++) tmp[i] = x[i] + 0.5 * dt * k1[i];
        evaluate_f(&inst->v, tmp, k2);
        for (i = 0; i < NX; i++) tmp[i] = x[i] + 0.5 * dt * k2[i];
        evaluate_f(&inst->v, tmp, k3);
        for (i = 0; i < NX; i++) tmp[i] = x[i] + dt * k3[i];
        evaluate_f(&inst->v, tmp, k4);
        for (i = 0; i < NX; i++) x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    inst->v.time = t + h;
    for (i = 0; i < NX; i++) {
        if (!isfinite(x[i])) {
            glue_log(inst, GLUE_ERROR, "doStep: state %d became non-finite (%g) at t = %.17g s.", i + 1, x[i],
                     inst->v.time);
            return GLUE_ERROR;
        }
    }
    return GLUE_OK;
}

GlueStatus glue_get_state(GlueInstance *inst, void **state) {
    GlueSavedState *s;
    if (!state) {
        glue_log(inst, GLUE_ERROR, "getFMUState: NULL pointer.");
        return GLUE_ERROR;
    }
    s = (GlueSavedState *)*state;
    if (!s) {
        s = (GlueSavedState *)calloc(1, sizeof(GlueSavedState));
        if (!s) {
            glue_log(inst, GLUE_ERROR, "getFMUState: out of memory.");
            return GLUE_ERROR;
        }
    }
    memcpy(s->magic, STATE_MAGIC, 8);
    strncpy(s->token, INSTANTIATION_TOKEN, TOKEN_LEN - 1);
    s->v = inst->v;
    *state = s;
    return GLUE_OK;
}

static GlueStatus check_saved(GlueInstance *inst, const GlueSavedState *s, const char *function) {
    if (!s) {
        glue_log(inst, GLUE_ERROR, "%s: NULL FMU state.", function);
        return GLUE_ERROR;
    }
    if (memcmp(s->magic, STATE_MAGIC, 8) != 0 || strncmp(s->token, INSTANTIATION_TOKEN, TOKEN_LEN) != 0) {
        glue_log(inst, GLUE_ERROR, "%s: the FMU state was not made by this FMU (%s).", function, INSTANTIATION_TOKEN);
        return GLUE_ERROR;
    }
    return GLUE_OK;
}

GlueStatus glue_set_state(GlueInstance *inst, const void *state) {
    const GlueSavedState *s = (const GlueSavedState *)state;
    if (check_saved(inst, s, "setFMUState") != GLUE_OK) return GLUE_ERROR;
    inst->v = s->v;
    return GLUE_OK;
}

GlueStatus glue_free_state(GlueInstance *inst, void **state) {
    (void)inst;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return GLUE_OK;
}

size_t glue_serialized_size(void) { return sizeof(GlueSavedState); }

GlueStatus glue_serialize(GlueInstance *inst, const void *state, char bytes[], size_t size) {
    const GlueSavedState *s = (const GlueSavedState *)state;
    if (check_saved(inst, s, "serializeFMUState") != GLUE_OK) return GLUE_ERROR;
    if (size < sizeof(GlueSavedState) || !bytes) {
        glue_log(inst, GLUE_ERROR, "serializeFMUState: buffer of %u bytes, %u needed.", (unsigned)size,
                 (unsigned)sizeof(GlueSavedState));
        return GLUE_ERROR;
    }
    memcpy(bytes, s, sizeof(GlueSavedState));
    return GLUE_OK;
}

GlueStatus glue_deserialize(GlueInstance *inst, const char bytes[], size_t size, void **state) {
    GlueSavedState tmp;
    if (!state || !bytes || size != sizeof(GlueSavedState)) {
        glue_log(inst, GLUE_ERROR, "deserializeFMUState: got %u bytes, a state of this FMU has %u.", (unsigned)size,
                 (unsigned)sizeof(GlueSavedState));
        return GLUE_ERROR;
    }
    memcpy(&tmp, bytes, sizeof(GlueSavedState));
    if (check_saved(inst, &tmp, "deserializeFMUState") != GLUE_OK) return GLUE_ERROR;
    if (!*state) {
        *state = malloc(sizeof(GlueSavedState));
        if (!*state) {
            glue_log(inst, GLUE_ERROR, "deserializeFMUState: out of memory.");
            return GLUE_ERROR;
        }
    }
    memcpy(*state, &tmp, sizeof(GlueSavedState));
    return GLUE_OK;
}
