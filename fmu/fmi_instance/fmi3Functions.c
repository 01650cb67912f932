/*
 * FMI 3.0 Co-Simulation layer of the FMUs on the shared instance (the formation controller,
 * the scenario): the fmi3 functions over the version-free instance (instance.c).
 * fmi2Functions.c is the FMI 2.0 layer over the same one.  The functions these FMUs do not
 * provide are the ones fmi3_unsupported.h writes for both FMI 3.0 layers (this one and the
 * plant's, fmu/quadrotor), over this layer's hooks below.
 */
#include <string.h>

#include "fmi3Functions.h"
#include "fmi3_unsupported.h"
#include "instance.h"

#define INSTANCE(c) ((CiInstance *)(c))
#define CHECK_INSTANCE(c)                  \
    do {                                   \
        if ((c) == NULL) return fmi3Error; \
    } while (0)

#define MAX_VALUES 1024 /* Int32 values converted per call */

static fmi3Status not_supported(fmi3Instance c, const char *function, const char *why) {
    return (fmi3Status)ci_not_supported(INSTANCE(c), function, why);
}

static fmi3Status no_variables(fmi3Instance c, const char *function, size_t nValueReferences) {
    return (fmi3Status)ci_no_variables(INSTANCE(c), function, nValueReferences);
}

static void emit(const CiHost *host, CiStatus status, const char *category,
                 const char *message) {
    ((fmi3LogMessageCallback)host->logger)(host->env, (fmi3Status)status, category, message);
}

static CiHost host_of(fmi3String instanceName, fmi3Boolean loggingOn,
                      fmi3InstanceEnvironment instanceEnvironment,
                      fmi3LogMessageCallback logMessage) {
    CiHost host;
    memset(&host, 0, sizeof(host));
    host.emit = logMessage == NULL ? NULL : emit;
    host.logger = (CiFunction)logMessage;
    host.env = instanceEnvironment;
    host.name = instanceName;
    host.logging_on = loggingOn ? 1 : 0;
    host.serves_time = 1; /* time is the independent variable of the FMI 3.0 description */
    return host;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK_INSTANCE(instance);
    ci_set_debug_logging(INSTANCE(instance), loggingOn ? 1 : 0);
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName,
                                         fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    const CiHost host = host_of(instanceName, loggingOn, instanceEnvironment, logMessage);
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* fmi3DoStep never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (host.emit != NULL)
            emit(&host, CI_ERROR, "logStatusError",
                 "fmi3InstantiateCoSimulation: this FMU has no Event Mode and no intermediate "
                 "update (hasEventMode=false, providesIntermediateUpdate=false).");
        return NULL;
    }
    return ci_instantiate(&host, "fmi3InstantiateCoSimulation", instantiationToken);
}

/* The interfaces this FMU does not implement (fmi3_unsupported.h): said to the logger, and no
 * instance. */
static fmi3Instance refuse_interface(fmi3String instanceName, fmi3Boolean loggingOn,
                                     fmi3InstanceEnvironment instanceEnvironment,
                                     fmi3LogMessageCallback logMessage, const char *function) {
    const CiHost host = host_of(instanceName, loggingOn, instanceEnvironment, logMessage);
    (void)function;
    if (host.emit != NULL)
        emit(&host, CI_ERROR, "logStatusError", "this FMU supports Co-Simulation only.");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { ci_free_instance(INSTANCE(instance)); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    static const char *const function = "fmi3EnterInitializationMode";
    CiStatus status;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK_INSTANCE(instance);
    status = ci_setup_experiment(INSTANCE(instance), function, startTime);
    if (status != CI_OK) return (fmi3Status)status;
    return (fmi3Status)ci_enter_initialization(INSTANCE(instance), function);
}

/* Without Event Mode, the FMU goes from initialization straight to Step Mode. */
fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_exit_initialization(INSTANCE(instance), "fmi3ExitInitializationMode");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_terminate(INSTANCE(instance), "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK_INSTANCE(instance);
    ci_reset(INSTANCE(instance));
    return fmi3OK;
}

/* ------------------------------------------------------------------------- */
/* Getting and setting variable values                                        */
/* ------------------------------------------------------------------------- */

/* Every variable is a scalar: one value per value reference. */
static int scalars(fmi3Instance instance, const char *function, size_t nvr, size_t nValues) {
    if (nValues == nvr && nvr <= MAX_VALUES) return 1;
    ci_not_supported(INSTANCE(instance), function,
                     "every variable is a scalar: nValues = nValueReferences, at most 1024");
    return 0;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE(instance);
    if (!scalars(instance, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    return (fmi3Status)ci_get(INSTANCE(instance), "fmi3GetFloat64", CI_REAL, valueReferences,
                              nValueReferences, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    CHECK_INSTANCE(instance);
    if (!scalars(instance, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    return (fmi3Status)ci_set(INSTANCE(instance), "fmi3SetFloat64", CI_REAL, valueReferences,
                              nValueReferences, values);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    double v[MAX_VALUES];
    CiStatus status;
    CHECK_INSTANCE(instance);
    if (!scalars(instance, "fmi3GetInt32", nValueReferences, nValues)) return fmi3Error;
    status = ci_get(INSTANCE(instance), "fmi3GetInt32", CI_INTEGER, valueReferences,
                    nValueReferences, v);
    if (status == CI_OK)
        for (size_t i = 0; i < nValueReferences; ++i) values[i] = (fmi3Int32)v[i];
    return (fmi3Status)status;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    double v[MAX_VALUES];
    CHECK_INSTANCE(instance);
    if (!scalars(instance, "fmi3SetInt32", nValueReferences, nValues)) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; ++i) v[i] = (double)values[i];
    return (fmi3Status)ci_set(INSTANCE(instance), "fmi3SetInt32", CI_INTEGER, valueReferences,
                              nValueReferences, v);
}

/* ------------------------------------------------------------------------- */
/* FMU state                                                                  */
/* ------------------------------------------------------------------------- */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_get_state(INSTANCE(instance), "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_set_state(INSTANCE(instance), "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_free_state(INSTANCE(instance), FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    (void)FMUState;
    CHECK_INSTANCE(instance);
    if (size == NULL) return fmi3Error;
    *size = ci_serialized_size();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_serialize(INSTANCE(instance), "fmi3SerializeFMUState", FMUState,
                                    serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    CHECK_INSTANCE(instance);
    return (fmi3Status)ci_deserialize(INSTANCE(instance), "fmi3DeserializeFMUState",
                                      serializedState, size, FMUState);
}

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

/* One communication step of T_R (docs/fmi.md): never an event or an early return (a step past
 * the end of a model that has one is refused with an error, not a terminateSimulation). */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    CiStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_INSTANCE(instance);
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    status = ci_do_step(INSTANCE(instance), "fmi3DoStep", currentCommunicationPoint,
                        communicationStepSize);
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = ci_time(INSTANCE(instance));
    return (fmi3Status)status;
}
