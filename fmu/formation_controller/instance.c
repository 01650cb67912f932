/*
 * The formation-controller FMU's instance (instance.h): variables, state machine, the step of
 * the decided schedule (docs/fmi.md, "The controller FMU") and the FMU state.
 */
#include "instance.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "c_controller_core.h"
#include "controller_variables.h"

#define CI_LOG_EVENTS "logEvents"
#define CI_LOG_WARNING "logStatusWarning"
#define CI_LOG_ERROR "logStatusError"

/* The relative tolerance of a step size against T_R and of a communication point against the
 * FMU's time. */
#define REL_TOL 1e-9
#define SNAPSHOT_MAGIC 0x43544631u /* "CTF1" */

typedef enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP_COMPLETE = 3,
    MODE_TERMINATED = 4
} Mode;

/* Everything that makes up the FMU state (also its serialized form, after a size check). */
typedef struct {
    unsigned int magic;
    unsigned int size;
    int mode;
    int reserved;
    double start_time;
    long long steps; /* communication steps done */
    double v[CI_NVR];
    ctl_t ctl;       /* ctl.config points at this library's constants: restored as it was */
} Snapshot;

struct CiInstance {
    Snapshot s;
    CiHost host;
    char name[128];
};

/* ------------------------------------------------------------------------- */
/* Logging                                                                    */
/* ------------------------------------------------------------------------- */

static void vlog(const CiHost *host, CiStatus status, const char *category, const char *fmt,
                 va_list args) {
    char message[512];
    if (host->emit == NULL) return;
    if (status == CI_OK && !host->logging_on) return;
    vsnprintf(message, sizeof(message), fmt, args);
    for (char *p = message; *p; ++p) {
        if (*p == '%') *p = ' '; /* the importer's logger may format the message again */
    }
    host->emit(host, status, category, message);
}

#if defined(__GNUC__)
#define CI_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define CI_PRINTF(a, b)
#endif

static void say(const CiHost *host, CiStatus status, const char *fmt, ...) CI_PRINTF(3, 4);
static void say(const CiHost *host, CiStatus status, const char *fmt, ...) {
    va_list args;
    const char *category = status == CI_OK        ? CI_LOG_EVENTS
                           : status == CI_WARNING ? CI_LOG_WARNING
                                                  : CI_LOG_ERROR;
    va_start(args, fmt);
    vlog(host, status, category, fmt, args);
    va_end(args);
}

#define ERR(c, ...) (say(&(c)->host, CI_ERROR, __VA_ARGS__), CI_ERROR)

/* ------------------------------------------------------------------------- */
/* Life cycle                                                                 */
/* ------------------------------------------------------------------------- */

/* The outputs of a controller that has not ticked: its (hover) target, no torque, u_c 0. */
static void publish_reset(Snapshot *s) {
    for (unsigned i = 0; i < 7; ++i) s->v[CI_VR_TARGET0 + i] = s->ctl.target[i];
    s->v[CI_VR_U0] = s->ctl.target[6];
    for (unsigned i = 0; i < 3; ++i) {
        s->v[CI_VR_U0 + 1 + i] = s->ctl.torques[i];
        s->v[CI_VR_UC0 + i] = 0.0;
    }
    s->v[CI_VR_TS_STATUS] = 0.0;
    s->v[CI_VR_RS_STATUS] = 0.0;
}

static void start(Snapshot *s) {
    memset(s, 0, sizeof(*s));
    s->magic = SNAPSHOT_MAGIC;
    s->size = (unsigned int)sizeof(Snapshot);
    s->mode = MODE_INSTANTIATED;
    memcpy(s->v, kCiStart, sizeof(s->v));
    ctl_reset(&s->ctl);
    publish_reset(s);
}

CiInstance *ci_instantiate(const CiHost *host, const char *function, const char *token) {
    CiInstance *c;
    if (token == NULL || strcmp(token, CI_GUID) != 0) {
        say(host, CI_ERROR, "%s: the token %s is not this FMU's %s.", function,
            token == NULL ? "(none)" : token, CI_GUID);
        return NULL;
    }
    if (ctl_neighbour_count != CI_N_NEIGHBOURS) {
        say(host, CI_ERROR, "%s: the controller has %d neighbours, its variables %d.", function,
            ctl_neighbour_count, CI_N_NEIGHBOURS);
        return NULL;
    }
    c = (CiInstance *)calloc(1, sizeof(CiInstance));
    if (c == NULL) {
        say(host, CI_ERROR, "%s: out of memory.", function);
        return NULL;
    }
    c->host = *host;
    snprintf(c->name, sizeof(c->name), "%s", host->name == NULL ? "?" : host->name);
    c->host.name = c->name;
    start(&c->s);
    return c;
}

void ci_free_instance(CiInstance *c) { free(c); }

void ci_set_debug_logging(CiInstance *c, int logging_on) { c->host.logging_on = logging_on; }

static CiStatus in_mode(CiInstance *c, const char *function, int mode, const char *what) {
    if (c->s.mode == mode) return CI_OK;
    return ERR(c, "%s: only %s.", function, what);
}

CiStatus ci_setup_experiment(CiInstance *c, const char *function, double start_time) {
    if (in_mode(c, function, MODE_INSTANTIATED, "after instantiation") != CI_OK) return CI_ERROR;
    if (!isfinite(start_time)) return ERR(c, "%s: the start time is not finite.", function);
    c->s.start_time = start_time;
    return CI_OK;
}

CiStatus ci_enter_initialization(CiInstance *c, const char *function) {
    if (in_mode(c, function, MODE_INSTANTIATED, "after instantiation") != CI_OK) return CI_ERROR;
    c->s.mode = MODE_INITIALIZATION;
    return CI_OK;
}

CiStatus ci_exit_initialization(CiInstance *c, const char *function) {
    if (in_mode(c, function, MODE_INITIALIZATION, "in initialization mode") != CI_OK)
        return CI_ERROR;
    c->s.mode = MODE_STEP_COMPLETE;
    return CI_OK;
}

CiStatus ci_terminate(CiInstance *c, const char *function) {
    if (c->s.mode != MODE_STEP_COMPLETE && c->s.mode != MODE_INITIALIZATION)
        return ERR(c, "%s: only after initialization.", function);
    c->s.mode = MODE_TERMINATED;
    return CI_OK;
}

void ci_reset(CiInstance *c) { start(&c->s); }

double ci_time(const CiInstance *c) {
    return c->s.start_time + (double)c->s.steps * ctl_rs_period_s;
}

/* ------------------------------------------------------------------------- */
/* Variables                                                                  */
/* ------------------------------------------------------------------------- */

static const char *kind_name(CiKind kind) { return kind == CI_REAL ? "Real" : "Integer"; }

static CiStatus check_vr(CiInstance *c, const char *function, CiKind kind, unsigned int vr) {
    if (c->host.serves_time && vr == CI_VR_TIME && kind == CI_REAL) return CI_OK;
    if (vr >= CI_NVR) return ERR(c, "%s: no variable has the value reference %u.", function, vr);
    if (kCiKind[vr] != (int)kind)
        return ERR(c, "%s: %s is not a %s variable.", function, kCiNames[vr], kind_name(kind));
    return CI_OK;
}

CiStatus ci_get(CiInstance *c, const char *function, CiKind kind, const unsigned int vr[],
                size_t nvr, double value[]) {
    if (nvr > 0 && (vr == NULL || value == NULL)) return ERR(c, "%s: NULL array.", function);
    for (size_t i = 0; i < nvr; ++i) {
        if (check_vr(c, function, kind, vr[i]) != CI_OK) return CI_ERROR;
        value[i] = vr[i] == CI_VR_TIME ? ci_time(c) : c->s.v[vr[i]];
    }
    return CI_OK;
}

CiStatus ci_set(CiInstance *c, const char *function, CiKind kind, const unsigned int vr[],
                size_t nvr, const double value[]) {
    if (c->s.mode == MODE_TERMINATED) return ERR(c, "%s: the FMU has terminated.", function);
    if (nvr > 0 && (vr == NULL || value == NULL)) return ERR(c, "%s: NULL array.", function);
    for (size_t i = 0; i < nvr; ++i) {
        if (check_vr(c, function, kind, vr[i]) != CI_OK) return CI_ERROR;
        if (vr[i] >= CI_VR_TARGET0)
            return ERR(c, "%s: %s is an output, not settable.", function, kCiNames[vr[i]]);
    }
    for (size_t i = 0; i < nvr; ++i) c->s.v[vr[i]] = value[i];
    return CI_OK;
}

/* ------------------------------------------------------------------------- */
/* The step                                                                   */
/* ------------------------------------------------------------------------- */

/* The TS tick on the inputs: the target, u_c and the TS status; CI_WARNING on a bad input. */
static CiStatus ts_tick(CiInstance *c, double t) {
    Snapshot *s = &c->s;
    double target[CTL_TARGET_SIZE], diagnostics[CTL_TS_DIAGNOSTICS_HEAD + CTL_MAX_SLACKS];
    int present[CTL_MAX_NEIGHBOURS] = {0};
    const int k = CI_N_NEIGHBOURS;
    int status;
    for (int j = 0; j < k; ++j) present[j] = s->v[CI_VR_PRESENT0 + (unsigned)j] != 0.0;
    status = ctl_ts_tick(&s->ctl, &s->v[CI_VR_STATE0], &s->v[CI_VR_REFERENCE0],
                         &s->v[CI_VR_NEIGHBOUR0], present, target, diagnostics);
    s->v[CI_VR_TS_STATUS] = (double)status;
    if (status == CTL_BAD_INPUT) {
        say(&c->host, CI_WARNING,
            "TS tick at t = %.6f s: an input is not finite (the own state, a present "
            "neighbour's position or velocity, or the reference): the last target is held.", t);
        return CI_WARNING;
    }
    for (unsigned i = 0; i < 7; ++i) s->v[CI_VR_TARGET0 + i] = target[i];
    for (unsigned i = 0; i < 3; ++i) s->v[CI_VR_UC0 + i] = diagnostics[CTL_DIAG_CONSENSUS + i];
    return CI_OK;
}

/* The RS step on the own state and the latest target: U1..U4 and the RS status. */
static CiStatus rs_step(CiInstance *c, double t) {
    Snapshot *s = &c->s;
    double torques[3];
    const int status = ctl_rs_step(&s->ctl, &s->v[CI_VR_STATE0], s->ctl.target, torques);
    s->v[CI_VR_RS_STATUS] = (double)status;
    s->v[CI_VR_U0] = s->ctl.target[6];
    if (status == CTL_BAD_INPUT) {
        say(&c->host, CI_WARNING,
            "RS step at t = %.6f s: the own state is not finite: the last torques are held.", t);
        return CI_WARNING;
    }
    for (unsigned i = 0; i < 3; ++i) s->v[CI_VR_U0 + 1 + i] = torques[i];
    return CI_OK;
}

CiStatus ci_do_step(CiInstance *c, const char *function, double t, double h) {
    const double now = ci_time(c);
    CiStatus status = CI_OK;
    if (in_mode(c, function, MODE_STEP_COMPLETE, "after initialization") != CI_OK)
        return CI_ERROR;
    if (!(fabs(h - ctl_rs_period_s) <= REL_TOL * ctl_rs_period_s))
        return ERR(c, "%s: a communication step of %.17g s; this controller steps at its "
                   "attitude-loop period T_R = %.17g s only.", function, h, ctl_rs_period_s);
    if (!(fabs(t - now) <= REL_TOL * ctl_rs_period_s * (1.0 + (double)c->s.steps)))
        return ERR(c, "%s: the communication point %.17g s is not the FMU's time %.17g s.",
                   function, t, now);
    if (c->s.steps % CI_STEPS_PER_TICK == 0) status = ts_tick(c, t);
    if (rs_step(c, t) != CI_OK) status = CI_WARNING;
    c->s.steps += 1;
    return status;
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

static int snapshot_is_valid(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->size == sizeof(Snapshot) &&
           s->mode >= MODE_INSTANTIATED && s->mode <= MODE_TERMINATED;
}

/* `from` into c, keeping the pointer to this library's constants. */
static void restore(CiInstance *c, const Snapshot *from) {
    const ctl_config_t *config = c->s.ctl.config;
    c->s = *from;
    c->s.ctl.config = config;
}

CiStatus ci_get_state(CiInstance *c, const char *function, void **state) {
    Snapshot *s;
    if (state == NULL) return ERR(c, "%s: NULL state pointer.", function);
    s = (Snapshot *)*state;
    if (s == NULL) s = (Snapshot *)malloc(sizeof(Snapshot));
    if (s == NULL) return ERR(c, "%s: out of memory.", function);
    *s = c->s;
    *state = s;
    return CI_OK;
}

CiStatus ci_set_state(CiInstance *c, const char *function, const void *state) {
    if (state == NULL || !snapshot_is_valid((const Snapshot *)state))
        return ERR(c, "%s: not a state of this FMU.", function);
    restore(c, (const Snapshot *)state);
    return CI_OK;
}

CiStatus ci_free_state(CiInstance *c, void **state) {
    (void)c;
    if (state != NULL) {
        free(*state);
        *state = NULL;
    }
    return CI_OK;
}

size_t ci_serialized_size(void) { return sizeof(Snapshot); }

CiStatus ci_serialize(CiInstance *c, const char *function, const void *state, void *buffer,
                      size_t size) {
    if (state == NULL || buffer == NULL || !snapshot_is_valid((const Snapshot *)state))
        return ERR(c, "%s: not a state of this FMU.", function);
    if (size < sizeof(Snapshot))
        return ERR(c, "%s: the buffer holds %zu bytes, a state %zu.", function, size,
                   sizeof(Snapshot));
    memcpy(buffer, state, sizeof(Snapshot));
    return CI_OK;
}

CiStatus ci_deserialize(CiInstance *c, const char *function, const void *buffer, size_t size,
                        void **state) {
    Snapshot copy;
    if (buffer == NULL || state == NULL || size != sizeof(Snapshot))
        return ERR(c, "%s: %zu bytes are not a state of this FMU.", function, size);
    memcpy(&copy, buffer, sizeof(Snapshot));
    if (!snapshot_is_valid(&copy)) return ERR(c, "%s: not a state of this FMU.", function);
    copy.ctl.config = c->s.ctl.config;
    if (*state == NULL) *state = malloc(sizeof(Snapshot));
    if (*state == NULL) return ERR(c, "%s: out of memory.", function);
    memcpy(*state, &copy, sizeof(Snapshot));
    return CI_OK;
}

CiStatus ci_not_supported(CiInstance *c, const char *function, const char *why) {
    if (c == NULL) return CI_ERROR;
    return ERR(c, "%s: not supported (%s).", function, why);
}

CiStatus ci_no_variables(CiInstance *c, const char *function, size_t nvr) {
    if (c == NULL) return CI_ERROR;
    if (nvr == 0) return CI_OK;
    return ERR(c, "%s: this FMU has no variables of this type.", function);
}
