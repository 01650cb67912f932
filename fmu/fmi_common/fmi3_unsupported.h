/*
 * The FMI 3.0 functions that neither the plant (fmu/quadrotor) nor the FMUs on the shared
 * instance (fmu/fmi_instance) provide, written once for both layers: the getters and setters
 * of the types without variables (Float64 and Int32 are each layer's own), binaries and clocks,
 * variable dependencies and partial derivatives, Event and Configuration Mode, the clock
 * intervals and shifts, Model Exchange, output derivatives and Scheduled Execution.  Each
 * answers as the function does that it stands in for: an error said to the logger, or OK for a
 * call that asks for nothing.
 *
 * This header defines the functions themselves, as part of the layer's translation unit: the
 * layer's fmi3Functions.c includes it once, after fmi3Functions.h (which exports them), and
 * defines the three hooks it declares below (not_supported, no_variables, refuse_interface).
 */
#ifndef FMI_COMMON_FMI3_UNSUPPORTED_H
#define FMI_COMMON_FMI3_UNSUPPORTED_H

#include <stddef.h>

#include "fmi3Functions.h"

/* An error for `function` of the instance (none said for NULL), `why` the flag that says so. */
static fmi3Status not_supported(fmi3Instance instance, const char *function, const char *why);
/* OK for no value reference, else an error: the FMU has no variables of that type. */
static fmi3Status no_variables(fmi3Instance instance, const char *function,
                               size_t nValueReferences);
/* No instance (said to the logger) for an interface other than Co-Simulation. */
static fmi3Instance refuse_interface(fmi3String instanceName, fmi3Boolean loggingOn,
                                     fmi3InstanceEnvironment instanceEnvironment,
                                     fmi3LogMessageCallback logMessage, const char *function);

#define FMI3_CS_ONLY "Co-Simulation only FMU"
#define FMI3_NO_EVENT_MODE "hasEventMode=false"
#define FMI3_NO_CLOCKS "this FMU has no clocks"
/* The constness of an output array. */
#define FMI3_MUTABLE

/* ------------------------------------------------------------------------- */
/* The interfaces other than Co-Simulation                                    */
/* ------------------------------------------------------------------------- */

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

/* ------------------------------------------------------------------------- */
/* The types without variables                                                */
/* ------------------------------------------------------------------------- */

/* A getter (constness FMI3_MUTABLE) or setter (const) of a type without variables. */
#define FMI3_NO_VARIABLES(function, type, constness)                                        \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[],  \
                        size_t nValueReferences, constness type values[], size_t nValues) { \
        (void)valueReferences;                                                              \
        (void)values;                                                                       \
        (void)nValues;                                                                      \
        return no_variables(instance, #function, nValueReferences);                         \
    }

FMI3_NO_VARIABLES(fmi3GetFloat32, fmi3Float32, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetInt8, fmi3Int8, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetInt16, fmi3Int16, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetInt64, fmi3Int64, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetBoolean, fmi3Boolean, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3GetString, fmi3String, FMI3_MUTABLE)
FMI3_NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
FMI3_NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
FMI3_NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
FMI3_NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
FMI3_NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
FMI3_NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
FMI3_NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
FMI3_NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
FMI3_NO_VARIABLES(fmi3SetBoolean, fmi3Boolean, const)
FMI3_NO_VARIABLES(fmi3SetString, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3GetBinary", nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return no_variables(instance, "fmi3SetBinary", nValueReferences);
}

/* The clock getter and setter: no clocks. */
#define FMI3_NO_CLOCK(function, constness)                                                 \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, constness fmi3Clock values[]) {           \
        (void)valueReferences;                                                             \
        (void)values;                                                                      \
        return no_variables(instance, #function, nValueReferences);                        \
    }

FMI3_NO_CLOCK(fmi3GetClock, FMI3_MUTABLE)
FMI3_NO_CLOCK(fmi3SetClock, const)

/* ------------------------------------------------------------------------- */
/* Variable dependencies and partial derivatives                              */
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
#define FMI3_NO_DERIVATIVE(function, why)                                                   \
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

FMI3_NO_DERIVATIVE(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives=false")
FMI3_NO_DERIVATIVE(fmi3GetAdjointDerivative, "providesAdjointDerivatives=false")

/* ------------------------------------------------------------------------- */
/* Event mode, configuration mode, clocks and discrete states                 */
/* ------------------------------------------------------------------------- */

/* The functions that take the instance only. */
#define FMI3_UNSUPPORTED(function, why) \
    fmi3Status function(fmi3Instance instance) { return not_supported(instance, #function, why); }

FMI3_UNSUPPORTED(fmi3EnterEventMode, FMI3_NO_EVENT_MODE)
FMI3_UNSUPPORTED(fmi3EnterConfigurationMode, "this FMU has no structural parameters")
FMI3_UNSUPPORTED(fmi3ExitConfigurationMode, "this FMU has no structural parameters")
FMI3_UNSUPPORTED(fmi3EvaluateDiscreteStates, FMI3_NO_EVENT_MODE)
FMI3_UNSUPPORTED(fmi3EnterContinuousTimeMode, FMI3_CS_ONLY)
FMI3_UNSUPPORTED(fmi3EnterStepMode, FMI3_NO_EVENT_MODE)

/* The clock intervals and shifts, in decimal or as fractions. */
#define FMI3_NO_CLOCK_DECIMAL(function, constness)                                         \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, constness fmi3Float64 values[]) {         \
        (void)valueReferences;                                                             \
        (void)nValueReferences;                                                            \
        (void)values;                                                                      \
        return not_supported(instance, #function, FMI3_NO_CLOCKS);                         \
    }
#define FMI3_NO_CLOCK_FRACTION(function, constness)                                        \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, constness fmi3UInt64 counters[],          \
                        constness fmi3UInt64 resolutions[]) {                              \
        (void)valueReferences;                                                             \
        (void)nValueReferences;                                                            \
        (void)counters;                                                                    \
        (void)resolutions;                                                                 \
        return not_supported(instance, #function, FMI3_NO_CLOCKS);                         \
    }

FMI3_NO_CLOCK_DECIMAL(fmi3GetShiftDecimal, FMI3_MUTABLE)
FMI3_NO_CLOCK_DECIMAL(fmi3SetIntervalDecimal, const)
FMI3_NO_CLOCK_DECIMAL(fmi3SetShiftDecimal, const)
FMI3_NO_CLOCK_FRACTION(fmi3GetShiftFraction, FMI3_MUTABLE)
FMI3_NO_CLOCK_FRACTION(fmi3SetIntervalFraction, const)
FMI3_NO_CLOCK_FRACTION(fmi3SetShiftFraction, const)

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences;
    (void)nValueReferences;
    (void)intervals;
    (void)qualifiers;
    return not_supported(instance, "fmi3GetIntervalDecimal", FMI3_NO_CLOCKS);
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
    return not_supported(instance, "fmi3GetIntervalFraction", FMI3_NO_CLOCKS);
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
    return not_supported(instance, "fmi3UpdateDiscreteStates", FMI3_NO_EVENT_MODE);
}

/* ------------------------------------------------------------------------- */
/* Model Exchange                                                             */
/* ------------------------------------------------------------------------- */

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_supported(instance, "fmi3CompletedIntegratorStep", FMI3_CS_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return not_supported(instance, "fmi3SetTime", FMI3_CS_ONLY);
}

/* The Model Exchange functions that take an array of Float64. */
#define FMI3_ME_ARRAY(function, constness)                                                  \
    fmi3Status function(fmi3Instance instance, constness fmi3Float64 values[], size_t n) { \
        (void)values;                                                                      \
        (void)n;                                                                           \
        return not_supported(instance, #function, FMI3_CS_ONLY);                           \
    }

FMI3_ME_ARRAY(fmi3SetContinuousStates, const)
FMI3_ME_ARRAY(fmi3GetContinuousStateDerivatives, FMI3_MUTABLE)
FMI3_ME_ARRAY(fmi3GetEventIndicators, FMI3_MUTABLE)
FMI3_ME_ARRAY(fmi3GetContinuousStates, FMI3_MUTABLE)
FMI3_ME_ARRAY(fmi3GetNominalsOfContinuousStates, FMI3_MUTABLE)

/* The Model Exchange counts. */
#define FMI3_ME_COUNT(function)                                       \
    fmi3Status function(fmi3Instance instance, size_t *count) {       \
        (void)count;                                                  \
        return not_supported(instance, #function, FMI3_CS_ONLY);      \
    }

FMI3_ME_COUNT(fmi3GetNumberOfEventIndicators)
FMI3_ME_COUNT(fmi3GetNumberOfContinuousStates)

/* ------------------------------------------------------------------------- */
/* Co-Simulation and Scheduled Execution                                      */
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

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return not_supported(instance, "fmi3ActivateModelPartition", FMI3_CS_ONLY);
}

#endif /* FMI_COMMON_FMI3_UNSUPPORTED_H */
