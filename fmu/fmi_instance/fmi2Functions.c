/*
 * FMI 2.0 Co-Simulation layer of the FMUs on the shared instance (the formation controller,
 * the scenario): the fmi2 functions over the version-free instance (instance.c).
 * fmi3Functions.c is the FMI 3.0 layer over the same one.  The functions these FMUs do not
 * provide are the ones fmi2_unsupported.h writes for both FMI 2.0 layers (this one and the
 * plant's, fmu/quadrotor), over this layer's hooks below.
 */
#include <string.h>

#include "fmi2Functions.h"
#include "fmi2_unsupported.h"
#include "instance.h"

#define INSTANCE(c) ((CiInstance *)(c))
#define CHECK(c)                           \
    do {                                   \
        if ((c) == NULL) return fmi2Error; \
    } while (0)
#define MAX_VALUES 1024 /* Integer values converted per call */

static fmi2Status not_supported(fmi2Component c, const char *function, const char *why) {
    return (fmi2Status)ci_not_supported(INSTANCE(c), function, why);
}

static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr) {
    return (fmi2Status)ci_no_variables(INSTANCE(c), function, nvr);
}

static fmi2Real last_successful_time(fmi2Component c) { return ci_time(INSTANCE(c)); }

static void emit(const CiHost *host, CiStatus status, const char *category,
                 const char *message) {
    ((fmi2CallbackLogger)host->logger)(host->env, host->name, (fmi2Status)status, category,
                                       "%s", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK(c);
    ci_set_debug_logging(INSTANCE(c), loggingOn ? 1 : 0);
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    CiHost host;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    memset(&host, 0, sizeof(host));
    host.emit = functions->logger == NULL ? NULL : emit;
    host.logger = (CiFunction)functions->logger;
    host.env = functions->componentEnvironment;
    host.name = instanceName;
    host.logging_on = loggingOn ? 1 : 0;
    if (fmuType != fmi2CoSimulation) {
        if (host.emit != NULL)
            emit(&host, CI_ERROR, "logStatusError",
                 "fmi2Instantiate: this FMU supports Co-Simulation only.");
        return NULL;
    }
    return ci_instantiate(&host, "fmi2Instantiate", fmuGUID);
}

void fmi2FreeInstance(fmi2Component c) { ci_free_instance(INSTANCE(c)); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK(c);
    return (fmi2Status)ci_setup_experiment(INSTANCE(c), "fmi2SetupExperiment", startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)ci_enter_initialization(INSTANCE(c), "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)ci_exit_initialization(INSTANCE(c), "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c);
    return (fmi2Status)ci_terminate(INSTANCE(c), "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c);
    ci_reset(INSTANCE(c));
    return fmi2OK;
}

/* ------------------------------------------------------------------------- */
/* Variables                                                                  */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK(c);
    return (fmi2Status)ci_get(INSTANCE(c), "fmi2GetReal", CI_REAL, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK(c);
    return (fmi2Status)ci_set(INSTANCE(c), "fmi2SetReal", CI_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    double v[MAX_VALUES];
    CiStatus status;
    CHECK(c);
    if (nvr > MAX_VALUES) return fmi2Error;
    status = ci_get(INSTANCE(c), "fmi2GetInteger", CI_INTEGER, vr, nvr, v);
    if (status == CI_OK)
        for (size_t i = 0; i < nvr; ++i) value[i] = (fmi2Integer)v[i];
    return (fmi2Status)status;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    double v[MAX_VALUES];
    CHECK(c);
    if (nvr > MAX_VALUES) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) v[i] = (double)value[i];
    return (fmi2Status)ci_set(INSTANCE(c), "fmi2SetInteger", CI_INTEGER, vr, nvr, v);
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)ci_get_state(INSTANCE(c), "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK(c);
    return (fmi2Status)ci_set_state(INSTANCE(c), "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)ci_free_state(INSTANCE(c), FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    CHECK(c);
    if (size == NULL) return fmi2Error;
    *size = ci_serialized_size();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK(c);
    return (fmi2Status)ci_serialize(INSTANCE(c), "fmi2SerializeFMUstate", FMUstate,
                                    serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK(c);
    return (fmi2Status)ci_deserialize(INSTANCE(c), "fmi2DeSerializeFMUstate", serializedState,
                                      size, FMUstate);
}

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    return (fmi2Status)ci_do_step(INSTANCE(c), "fmi2DoStep", currentCommunicationPoint,
                                  communicationStepSize);
}
