/*
 * The shared FMU instance (instance.h): variables, state machine, the fixed communication step
 * of the model (model_hooks.h), the FMU state and the log messages.
 */
#include "instance.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_modes.h"
#include "model_hooks.h"

#define CI_LOG_EVENTS "logEvents"
#define CI_LOG_WARNING "logStatusWarning"
#define CI_LOG_ERROR "logStatusError"

/* The relative tolerance of a step size against T_R and of a communication point against the
 * FMU's time. */
#define REL_TOL 1e-9
/* The most communication steps a period T_R may be divided into. */
#define CI_MAX_SUBSTEPS 1000
#define SNAPSHOT_MAGIC 0x43544631u /* "CTF1" */

/* Everything that makes up the FMU state (also its serialized form, after a size check). */
typedef struct {
    unsigned int magic;
    unsigned int size;
    int mode;
    int reserved;
    double start_time;
    long long steps; /* communication steps done */
    long long substeps; /* communication steps per period T_R, fixed by the first (0: none yet) */
    double v[CI_NVR];
    CiModelState model; /* its pointers into this library's constants: relinked on a restore */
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

void ci_say(const CiHost *host, CiStatus status, const char *fmt, ...) {
    va_list args;
    const char *category = status == CI_OK        ? CI_LOG_EVENTS
                           : status == CI_WARNING ? CI_LOG_WARNING
                                                  : CI_LOG_ERROR;
    va_start(args, fmt);
    vlog(host, status, category, fmt, args);
    va_end(args);
}

#define ERR(c, ...) (ci_say(&(c)->host, CI_ERROR, __VA_ARGS__), CI_ERROR)

/* ------------------------------------------------------------------------- */
/* Life cycle                                                                 */
/* ------------------------------------------------------------------------- */

static void start(Snapshot *s) {
    memset(s, 0, sizeof(*s));
    s->magic = SNAPSHOT_MAGIC;
    s->size = (unsigned int)sizeof(Snapshot);
    s->mode = MODE_INSTANTIATED;
    memcpy(s->v, kCiStart, sizeof(s->v));
    ci_model_reset(&s->model, s->v);
}

CiInstance *ci_instantiate(const CiHost *host, const char *function, const char *token) {
    CiInstance *c;
    if (token == NULL || strcmp(token, CI_GUID) != 0) {
        ci_say(host, CI_ERROR, "%s: the token %s is not this FMU's %s.", function,
               token == NULL ? "(none)" : token, CI_GUID);
        return NULL;
    }
    if (ci_model_check(host, function) != CI_OK) return NULL;
    c = (CiInstance *)calloc(1, sizeof(CiInstance));
    if (c == NULL) {
        ci_say(host, CI_ERROR, "%s: out of memory.", function);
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
    const long long k = c->s.substeps > 0 ? c->s.substeps : 1;
    return c->s.start_time + (double)c->s.steps * (ci_model_period() / (double)k);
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
        if (kCiOutput[vr[i]])
            return ERR(c, "%s: %s is an output, not settable.", function, kCiNames[vr[i]]);
    }
    for (size_t i = 0; i < nvr; ++i) c->s.v[vr[i]] = value[i];
    return CI_OK;
}

/* ------------------------------------------------------------------------- */
/* The step                                                                   */
/* ------------------------------------------------------------------------- */

/* The communication steps per period that a step of h makes: k with h = T_R / k
 * (1..CI_MAX_SUBSTEPS), or 0 when h is none of them. */
static long long substeps_of(double h, double period) {
    const double ratio = period / h;
    long long k;
    if (!(ratio >= 0.5 && ratio < (double)CI_MAX_SUBSTEPS + 0.5)) return 0;
    k = (long long)floor(ratio + 0.5);
    return fabs(h * (double)k - period) <= REL_TOL * period ? k : 0;
}

CiStatus ci_do_step(CiInstance *c, const char *function, double t, double h) {
    const double now = ci_time(c), period = ci_model_period();
    long long k = c->s.substeps;
    CiStatus status;
    if (in_mode(c, function, MODE_STEP_COMPLETE, "after initialization") != CI_OK)
        return CI_ERROR;
    if (k == 0 && (k = substeps_of(h, period)) == 0)
        return ERR(c, "%s: a communication step of %.17g s; this FMU steps at its period "
                   "T_R = %.17g s or a whole fraction of it (T_R / k, k = 1..%d) only.",
                   function, h, period, CI_MAX_SUBSTEPS);
    if (!(fabs(h - period / (double)k) <= REL_TOL * period))
        return ERR(c, "%s: a communication step of %.17g s; this FMU was stepped at T_R / %lld "
                   "= %.17g s, the one step size it takes.", function, h, k, period / (double)k);
    if (!(fabs(t - now) <= REL_TOL * period * (1.0 + (double)c->s.steps)))
        return ERR(c, "%s: the communication point %.17g s is not the FMU's time %.17g s.",
                   function, t, now);
    status = ci_model_step(&c->s.model, c->s.v, c->s.steps / k, (int)(c->s.steps % k), (int)k,
                           t, &c->host, function);
    if (status == CI_OK || status == CI_WARNING) {
        c->s.steps += 1;
        c->s.substeps = k;
    }
    return status;
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

static int snapshot_is_valid(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->size == sizeof(Snapshot) &&
           s->mode >= MODE_INSTANTIATED && s->mode <= MODE_TERMINATED;
}

/* `from` into c, keeping the model's pointers into this library's constants. */
static void restore(CiInstance *c, const Snapshot *from) {
    const CiModelState live = c->s.model;
    c->s = *from;
    ci_model_relink(&c->s.model, &live);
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
    ci_model_relink(&copy.model, &c->s.model);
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
