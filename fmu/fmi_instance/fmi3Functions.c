/*
 * FMI 3.0 Co-Simulation layer of the FMUs on the shared instance (the formation controller,
 * the scenario): the fmi3 functions over the version-free instance (instance.c).
 * fmi2Functions.c is the FMI 2.0 layer over the same one.
 */
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"

#define INSTANCE(c) ((CiInstance *)(c))
#define CHECK_INSTANCE(c)                  \
    do {                                   \
        if ((c) == NULL) return fmi3Error; \
    } while (0)

#define CS_ONLY "Co-Simulation only FMU"
#define NO_EVENT_MODE "hasEventMode=false"
#define NO_CLOCKS "this FMU has no clocks"
#define MAX_VALUES 1024 /* Int32 values converted per call */

static fmi3Status not_supported(fmi3Instance c, const char *function, const char *why) {
    return (fmi3Status)ci_not_supported(INSTANCE(c), function, why);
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

/* The interfaces this FMU does not implement: said to the logger, and no instance. */
static fmi3Instance refuse_interface(fmi3String instanceName, fmi3Boolean loggingOn,
                                     fmi3InstanceEnvironment instanceEnvironment,
                                     fmi3LogMessageCallback logMessage, const char *function) {
    const CiHost host = host_of(instanceName, loggingOn, instanceEnvironment, logMessage);
    (void)function;
    if (host.emit != NULL)
        emit(&host, CI_ERROR, "logStatusError", "this FMU supports Co-Simulation only.");
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    return refuse_interface(instanceName, loggingOn, instanceEnvironment, logMessage,
                            "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    return refuse_interface(instanceName, loggingOn, instanceEnvironment, logMessage,
                            "fmi3InstantiateScheduledExecution");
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

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    return not_supported(instance, "fmi3EnterEventMode", NO_EVENT_MODE);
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

/* The getters and setters of the types this FMU has no variables of. */
#define NO_VARIABLES(function, type, constness)                                             \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[],  \
                        size_t nValueReferences, constness type values[], size_t nValues) { \
        (void)valueReferences;                                                              \
        (void)values;                                                                       \
        (void)nValues;                                                                      \
        return (fmi3Status)ci_no_variables(INSTANCE(instance), #function, nValueReferences); \
    }
#define CI_MUTABLE

NO_VARIABLES(fmi3GetFloat32, fmi3Float32, CI_MUTABLE)
NO_VARIABLES(fmi3GetInt8, fmi3Int8, CI_MUTABLE)
NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, CI_MUTABLE)
NO_VARIABLES(fmi3GetInt16, fmi3Int16, CI_MUTABLE)
NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, CI_MUTABLE)
NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, CI_MUTABLE)
NO_VARIABLES(fmi3GetInt64, fmi3Int64, CI_MUTABLE)
NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, CI_MUTABLE)
NO_VARIABLES(fmi3GetBoolean, fmi3Boolean, CI_MUTABLE)
NO_VARIABLES(fmi3GetString, fmi3String, CI_MUTABLE)
NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
NO_VARIABLES(fmi3SetBoolean, fmi3Boolean, const)
NO_VARIABLES(fmi3SetString, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return (fmi3Status)ci_no_variables(INSTANCE(instance), "fmi3GetBinary", nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return (fmi3Status)ci_no_variables(INSTANCE(instance), "fmi3SetBinary", nValueReferences);
}

/* The clock getter and setter: no clocks. */
#define NO_CLOCK(function, constness)                                                       \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[],  \
                        size_t nValueReferences, constness fmi3Clock values[]) {            \
        (void)valueReferences;                                                              \
        (void)values;                                                                       \
        return (fmi3Status)ci_no_variables(INSTANCE(instance), #function, nValueReferences); \
    }

NO_CLOCK(fmi3GetClock, CI_MUTABLE)
NO_CLOCK(fmi3SetClock, const)

/* ------------------------------------------------------------------------- */
/* Variable dependencies and partial derivatives (not provided)               */
/* ------------------------------------------------------------------------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return not_supported(instance, "fmi3GetNumberOfVariableDependencies",
                         "providesPerElementDependencies=false");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return not_supported(instance, "fmi3GetVariableDependencies",
                         "providesPerElementDependencies=false");
}

/* The directional and the adjoint derivative. */
#define NO_DERIVATIVE(function, why)                                                        \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference unknowns[],         \
                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, \
                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],  \
                        size_t nSensitivity) {                                              \
        (void)unknowns;                                                                     \
        (void)nUnknowns;                                                                    \
        (void)knowns;                                                                       \
        (void)nKnowns;                                                                      \
        (void)seed;                                                                         \
        (void)nSeed;                                                                        \
        (void)sensitivity;                                                                  \
        (void)nSensitivity;                                                                 \
        return not_supported(instance, #function, why);                                     \
    }

NO_DERIVATIVE(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives=false")
NO_DERIVATIVE(fmi3GetAdjointDerivative, "providesAdjointDerivatives=false")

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
/* Configuration mode, clocks and discrete states (not provided)              */
/* ------------------------------------------------------------------------- */

/* The functions that take the instance only. */
#define UNSUPPORTED(function, why) \
    fmi3Status function(fmi3Instance instance) { return not_supported(instance, #function, why); }

UNSUPPORTED(fmi3EnterConfigurationMode, "this FMU has no structural parameters")
UNSUPPORTED(fmi3ExitConfigurationMode, "this FMU has no structural parameters")
UNSUPPORTED(fmi3EvaluateDiscreteStates, NO_EVENT_MODE)
UNSUPPORTED(fmi3EnterContinuousTimeMode, CS_ONLY)
UNSUPPORTED(fmi3EnterStepMode, NO_EVENT_MODE)

/* The clock intervals and shifts, in decimal or as fractions. */
#define NO_CLOCK_DECIMAL(function, constness)                                              \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, constness fmi3Float64 values[]) {         \
        (void)valueReferences;                                                             \
        (void)nValueReferences;                                                            \
        (void)values;                                                                      \
        return not_supported(instance, #function, NO_CLOCKS);                              \
    }
#define NO_CLOCK_FRACTION(function, constness)                                             \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, constness fmi3UInt64 counters[],          \
                        constness fmi3UInt64 resolutions[]) {                              \
        (void)valueReferences;                                                             \
        (void)nValueReferences;                                                            \
        (void)counters;                                                                    \
        (void)resolutions;                                                                 \
        return not_supported(instance, #function, NO_CLOCKS);                              \
    }

NO_CLOCK_DECIMAL(fmi3GetShiftDecimal, CI_MUTABLE)
NO_CLOCK_DECIMAL(fmi3SetIntervalDecimal, const)
NO_CLOCK_DECIMAL(fmi3SetShiftDecimal, const)
NO_CLOCK_FRACTION(fmi3GetShiftFraction, CI_MUTABLE)
NO_CLOCK_FRACTION(fmi3SetIntervalFraction, const)
NO_CLOCK_FRACTION(fmi3SetShiftFraction, const)

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return not_supported(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    return not_supported(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return not_supported(instance, "fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}

/* ------------------------------------------------------------------------- */
/* Model Exchange (not supported)                                             */
/* ------------------------------------------------------------------------- */

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_supported(instance, "fmi3CompletedIntegratorStep", CS_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return not_supported(instance, "fmi3SetTime", CS_ONLY);
}

/* The Model Exchange functions that take an array of Float64. */
#define ME_ARRAY(function, constness)                                                  \
    fmi3Status function(fmi3Instance instance, constness fmi3Float64 values[], size_t n) { \
        (void)values;                                                                  \
        (void)n;                                                                       \
        return not_supported(instance, #function, CS_ONLY);                            \
    }

ME_ARRAY(fmi3SetContinuousStates, const)
ME_ARRAY(fmi3GetContinuousStateDerivatives, CI_MUTABLE)
ME_ARRAY(fmi3GetEventIndicators, CI_MUTABLE)
ME_ARRAY(fmi3GetContinuousStates, CI_MUTABLE)
ME_ARRAY(fmi3GetNominalsOfContinuousStates, CI_MUTABLE)

/* The Model Exchange counts. */
#define ME_COUNT(function)                                                \
    fmi3Status function(fmi3Instance instance, size_t *count) {           \
        (void)count;                                                      \
        return not_supported(instance, #function, CS_ONLY);               \
    }

ME_COUNT(fmi3GetNumberOfEventIndicators)
ME_COUNT(fmi3GetNumberOfContinuousStates)

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    if (instance != NULL && nValueReferences == 0) return fmi3OK;
    return not_supported(instance, "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=0");
}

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

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return not_supported(instance, "fmi3ActivateModelPartition", CS_ONLY);
}
