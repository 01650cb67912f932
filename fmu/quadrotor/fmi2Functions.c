/*
 * FMI 2.0 Co-Simulation glue for the quadrotor plant (model.c).
 *
 * Value references index one flat array of doubles per instance.  They come from one table,
 * the ModelVariables of modelDescription.xml: fmu/build.py generates variables.h from it (the
 * GUID, VR_<NAME> for each variable, the first value reference of each causality, the names
 * and start values), and refuses a table whose value references are not 0, 1, 2, ... in order,
 * with the outputs (the 12 states, see model.h) first, then the inputs (see model.h), then the
 * parameters.
 *
 * Log messages are formatted here and handed to the logger already expanded; by
 * construction they never contain a '%' character.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"
#include "variables.h"

/* A compile-time check (C99 has no _Static_assert): a negative array size fails the build. */
#define QR_CHECK(name, condition) typedef char qr_check_##name[(condition) ? 1 : -1]

/* fmi2DoStep hands the outputs to the model as its state vector and the inputs as its input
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

typedef enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP_COMPLETE = 3,
    MODE_TERMINATED = 4
} Mode;

/* Everything that makes up the FMU state (also the serialized form). */
typedef struct {
    unsigned int magic;
    unsigned int version;
    int mode;
    int reserved;
    double time;
    double v[NVR];
} Snapshot;

typedef struct {
    Snapshot s;
    QrCoeffs coeffs;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory release;
    fmi2ComponentEnvironment env;
    const char *name; /* stored right after the Instance in the same allocation */
    int log_events;
    int log_warnings;
    int log_errors;
} Instance;

#define LOG_EVENTS "logEvents"
#define LOG_WARNING "logStatusWarning"
#define LOG_ERROR "logStatusError"

#if defined(__GNUC__)
#define QR_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define QR_PRINTF(a, b)
#endif

static void log_message(const Instance *c, fmi2Status status, const char *category,
                        const char *fmt, ...) QR_PRINTF(4, 5);

static void log_message(const Instance *c, fmi2Status status, const char *category,
                        const char *fmt, ...) {
    char buf[512];
    va_list ap;

    if (c == NULL || c->logger == NULL) return;
    if (status == fmi2OK && !c->log_events) return;
    if (status == fmi2Warning && !c->log_warnings) return;
    if (status >= fmi2Discard && !c->log_errors) return;

    va_start(ap, fmt);
    vsnprintf(buf, sizeof(buf), fmt, ap);
    va_end(ap);
    c->logger(c->env, c->name, status, category, buf);
}

#define LOG_ERR(c, ...) log_message((c), fmi2Error, LOG_ERROR, __VA_ARGS__)

static void *qr_alloc(fmi2CallbackAllocateMemory allocate, size_t n) {
    return allocate != NULL ? allocate(1, n) : calloc(1, n);
}

static void qr_free(fmi2CallbackFreeMemory release, void *p) {
    if (p == NULL) return;
    if (release != NULL) {
        release(p);
    } else {
        free(p);
    }
}

static void params_from_instance(const Instance *c, QrParams *p) {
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
static void apply_initial_state(Instance *c) {
    unsigned i;
    for (i = 0; i < QR_NX; i++) c->s.v[VR_STATE0 + i] = 0.0;
    for (i = 0; i < N_INITIAL_POSITION; i++) {
        c->s.v[kInitialPosition[i][1]] = c->s.v[kInitialPosition[i][0]];
    }
}

/* Every variable at its start value (modelDescription.xml), the state where it starts. */
static void reset_instance(Instance *c) {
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
static fmi2Status check_and_prepare(Instance *c) {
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
        return fmi2Error;
    }
    for (i = 0; i < N_INITIAL_POSITION; i++) {
        const unsigned vr = kInitialPosition[i][0];
        if (!isfinite(c->s.v[vr])) {
            LOG_ERR(c, "Invalid parameter %s = %g: must be finite.", kNames[vr], c->s.v[vr]);
            return fmi2Error;
        }
    }
    if (!(isfinite(c->s.v[VR_H_INTERNAL]) && c->s.v[VR_H_INTERNAL] > 0.0)) {
        LOG_ERR(c, "Invalid parameter h_internal = %g: must be finite and > 0.",
                c->s.v[VR_H_INTERNAL]);
        return fmi2Error;
    }
    qr_coefficients(&p, &c->coeffs);
    return fmi2OK;
}

#define CHECK_INSTANCE(c)      \
    do {                       \
        if ((c) == NULL) {     \
            return fmi2Error;  \
        }                      \
    } while (0)

static fmi2Status not_supported(fmi2Component c, const char *function, const char *why) {
    if (c == NULL) return fmi2Error;
    LOG_ERR((Instance *)c, "%s is not supported: %s.", function, why);
    return fmi2Error;
}

/* ------------------------------------------------------------------------- */
/* Common functions                                                           */
/* ------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    int events = 0, warnings = 0, errors = 0;

    CHECK_INSTANCE(inst);
    if (nCategories == 0) {
        inst->log_events = loggingOn ? 1 : 0;
        return fmi2OK;
    }
    if (categories == NULL) {
        LOG_ERR(inst, "fmi2SetDebugLogging: categories is NULL.");
        return fmi2Error;
    }
    for (i = 0; i < nCategories; i++) {
        const char *cat = categories[i];
        if (cat != NULL && strcmp(cat, LOG_EVENTS) == 0) {
            events = 1;
        } else if (cat != NULL && strcmp(cat, LOG_WARNING) == 0) {
            warnings = 1;
        } else if (cat != NULL && strcmp(cat, LOG_ERROR) == 0) {
            errors = 1;
        } else {
            LOG_ERR(inst, "fmi2SetDebugLogging: unknown log category.");
            return fmi2Error;
        }
    }
    /* Listed categories are switched on or off; others keep their setting. */
    if (events) inst->log_events = loggingOn ? 1 : 0;
    if (warnings) inst->log_warnings = loggingOn ? 1 : 0;
    if (errors) inst->log_errors = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance tmp;
    Instance *c;
    char *name;
    size_t len;

    (void)fmuResourceLocation;
    (void)visible;

    if (functions == NULL) return NULL;

    memset(&tmp, 0, sizeof(tmp));
    tmp.logger = functions->logger;
    tmp.allocate = functions->allocateMemory;
    tmp.release = functions->freeMemory;
    tmp.env = functions->componentEnvironment;
    tmp.name = instanceName != NULL ? instanceName : "?";
    tmp.log_events = loggingOn ? 1 : 0;
    tmp.log_warnings = 1;
    tmp.log_errors = 1;

    if (instanceName == NULL || instanceName[0] == '\0') {
        LOG_ERR(&tmp, "fmi2Instantiate: missing instance name.");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        LOG_ERR(&tmp, "fmi2Instantiate: this FMU supports Co-Simulation only.");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, QR_GUID) != 0) {
        LOG_ERR(&tmp, "fmi2Instantiate: GUID does not match " QR_GUID ".");
        return NULL;
    }

    len = strlen(instanceName);
    c = (Instance *)qr_alloc(tmp.allocate, sizeof(Instance) + len + 1);
    if (c == NULL) {
        LOG_ERR(&tmp, "fmi2Instantiate: out of memory.");
        return NULL;
    }
    *c = tmp;
    name = (char *)(c + 1);
    memcpy(name, instanceName, len + 1);
    c->name = name;
    reset_instance(c);
    log_message(c, fmi2OK, LOG_EVENTS, "fmi2Instantiate: instance created.");
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL) return;
    qr_free(inst->release, inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = (Instance *)c;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(inst);
    if (inst->s.mode != MODE_INSTANTIATED) {
        LOG_ERR(inst, "fmi2SetupExperiment may only be called after fmi2Instantiate.");
        return fmi2Error;
    }
    if (!isfinite(startTime)) {
        LOG_ERR(inst, "fmi2SetupExperiment: startTime = %g is not finite.", startTime);
        return fmi2Error;
    }
    inst->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    if (inst->s.mode != MODE_INSTANTIATED) {
        LOG_ERR(inst, "fmi2EnterInitializationMode may only be called after fmi2Instantiate.");
        return fmi2Error;
    }
    inst->s.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    fmi2Status status;
    CHECK_INSTANCE(inst);
    if (inst->s.mode != MODE_INITIALIZATION) {
        LOG_ERR(inst, "fmi2ExitInitializationMode called outside initialization mode.");
        return fmi2Error;
    }
    status = check_and_prepare(inst);
    if (status != fmi2OK) return status; /* stays in initialization mode */
    apply_initial_state(inst);
    inst->s.mode = MODE_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    if (inst->s.mode != MODE_STEP_COMPLETE && inst->s.mode != MODE_TERMINATED) {
        LOG_ERR(inst, "fmi2Terminate called before initialization was completed.");
        return fmi2Error;
    }
    inst->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    reset_instance(inst);
    return fmi2OK;
}

/* ------------------------------------------------------------------------- */
/* Getting and setting variable values                                        */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    CHECK_INSTANCE(inst);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL) {
        LOG_ERR(inst, "fmi2GetReal: NULL argument.");
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= NVR) {
            LOG_ERR(inst, "fmi2GetReal: unknown value reference %u.", vr[i]);
            return fmi2Error;
        }
        value[i] = inst->s.v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    fmi2Status status = fmi2OK;
    int before_init;

    CHECK_INSTANCE(inst);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL) {
        LOG_ERR(inst, "fmi2SetReal: NULL argument.");
        return fmi2Error;
    }
    before_init = inst->s.mode == MODE_INSTANTIATED || inst->s.mode == MODE_INITIALIZATION;

    /* Validate everything first so that a failing call changes nothing. */
    for (i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        if (r >= NVR) {
            LOG_ERR(inst, "fmi2SetReal: unknown value reference %u.", r);
            return fmi2Error;
        }
        if (r < VR_INPUT0) {
            LOG_ERR(inst, "fmi2SetReal: %s is an output and cannot be set.", kNames[r]);
            return fmi2Error;
        }
        if (r >= VR_PARAM0 && !before_init) {
            LOG_ERR(inst,
                    "fmi2SetReal: parameter %s has variability fixed and can only be set "
                    "before fmi2ExitInitializationMode.",
                    kNames[r]);
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        inst->s.v[r] = value[i];
        if (r < VR_PARAM0 && !isfinite(value[i])) {
            log_message(inst, fmi2Warning, LOG_WARNING,
                        "fmi2SetReal: input %s = %g is not finite; fmi2DoStep will be refused "
                        "until it is set to a finite value.",
                        kNames[r], value[i]);
            status = fmi2Warning;
        }
    }
    if (before_init) apply_initial_state(inst);
    return status;
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr) {
    if (c == NULL) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    LOG_ERR((Instance *)c, "%s: this FMU has no variables of this type.", function);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetInteger", nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetBoolean", nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2GetString", nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetInteger", nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetBoolean", nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, "fmi2SetString", nvr);
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

static int snapshot_is_valid(const Snapshot *s) {
    return s->magic == SNAPSHOT_MAGIC && s->version == SNAPSHOT_VERSION &&
           s->mode >= MODE_INSTANTIATED && s->mode <= MODE_TERMINATED;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    Snapshot *s;
    CHECK_INSTANCE(inst);
    if (FMUstate == NULL) {
        LOG_ERR(inst, "fmi2GetFMUstate: NULL argument.");
        return fmi2Error;
    }
    s = (Snapshot *)*FMUstate;
    if (s == NULL) {
        s = (Snapshot *)qr_alloc(inst->allocate, sizeof(Snapshot));
        if (s == NULL) {
            LOG_ERR(inst, "fmi2GetFMUstate: out of memory.");
            return fmi2Error;
        }
    }
    *s = inst->s;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = (Instance *)c;
    const Snapshot *s = (const Snapshot *)FMUstate;
    CHECK_INSTANCE(inst);
    if (s == NULL || !snapshot_is_valid(s)) {
        LOG_ERR(inst, "fmi2SetFMUstate: invalid FMU state.");
        return fmi2Error;
    }
    inst->s = *s;
    if (inst->s.mode == MODE_STEP_COMPLETE || inst->s.mode == MODE_TERMINATED) {
        if (check_and_prepare(inst) != fmi2OK) {
            reset_instance(inst);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    if (FMUstate == NULL) return fmi2OK;
    qr_free(inst->release, *FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *inst = (Instance *)c;
    (void)FMUstate;
    CHECK_INSTANCE(inst);
    if (size == NULL) {
        LOG_ERR(inst, "fmi2SerializedFMUstateSize: NULL argument.");
        return fmi2Error;
    }
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    Instance *inst = (Instance *)c;
    const Snapshot *s = (const Snapshot *)FMUstate;
    CHECK_INSTANCE(inst);
    if (s == NULL || serializedState == NULL || !snapshot_is_valid(s)) {
        LOG_ERR(inst, "fmi2SerializeFMUstate: invalid argument.");
        return fmi2Error;
    }
    if (size < sizeof(Snapshot)) {
        LOG_ERR(inst, "fmi2SerializeFMUstate: buffer too small.");
        return fmi2Error;
    }
    memcpy(serializedState, s, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    Instance *inst = (Instance *)c;
    Snapshot tmp;
    Snapshot *s;
    CHECK_INSTANCE(inst);
    if (serializedState == NULL || FMUstate == NULL) {
        LOG_ERR(inst, "fmi2DeSerializeFMUstate: NULL argument.");
        return fmi2Error;
    }
    if (size != sizeof(Snapshot)) {
        LOG_ERR(inst, "fmi2DeSerializeFMUstate: serialized state has size %lu, expected %lu.",
                (unsigned long)size, (unsigned long)sizeof(Snapshot));
        return fmi2Error;
    }
    memcpy(&tmp, serializedState, sizeof(Snapshot));
    if (!snapshot_is_valid(&tmp)) {
        LOG_ERR(inst, "fmi2DeSerializeFMUstate: not a serialized state of this FMU.");
        return fmi2Error;
    }
    s = (Snapshot *)*FMUstate;
    if (s == NULL) {
        s = (Snapshot *)qr_alloc(inst->allocate, sizeof(Snapshot));
        if (s == NULL) {
            LOG_ERR(inst, "fmi2DeSerializeFMUstate: out of memory.");
            return fmi2Error;
        }
    }
    *s = tmp;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return not_supported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative=false");
}

/* ------------------------------------------------------------------------- */
/* Model Exchange (not supported)                                             */
/* ------------------------------------------------------------------------- */

#define ME_ONLY "Co-Simulation only FMU"

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return not_supported(c, "fmi2EnterEventMode", ME_ONLY);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    (void)fmi2eventInfo;
    return not_supported(c, "fmi2NewDiscreteStates", ME_ONLY);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return not_supported(c, "fmi2EnterContinuousTimeMode", ME_ONLY);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_supported(c, "fmi2CompletedIntegratorStep", ME_ONLY);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return not_supported(c, "fmi2SetTime", ME_ONLY);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return not_supported(c, "fmi2SetContinuousStates", ME_ONLY);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return not_supported(c, "fmi2GetDerivatives", ME_ONLY);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return not_supported(c, "fmi2GetEventIndicators", ME_ONLY);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return not_supported(c, "fmi2GetContinuousStates", ME_ONLY);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return not_supported(c, "fmi2GetNominalsOfContinuousStates", ME_ONLY);
}

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    if (c != NULL && nvr == 0) return fmi2OK;
    return not_supported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs=false");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)order;
    (void)value;
    if (c != NULL && nvr == 0) return fmi2OK;
    return not_supported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder=0");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = (Instance *)c;
    const double t = currentCommunicationPoint;
    const double dt = communicationStepSize;
    double h_internal;
    unsigned i;
    int rc;

    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(inst);

    if (inst->s.mode != MODE_STEP_COMPLETE) {
        LOG_ERR(inst, "fmi2DoStep called outside step mode (call fmi2ExitInitializationMode "
                      "first, and not after fmi2Terminate).");
        return fmi2Error;
    }
    if (!isfinite(dt) || dt < 0.0) {
        LOG_ERR(inst, "fmi2DoStep: communicationStepSize = %g must be finite and >= 0.", dt);
        return fmi2Error;
    }
    if (!isfinite(t) || fabs(t - inst->s.time) > REL_TOL * fmax(1.0, fabs(inst->s.time))) {
        LOG_ERR(inst, "fmi2DoStep: currentCommunicationPoint = %.17g does not match the FMU "
                      "time %.17g.", t, inst->s.time);
        return fmi2Error;
    }
    if (dt == 0.0) return fmi2OK;

    h_internal = inst->s.v[VR_H_INTERNAL];
    if (h_internal > dt * (1.0 + REL_TOL)) {
        LOG_ERR(inst, "fmi2DoStep: h_internal = %g s is larger than the communication step "
                      "size %g s.", h_internal, dt);
        return fmi2Error;
    }
    for (i = 0; i < QR_NU; i++) {
        const double u = inst->s.v[VR_INPUT0 + i];
        if (!isfinite(u)) {
            LOG_ERR(inst, "fmi2DoStep: input %s = %g is not finite; step refused, state "
                          "unchanged.", kNames[VR_INPUT0 + i], u);
            return fmi2Error;
        }
    }

    rc = qr_integrate(&inst->coeffs, &inst->s.v[VR_STATE0], &inst->s.v[VR_INPUT0], dt,
                      h_internal);
    if (rc == -2) {
        LOG_ERR(inst, "fmi2DoStep: communication step %g s needs too many internal steps of "
                      "h_internal = %g s.", dt, h_internal);
        return fmi2Error;
    }
    if (rc != 0) {
        LOG_ERR(inst, "fmi2DoStep: the state became non-finite during the step from t = %g; "
                      "state restored to its value before the step.", t);
        return fmi2Error;
    }
    inst->s.time = t + dt;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return not_supported(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    (void)s;
    (void)value;
    return fmi2Discard; /* only defined after fmi2DoStep returned fmi2Pending */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = inst->s.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *inst = (Instance *)c;
    CHECK_INSTANCE(inst);
    (void)s;
    (void)value;
    return fmi2Discard;
}
