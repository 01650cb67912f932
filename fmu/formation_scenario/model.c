/*
 * The scenario on the shared instance (fmu/fmi_instance/model_hooks.h): from t_n = t_start +
 * n T_R (n periods done, 0 at initialization) until t_n+1 the outputs of UAV i are its
 * reference of TS tick floor(n / SCN_STEPS_PER_TICK) and its disturbance row n, for the period
 * [t_n, t_n + T_R] (docs/fmi.md, "The scenario FMU"); stepped by T_R / k, they change at the
 * period's end.  A step past the last row is refused.
 */
#include "model_hooks.h"

#include <string.h>

double ci_model_period(void) { return scn_period_s; }

CiStatus ci_model_check(const CiHost *host, const char *function) {
    if (CI_NVR == (unsigned)(SCN_N_UAVS * SCN_PER_UAV)) return CI_OK;
    ci_say(host, CI_ERROR, "%s: the scenario has %d UAVs, its variables %u.", function,
           SCN_N_UAVS, CI_NVR);
    return CI_ERROR;
}

/* The outputs of communication point n (0 <= n <= SCN_N_STEPS). */
static void publish(double v[CI_NVR], long long n) {
    const long long tick = n / SCN_STEPS_PER_TICK;
    for (long long i = 0; i < SCN_N_UAVS; ++i) {
        double *out = &v[i * SCN_PER_UAV];
        memcpy(out, &scn_references[(i * (SCN_N_TICKS + 1) + tick) * SCN_REFERENCE_SIZE],
               SCN_REFERENCE_SIZE * sizeof(double));
        memcpy(out + SCN_REFERENCE_SIZE,
               &scn_disturbances[(i * (SCN_N_STEPS + 1) + n) * SCN_DISTURBANCE_SIZE],
               SCN_DISTURBANCE_SIZE * sizeof(double));
    }
}

void ci_model_reset(CiModelState *m, double v[CI_NVR]) {
    (void)m;
    publish(v, 0);
}

CiStatus ci_model_step(CiModelState *m, double v[CI_NVR], long long period, int substep,
                       int substeps, double t, const CiHost *host, const char *function) {
    (void)m;
    if (period >= SCN_N_STEPS) {
        ci_say(host, CI_ERROR,
               "%s: the scenario ends at t = %.17g s, its %d steps of T_R = %.17g s (%.17g s) "
               "done: no step beyond it.", function, t, SCN_N_STEPS, scn_period_s,
               (double)SCN_N_STEPS * scn_period_s);
        return CI_ERROR;
    }
    if (substep == substeps - 1) publish(v, period + 1); /* row n holds over [t_n, t_n+1) */
    return CI_OK;
}

void ci_model_relink(CiModelState *m, const CiModelState *live) {
    (void)m; /* the tables are read by index: nothing points into them */
    (void)live;
}
