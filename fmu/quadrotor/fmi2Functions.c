/*
 * FMI 2.0 Co-Simulation layer of the quadrotor plant: the fmi2 functions over the
 * version-neutral instance (instance.c), which runs the model (model.c).  fmi3Functions.c is
 * the FMI 3.0 layer over the same instance.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

static void emit(const QrHost *host, QrStatus status, const char *category,
                 const char *message) {
    /* The message is already expanded and holds no '%' (instance.c). */
    ((fmi2CallbackLogger)host->logger)(host->env, host->name, (fmi2Status)status, category,
                                       message);
}

static const QrApi kApi = {
    emit,
    "fmi2SetDebugLogging",
    "fmi2Instantiate",
    "GUID",
    "fmi2ExitInitializationMode",
    "fmi2Terminate",
    "fmi2GetReal",
    "fmi2SetReal",
    "fmi2DoStep",
    "fmi2GetFMUstate",
    "fmi2SetFMUstate",
    "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate",
    0, /* time is no variable of the FMI 2.0 description */
};

#define INSTANCE(c) ((QrInstance *)(c))
#define CHECK_INSTANCE(c)      \
    do {                       \
        if ((c) == NULL) {     \
            return fmi2Error;  \
        }                      \
    } while (0)

static fmi2Status not_supported(fmi2Component c, const char *function, const char *why) {
    return (fmi2Status)qr_not_supported(INSTANCE(c), function, why);
}

/* ------------------------------------------------------------------------- */
/* Common functions                                                           */
/* ------------------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_set_debug_logging(INSTANCE(c), loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    QrHost host;

    (void)fmuResourceLocation;
    (void)visible;

    if (functions == NULL) return NULL;

    memset(&host, 0, sizeof(host));
    host.api = &kApi;
    host.logger = (QrFunction)functions->logger;
    host.allocate = functions->allocateMemory;
    host.release = functions->freeMemory;
    host.env = functions->componentEnvironment;
    host.name = instanceName;
    host.logging_on = loggingOn ? 1 : 0;

    if (fmuType != fmi2CoSimulation) {
        qr_host_log(&host, QR_ERROR, QR_LOG_ERROR,
                    "fmi2Instantiate: this FMU supports Co-Simulation only.");
        return NULL;
    }
    return qr_instantiate(&host, fmuGUID);
}

void fmi2FreeInstance(fmi2Component c) { qr_free_instance(INSTANCE(c)); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_setup_experiment(INSTANCE(c), "fmi2SetupExperiment", startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_enter_initialization(INSTANCE(c), "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_exit_initialization(INSTANCE(c));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_terminate(INSTANCE(c));
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK_INSTANCE(c);
    qr_reset(INSTANCE(c));
    return fmi2OK;
}

/* ------------------------------------------------------------------------- */
/* Getting and setting variable values                                        */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_get(INSTANCE(c), vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_set(INSTANCE(c), vr, nvr, value);
}

/* The getters and setters of the types this FMU has no variables of. */
#define NO_VARIABLES(function, type, constness)                                            \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,        \
                        constness type value[]) {                                          \
        (void)vr;                                                                          \
        (void)value;                                                                       \
        return (fmi2Status)qr_no_variables(INSTANCE(c), #function, nvr);                   \
    }
#define QR_MUTABLE

NO_VARIABLES(fmi2GetInteger, fmi2Integer, QR_MUTABLE)
NO_VARIABLES(fmi2GetBoolean, fmi2Boolean, QR_MUTABLE)
NO_VARIABLES(fmi2GetString, fmi2String, QR_MUTABLE)
NO_VARIABLES(fmi2SetInteger, fmi2Integer, const)
NO_VARIABLES(fmi2SetBoolean, fmi2Boolean, const)
NO_VARIABLES(fmi2SetString, fmi2String, const)

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_get_state(INSTANCE(c), FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_set_state(INSTANCE(c), FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_free_state(INSTANCE(c), FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_serialized_size(INSTANCE(c), size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_serialize(INSTANCE(c), FMUstate, serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_deserialize(INSTANCE(c), serializedState, size, FMUstate);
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

/* The Model Exchange functions that take an array of reals. */
#define ME_ARRAY(function, constness)                                   \
    fmi2Status function(fmi2Component c, constness fmi2Real x[], size_t nx) { \
        (void)x;                                                        \
        (void)nx;                                                       \
        return not_supported(c, #function, ME_ONLY);                    \
    }

ME_ARRAY(fmi2SetContinuousStates, const)
ME_ARRAY(fmi2GetDerivatives, QR_MUTABLE)
ME_ARRAY(fmi2GetEventIndicators, QR_MUTABLE)
ME_ARRAY(fmi2GetContinuousStates, QR_MUTABLE)
ME_ARRAY(fmi2GetNominalsOfContinuousStates, QR_MUTABLE)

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
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_do_step(INSTANCE(c), currentCommunicationPoint, communicationStepSize,
                                  NULL);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    return not_supported(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

/* Only defined after fmi2DoStep returned fmi2Pending (it never does). */
#define NO_STATUS(function, type)                                               \
    fmi2Status function(fmi2Component c, const fmi2StatusKind s, type *value) { \
        CHECK_INSTANCE(c);                                                      \
        (void)s;                                                                \
        (void)value;                                                            \
        return fmi2Discard;                                                     \
    }

NO_STATUS(fmi2GetStatus, fmi2Status)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer)
NO_STATUS(fmi2GetStringStatus, fmi2String)

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_INSTANCE(c);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = qr_time(INSTANCE(c));
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_INSTANCE(c);
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}
