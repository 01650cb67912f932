/*
 * One instance of the quadrotor FMU, knowing no FMI version: see instance.h.
 *
 * Value references index one flat array of doubles per instance.  They come from one table,
 * the ModelVariables of modelDescription.xml: fmu/build.py generates variables.h from it (the
 * GUID, VR_<NAME> for each variable, the first value reference of each causality, the names
 * and start values), and refuses a table whose value references are not 0, 1, 2, ... in order,
 * with the outputs (the 12 states, see model.h) first, then the inputs (see model.h), then the
 * parameters.  The FMI 3.0 description adds the independent variable time, VR_TIME.
 *
 * Log messages are formatted here and handed to the layer's logger already expanded; by
 * construction they never contain a '%' character.
 */
#include "instance.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_modes.h"
#include "model.h"
#include "variables.h"

/* A compile-time check (C99 has no _Static_assert): a negative array size fails the build. */
#define QR_CHECK(name, condition) typedef char qr_check_##name[(condition) ? 1 : -1]

/* qr_do_step hands the outputs to the model as its state vector and the inputs as its input
 * vector: both in model.h's order. */
QR_CHECK(outputs_are_the_states,
         VR_INPUT0 - VR_STATE0 == QR_NX && VR_X - VR_STATE0 == QR_X &&
             VR_Y - VR_STATE0 == QR_Y && VR_Z - VR_STATE0 == QR_Z &&
             VR_VX - VR_STATE0 == QR_VX && VR_VY - VR_STATE0 == QR_VY &&
             VR_VZ - VR_STATE0 == QR_VZ && VR_PHI - VR_STATE0 == QR_PHI &&
             VR_THETA - VR_STATE0 == QR_THETA && VR_PSI - VR_STATE0 == QR_PSI &&
             VR_PHI_DOT - VR_STATE0 == QR_PHI_DOT && VR_THETA_DOT - VR_STATE0 == QR_THETA_DOT &&
             VR_PSI_DOT - VR_STATE0 == QR_PSI_DOT);
QR_CHECK(inputs_are_the_model_inputs,
         VR_PARAM0 - VR_INPUT0 == QR_NU && VR_THRUST - VR_INPUT0 == QR_U1 &&
             VR_TORQUE_ROLL - VR_INPUT0 == QR_U2 && VR_TORQUE_PITCH - VR_INPUT0 == QR_U3 &&
             VR_TORQUE_YAW - VR_INPUT0 == QR_U4 &&
             VR_ROTOR_SPEED_RESIDUAL - VR_INPUT0 == QR_OMEGA_R &&
             VR_DIST_ROLL - VR_INPUT0 == QR_D_ROLL && VR_DIST_PITCH - VR_INPUT0 == QR_D_PITCH &&
             VR_DIST_YAW - VR_INPUT0 == QR_D_YAW && VR_DIST_X - VR_INPUT0 == QR_D_X &&
             VR_DIST_Y - VR_INPUT0 == QR_D_Y && VR_DIST_Z - VR_INPUT0 == QR_D_Z);

/* The parameters giving the initial position, and the state each one starts. */
#define N_INITIAL_POSITION 3u
static const unsigned kInitialPosition[N_INITIAL_POSITION][2] = {
    {VR_X0, VR_X}, {VR_Y0, VR_Y}, {VR_Z0, VR_Z}};

#define SNAPSHOT_MAGIC 0x51524631u /* "QRF1" */
#define SNAPSHOT_VERSION 1u

/* Tolerance used when comparing step sizes and communication points. */
#define REL_TOL 1e-9

/* Everything that makes up the FMU state (also the serialized form). */
typedef struct {
    unsigned int magic;
    unsigned int version;
    int mode;
    int reserved;
    double time;
    double v[NVR];
} Snapshot;

struct QrInstance {
    Snapshot s;
    QrCoeffs coeffs;
    QrHost host; /* host.name is stored right after the instance in the same allocation */
    int log_events;
    int log_warnings;
    int log_errors;
};

/* ------------------------------------------------------------------------- */
/* Logging and memory                                                         */
/* ------------------------------------------------------------------------- */

static void vlog(const QrHost *host, QrStatus status, const char *category, const char *fmt,
                 va_list ap) {
    char buf[512];
    QrHost shown = *host;
    if (shown.name == NULL) shown.name = "?";
    vsnprintf(buf, sizeof(buf), fmt, ap);
    host->api->emit(&shown, status, category, buf);
}

void qr_host_log(const QrHost *host, QrStatus status, const char *category, const char *fmt,
                 ...) {
    va_list ap;
    if (host == NULL || host->logger == NULL) return;
    if (status == QR_OK && !host->logging_on) return;
    va_start(ap, fmt);
    vlog(host, status, category, fmt, ap);
    va_end(ap);
}

/* The instance's logging: logEvents, warnings and errors each switched on or off. */
static void vlog_instance(const QrInstance *c, QrStatus status, const char *category,
                          const char *fmt, va_list ap) {
    if (c == NULL || c->host.logger == NULL) return;
    if (status == QR_OK && !c->log_events) return;
    if (status == QR_WARNING && !c->log_warnings) return;
    if (status >= QR_DISCARD && !c->log_errors) return;
    vlog(&c->host, status, category, fmt, ap);
}

static void log_message(const QrInstance *c, QrStatus status, const char *category,
                        const char *fmt, ...) QR_PRINTF(4, 5);

static void log_message(const QrInstance *c, QrStatus status, const char *category,
                        const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog_instance(c, status, category, fmt, ap);
    va_end(ap);
}

void qr_log_error(const QrInstance *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog_instance(c, QR_ERROR, QR_LOG_ERROR, fmt, ap);
    va_end(ap);
}

#define LOG_ERR qr_log_error

static void *qr_alloc(QrAllocate allocate, size_t n) {
    return allocate != NULL ? allocate(1, n) : calloc(1, n);
}

static void qr_release(QrRelease release, void *p) {
    if (p == NULL) return;
    if (release != NULL) {
        release(p);
    } else {
        free(p);
    }
}

/* ------------------------------------------------------------------------- */
/* Parameters and the initial state                                           */
/* ------------------------------------------------------------------------- */

static void params_from_instance(const QrInstance *c, QrParams *p) {
    const double *v = c->s.v;
    p->mass = v[VR_MASS];
    p->arm_length = v[VR_ARM_LENGTH];
    p->Ixx = v[VR_IXX];
    p->Iyy = v[VR_IYY];
    p->Izz = v[VR_IZZ];
    p->Jr = v[VR_JR];
    p->g = v[VR_G];
}

/* Reset the state vector to the initial state defined by the parameters. */
static void apply_initial_state(QrInstance *c) {
    unsigned i;
    for (i = 0; i < QR_NX; i++) c->s.v[VR_STATE0 + i] = 0.0;
    for (i = 0; i < N_INITIAL_POSITION; i++) {
        c->s.v[kInitialPosition[i][1]] = c->s.v[kInitialPosition[i][0]];
    }
}

/* Every variable at its start value (modelDescription.xml), the state where it starts. */
static void reset_instance(QrInstance *c) {
    QrParams p;
    memset(&c->s, 0, sizeof(c->s));
    c->s.magic = SNAPSHOT_MAGIC;
    c->s.version = SNAPSHOT_VERSION;
    c->s.mode = MODE_INSTANTIATED;
    c->s.time = 0.0;
    memcpy(c->s.v, kStart, sizeof(c->s.v));
    apply_initial_state(c);
    params_from_instance(c, &p);
    qr_coefficients(&p, &c->coeffs);
}

/* Validate all parameters; on success compute the coefficients. */
static QrStatus check_and_prepare(QrInstance *c) {
    QrParams p;
    const char *reason = NULL;
    const char *bad;
    unsigned i;

    params_from_instance(c, &p);
    bad = qr_check_params(&p, &reason);
    if (bad != NULL) {
        unsigned vr;
        for (vr = VR_PARAM0; vr < NVR; vr++) {
            if (strcmp(kNames[vr], bad) == 0) break;
        }
        LOG_ERR(c, "Invalid parameter %s = %g: %s.", bad, vr < NVR ? c->s.v[vr] : 0.0, reason);
        return QR_ERROR;
    }
    for (i = 0; i < N_INITIAL_POSITION; i++) {
        const unsigned vr = kInitialPosition[i][0];
        if (!isfinite(c->s.v[vr])) {
            LOG_ERR(c, "Invalid parameter %s = %g: must be finite.", kNames[vr], c->s.v[vr]);
            return QR_ERROR;
        }
    }
    if (!(isfinite(c->s.v[VR_H_INTERNAL]) && c->s.v[VR_H_INTERNAL] > 0.0)) {
        LOG_ERR(c, "Invalid parameter h_internal = %g: must be finite and > 0.",
                c->s.v[VR_H_INTERNAL]);
        return QR_ERROR;
    }
    qr_coefficients(&p, &c->coeffs);
    return QR_OK;
}

/* ------------------------------------------------------------------------- */
/* Life cycle                                                                 */
/* ------------------------------------------------------------------------- */

QrInstance *qr_instantiate(const QrHost *host, const char *token) {
    const QrApi *api = host->api;
    QrInstance *c;
    char *name;
    size_t len;

    if (host->name == NULL || host->name[0] == '\0') {
        qr_host_log(host, QR_ERROR, QR_LOG_ERROR, "%s: missing instance name.", api->instantiate);
        return NULL;
    }
    if (token == NULL || strcmp(token, QR_GUID) != 0) {
        qr_host_log(host, QR_ERROR, QR_LOG_ERROR, "%s: %s does not match %s.", api->instantiate,
                    api->token, QR_GUID);
        return NULL;
    }
    len = strlen(host->name);
    c = (QrInstance *)qr_alloc(host->allocate, sizeof(QrInstance) + len + 1);
    if (c == NULL) {
        qr_host_log(host, QR_ERROR, QR_LOG_ERROR, "%s: out of memory.", api->instantiate);
        return NULL;
    }
    c->host = *host;
    name = (char *)(c + 1);
    memcpy(name, host->name, len + 1);
    c->host.name = name;
    c->log_events = host->logging_on ? 1 : 0;
    c->log_warnings = 1;
    c->log_errors = 1;
    reset_instance(c);
    log_message(c, QR_OK, QR_LOG_EVENTS, "%s: instance created.", api->instantiate);
    return c;
}

void qr_free_instance(QrInstance *c) {
    if (c == NULL) return;
    qr_release(c->host.release, c);
}

QrStatus qr_set_debug_logging(QrInstance *c, int logging_on, size_t n_categories,
                              const char *const categories[]) {
    const char *function = c->host.api->set_debug_logging;
    size_t i;
    int events = 0, warnings = 0, errors = 0;

    if (n_categories == 0) {
        c->log_events = logging_on ? 1 : 0;
        return QR_OK;
    }
    if (categories == NULL) {
        LOG_ERR(c, "%s: categories is NULL.", function);
        return QR_ERROR;
    }
    for (i = 0; i < n_categories; i++) {
        const char *cat = categories[i];
        if (cat != NULL && strcmp(cat, QR_LOG_EVENTS) == 0) {
            events = 1;
        } else if (cat != NULL && strcmp(cat, QR_LOG_WARNING) == 0) {
            warnings = 1;
        } else if (cat != NULL && strcmp(cat, QR_LOG_ERROR) == 0) {
            errors = 1;
        } else {
            LOG_ERR(c, "%s: unknown log category.", function);
            return QR_ERROR;
        }
    }
    /* Listed categories are switched on or off; others keep their setting. */
    if (events) c->log_events = logging_on ? 1 : 0;
    if (warnings) c->log_warnings = logging_on ? 1 : 0;
    if (errors) c->log_errors = logging_on ? 1 : 0;
    return QR_OK;
}

static QrStatus expect_instantiated(const QrInstance *c, const char *function) {
    if (c->s.mode != MODE_INSTANTIATED) {
        LOG_ERR(c, "%s may only be called after %s.", function, c->host.api->instantiate);
        return QR_ERROR;
    }
    return QR_OK;
}

QrStatus qr_setup_experiment(QrInstance *c, const char *function, double start_time) {
    if (expect_instantiated(c, function) != QR_OK) return QR_ERROR;
    if (!isfinite(start_time)) {
        LOG_ERR(c, "%s: startTime = %g is not finite.", function, start_time);
        return QR_ERROR;
    }
    c->s.time = start_time;
    return QR_OK;
}

QrStatus qr_enter_initialization(QrInstance *c, const char *function) {
    if (expect_instantiated(c, function) != QR_OK) return QR_ERROR;
    c->s.mode = MODE_INITIALIZATION;
    return QR_OK;
}

QrStatus qr_exit_initialization(QrInstance *c) {
    QrStatus status;
    if (c->s.mode != MODE_INITIALIZATION) {
        LOG_ERR(c, "%s called outside initialization mode.", c->host.api->exit_initialization);
        return QR_ERROR;
    }
    status = check_and_prepare(c);
    if (status != QR_OK) return status; /* stays in initialization mode */
    apply_initial_state(c);
    c->s.mode = MODE_STEP_COMPLETE;
    return QR_OK;
}

QrStatus qr_terminate(QrInstance *c) {
    if (c->s.mode != MODE_STEP_COMPLETE && c->s.mode != MODE_TERMINATED) {
        LOG_ERR(c, "%s called before initialization was completed.", c->host.api->terminate);
        return QR_ERROR;
    }
    c->s.mode = MODE_TERMINATED;
    return QR_OK;
}

void qr_reset(QrInstance *c) { reset_instance(c); }

double qr_time(const QrInstance *c) { return c->s.time; }

/* ------------------------------------------------------------------------- */
/* Getting and setting variable values                                        */
/* ------------------------------------------------------------------------- */

QrStatus qr_get(QrInstance *c, const unsigned int vr[], size_t nvr, double value[]) {
    const char *function = c->host.api->get;
    size_t i;
    if (nvr == 0) return QR_OK;
    if (vr == NULL || value == NULL) {
        LOG_ERR(c, "%s: NULL argument.", function);
        return QR_ERROR;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] < NVR) {
            value[i] = c->s.v[vr[i]];
        } else if (vr[i] == VR_TIME && c->host.api->serves_time) {
            value[i] = c->s.time;
        } else {
            LOG_ERR(c, "%s: unknown value reference %u.", function, vr[i]);
            return QR_ERROR;
        }
    }
    return QR_OK;
}

QrStatus qr_set(QrInstance *c, const unsigned int vr[], size_t nvr, const double value[]) {
    const QrApi *api = c->host.api;
    size_t i;
    QrStatus status = QR_OK;
    int before_init;

    if (nvr == 0) return QR_OK;
    if (vr == NULL || value == NULL) {
        LOG_ERR(c, "%s: NULL argument.", api->set);
        return QR_ERROR;
    }
    before_init = c->s.mode == MODE_INSTANTIATED || c->s.mode == MODE_INITIALIZATION;

    /* Validate everything first so that a failing call changes nothing. */
    for (i = 0; i < nvr; i++) {
        const unsigned int r = vr[i];
        if (r == VR_TIME && api->serves_time) {
            LOG_ERR(c, "%s: time is the independent variable and cannot be set.", api->set);
            return QR_ERROR;
        }
        if (r >= NVR) {
            LOG_ERR(c, "%s: unknown value reference %u.", api->set, r);
            return QR_ERROR;
        }
        if (r < VR_INPUT0) {
            LOG_ERR(c, "%s: %s is an output and cannot be set.", api->set, kNames[r]);
            return QR_ERROR;
        }
        if (r >= VR_PARAM0 && !before_init) {
            LOG_ERR(c,
                    "%s: parameter %s has variability fixed and can only be set before %s.",
                    api->set, kNames[r], api->exit_initialization);
            return QR_ERROR;
        }
    }
    for (i = 0; i < nvr; i++) {
        const unsigned int r = vr[i];
        c->s.v[r] = value[i];
        if (r < VR_PARAM0 && !isfinite(value[i])) {
            log_message(c, QR_WARNING, QR_LOG_WARNING,
                        "%s: input %s = %g is not finite; %s will be refused until it is set "
                        "to a finite value.",
                        api->set, kNames[r], value[i], api->do_step);
            status = QR_WARNING;
        }
    }
    if (before_init) apply_initial_state(c);
    return status;
}

/* ------------------------------------------------------------------------- */
/* The step                                                                   */
/* ------------------------------------------------------------------------- */

static QrStatus step(QrInstance *c, double t, double dt) {
    const QrApi *api = c->host.api;
    const char *function = api->do_step;
    double h_internal;
    unsigned i;
    int rc;

    if (c->s.mode != MODE_STEP_COMPLETE) {
        LOG_ERR(c, "%s called outside step mode (call %s first, and not after %s).", function,
                api->exit_initialization, api->terminate);
        return QR_ERROR;
    }
    if (!isfinite(dt) || dt < 0.0) {
        LOG_ERR(c, "%s: communicationStepSize = %g must be finite and >= 0.", function, dt);
        return QR_ERROR;
    }
    if (!isfinite(t) || fabs(t - c->s.time) > REL_TOL * fmax(1.0, fabs(c->s.time))) {
        LOG_ERR(c, "%s: currentCommunicationPoint = %.17g does not match the FMU time %.17g.",
                function, t, c->s.time);
        return QR_ERROR;
    }
    if (dt == 0.0) return QR_OK;

    h_internal = c->s.v[VR_H_INTERNAL];
    if (h_internal > dt * (1.0 + REL_TOL)) {
        LOG_ERR(c, "%s: h_internal = %g s is larger than the communication step size %g s.",
                function, h_internal, dt);
        return QR_ERROR;
    }
    for (i = 0; i < QR_NU; i++) {
        const double u = c->s.v[VR_INPUT0 + i];
        if (!isfinite(u)) {
            LOG_ERR(c, "%s: input %s = %g is not finite; step refused, state unchanged.",
                    function, kNames[VR_INPUT0 + i], u);
            return QR_ERROR;
        }
    }

    rc = qr_integrate(&c->coeffs, &c->s.v[VR_STATE0], &c->s.v[VR_INPUT0], dt, h_internal);
    if (rc == -2) {
        LOG_ERR(c, "%s: communication step %g s needs too many internal steps of h_internal = "
                   "%g s.", function, dt, h_internal);
        return QR_ERROR;
    }
    if (rc != 0) {
        LOG_ERR(c, "%s: the state became non-finite during the step from t = %g; state "
                   "restored to its value before the step.", function, t);
        return QR_ERROR;
    }
    c->s.time = t + dt;
    return QR_OK;
}

QrStatus qr_do_step(QrInstance *c, double t, double dt, double *time_after) {
    const QrStatus status = step(c, t, dt);
    if (time_after != NULL) *time_after = c->s.time;
    return status;
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

static int snapshot_is_valid(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->version == SNAPSHOT_VERSION &&
           s->mode >= MODE_INSTANTIATED && s->mode <= MODE_TERMINATED;
}

/* A copy of `from` in *state, allocated unless *state already holds one. */
static QrStatus store_snapshot(QrInstance *c, const char *function, const Snapshot *from,
                               void **state) {
    Snapshot *s = (Snapshot *)*state;
    if (s == NULL) {
        s = (Snapshot *)qr_alloc(c->host.allocate, sizeof(Snapshot));
        if (s == NULL) {
            LOG_ERR(c, "%s: out of memory.", function);
            return QR_ERROR;
        }
    }
    *s = *from;
    *state = s;
    return QR_OK;
}

QrStatus qr_get_state(QrInstance *c, void **state) {
    if (state == NULL) {
        LOG_ERR(c, "%s: NULL argument.", c->host.api->get_state);
        return QR_ERROR;
    }
    return store_snapshot(c, c->host.api->get_state, &c->s, state);
}

QrStatus qr_set_state(QrInstance *c, const void *state) {
    const Snapshot *s = (const Snapshot *)state;
    if (s == NULL || !snapshot_is_valid(s)) {
        LOG_ERR(c, "%s: invalid FMU state.", c->host.api->set_state);
        return QR_ERROR;
    }
    c->s = *s;
    if (c->s.mode == MODE_STEP_COMPLETE || c->s.mode == MODE_TERMINATED) {
        if (check_and_prepare(c) != QR_OK) {
            reset_instance(c);
            return QR_ERROR;
        }
    }
    return QR_OK;
}

QrStatus qr_free_state(QrInstance *c, void **state) {
    if (state == NULL) return QR_OK;
    qr_release(c->host.release, *state);
    *state = NULL;
    return QR_OK;
}

QrStatus qr_serialized_size(QrInstance *c, size_t *size) {
    if (size == NULL) {
        LOG_ERR(c, "%s: NULL argument.", c->host.api->serialized_size);
        return QR_ERROR;
    }
    *size = sizeof(Snapshot);
    return QR_OK;
}

QrStatus qr_serialize(QrInstance *c, const void *state, void *buffer, size_t size) {
    const char *function = c->host.api->serialize;
    const Snapshot *s = (const Snapshot *)state;
    if (s == NULL || buffer == NULL || !snapshot_is_valid(s)) {
        LOG_ERR(c, "%s: invalid argument.", function);
        return QR_ERROR;
    }
    if (size < sizeof(Snapshot)) {
        LOG_ERR(c, "%s: buffer too small.", function);
        return QR_ERROR;
    }
    memcpy(buffer, s, sizeof(Snapshot));
    return QR_OK;
}

QrStatus qr_deserialize(QrInstance *c, const void *buffer, size_t size, void **state) {
    const char *function = c->host.api->deserialize;
    Snapshot tmp;
    if (buffer == NULL || state == NULL) {
        LOG_ERR(c, "%s: NULL argument.", function);
        return QR_ERROR;
    }
    if (size != sizeof(Snapshot)) {
        LOG_ERR(c, "%s: serialized state has size %lu, expected %lu.", function,
                (unsigned long)size, (unsigned long)sizeof(Snapshot));
        return QR_ERROR;
    }
    memcpy(&tmp, buffer, sizeof(Snapshot));
    if (!snapshot_is_valid(&tmp)) {
        LOG_ERR(c, "%s: not a serialized state of this FMU.", function);
        return QR_ERROR;
    }
    return store_snapshot(c, function, &tmp, state);
}

/* ------------------------------------------------------------------------- */
/* What this FMU does not provide                                             */
/* ------------------------------------------------------------------------- */

QrStatus qr_not_supported(QrInstance *c, const char *function, const char *why) {
    if (c == NULL) return QR_ERROR;
    LOG_ERR(c, "%s is not supported: %s.", function, why);
    return QR_ERROR;
}

QrStatus qr_no_variables(QrInstance *c, const char *function, size_t nvr) {
    if (c == NULL) return QR_ERROR;
    if (nvr == 0) return QR_OK;
    LOG_ERR(c, "%s: this FMU has no variables of this type.", function);
    return QR_ERROR;
}
