/*
 * The formation controller on the shared instance (fmu/fmi_instance/model_hooks.h): the
 * controller of c_controller_core.h (its constants generated into controller.c) stepped on the
 * decided schedule (docs/fmi.md, "The controller FMU"): the TS ticks at the start of every
 * CI_STEPS_PER_TICK-th step (the first included) on the inputs given then, the RS at every
 * step; the outputs hold between ticks.
 */
#include "model_hooks.h"

double ci_model_period(void) { return ctl_rs_period_s; }

CiStatus ci_model_check(const CiHost *host, const char *function) {
    if (ctl_neighbour_count != CI_N_NEIGHBOURS) {
        ci_say(host, CI_ERROR, "%s: the controller has %d neighbours, its variables %d.",
               function, ctl_neighbour_count, CI_N_NEIGHBOURS);
        return CI_ERROR;
    }
    if (ctl_ts_diagnostics_size != CTL_TS_DIAGNOSTICS_HEAD + CI_N_TS_SLACKS) {
        ci_say(host, CI_ERROR, "%s: the controller reports %d slacks, its variables %d.",
               function, ctl_ts_diagnostics_size - CTL_TS_DIAGNOSTICS_HEAD, CI_N_TS_SLACKS);
        return CI_ERROR;
    }
    return CI_OK;
}

/* The outputs of a controller that has not ticked: its (hover) target, no torque, u_c 0. */
void ci_model_reset(CiModelState *m, double v[CI_NVR]) {
    ctl_reset(m);
    for (unsigned i = 0; i < 7; ++i) v[CI_VR_TARGET0 + i] = m->target[i];
    v[CI_VR_U0] = m->target[6];
    for (unsigned i = 0; i < 3; ++i) {
        v[CI_VR_U0 + 1 + i] = m->torques[i];
        v[CI_VR_UC0 + i] = 0.0;
    }
    v[CI_VR_TS_STATUS] = 0.0;
    v[CI_VR_RS_STATUS] = 0.0;
    v[CI_VR_TS_ITERATIONS] = v[CI_VR_TS_ACTIVE] = v[CI_VR_TS_COST] = 0.0;
    for (int i = 0; i < CI_N_TS_SLACKS; ++i) v[CI_VR_TS_SLACK0 + (unsigned)i] = 0.0;
}

/* The TS tick on the inputs: the target, u_c and the TS status; CI_WARNING on a bad input. */
static CiStatus ts_tick(ctl_t *ctl, double v[CI_NVR], double t, const CiHost *host) {
    double target[CTL_TARGET_SIZE], diagnostics[CTL_TS_DIAGNOSTICS_HEAD + CTL_MAX_SLACKS];
    int present[CTL_MAX_NEIGHBOURS] = {0};
    const int k = CI_N_NEIGHBOURS;
    int status;
    for (int j = 0; j < k; ++j) present[j] = v[CI_VR_PRESENT0 + (unsigned)j] != 0.0;
    status = ctl_ts_tick(ctl, &v[CI_VR_STATE0], &v[CI_VR_REFERENCE0], &v[CI_VR_NEIGHBOUR0],
                         present, target, diagnostics);
    v[CI_VR_TS_STATUS] = (double)status;
    if (status == CTL_BAD_INPUT) {
        ci_say(host, CI_WARNING,
               "TS tick at t = %.6f s: an input is not finite (the own state, a present "
               "neighbour's position or velocity, or the reference): the last target is held.",
               t);
        return CI_WARNING;
    }
    for (unsigned i = 0; i < 7; ++i) v[CI_VR_TARGET0 + i] = target[i];
    for (unsigned i = 0; i < 3; ++i) v[CI_VR_UC0 + i] = diagnostics[CTL_DIAG_CONSENSUS + i];
    v[CI_VR_TS_ITERATIONS] = diagnostics[CTL_DIAG_ITERATIONS];
    /* the active rows of the hard QP's optimum, as the library reports them: none when the
     * tick was softened (the soft QP is another problem) */
    v[CI_VR_TS_ACTIVE] = status == ST_SOFTENED ? 0.0 : diagnostics[CTL_DIAG_ACTIVE];
    v[CI_VR_TS_COST] = diagnostics[CTL_DIAG_COST];
    for (int i = 0; i < CI_N_TS_SLACKS; ++i)
        v[CI_VR_TS_SLACK0 + (unsigned)i] = diagnostics[CTL_TS_DIAGNOSTICS_HEAD + i];
    return CI_OK;
}

/* The RS step on the own state and the latest target: U1..U4 and the RS status. */
static CiStatus rs_step(ctl_t *ctl, double v[CI_NVR], double t, const CiHost *host) {
    double torques[3];
    const int status = ctl_rs_step(ctl, &v[CI_VR_STATE0], ctl->target, torques);
    v[CI_VR_RS_STATUS] = (double)status;
    v[CI_VR_U0] = ctl->target[6];
    if (status == CTL_BAD_INPUT) {
        ci_say(host, CI_WARNING,
               "RS step at t = %.6f s: the own state is not finite: the last torques are held.",
               t);
        return CI_WARNING;
    }
    for (unsigned i = 0; i < 3; ++i) v[CI_VR_U0 + 1 + i] = torques[i];
    return CI_OK;
}

CiStatus ci_model_step(CiModelState *m, double v[CI_NVR], long long period, int substep,
                       int substeps, double t, const CiHost *host, const char *function) {
    CiStatus status = CI_OK;
    (void)function; /* the controller refuses no step: a bad input is a warning */
    (void)substeps;
    if (substep != 0) return CI_OK; /* within the period its command holds */
    if (period % CI_STEPS_PER_TICK == 0) status = ts_tick(m, v, t, host);
    if (rs_step(m, v, t, host) != CI_OK) status = CI_WARNING;
    return status;
}

/* ctl.config points at this library's constants: kept as the running instance's. */
void ci_model_relink(CiModelState *m, const CiModelState *live) { m->config = live->config; }
