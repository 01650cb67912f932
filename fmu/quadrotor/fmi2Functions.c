/*
 * FMI 2.0 Co-Simulation layer of the quadrotor plant: the fmi2 functions over the
 * version-neutral instance (instance.c), which runs the model (model.c).  fmi3Functions.c is
 * the FMI 3.0 layer over the same instance.  The functions the plant does not provide are the
 * ones fmi2_unsupported.h writes for both FMI 2.0 layers (this one and fmu/fmi_instance's), over
 * this layer's hooks below.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_unsupported.h"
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

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr) {
    return (fmi2Status)qr_no_variables(INSTANCE(c), function, nvr);
}

static fmi2Real last_successful_time(fmi2Component c) { return qr_time(INSTANCE(c)); }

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

/* Integer, which the plant has no variables of (fmi2_unsupported.h has the other types). */
FMI2_NO_VARIABLES(fmi2GetInteger, fmi2Integer, FMI2_MUTABLE)
FMI2_NO_VARIABLES(fmi2SetInteger, fmi2Integer, const)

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

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(c);
    return (fmi2Status)qr_do_step(INSTANCE(c), currentCommunicationPoint, communicationStepSize,
                                  NULL);
}
