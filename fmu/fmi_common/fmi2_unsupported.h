/*
 * The FMI 2.0 functions that neither the plant (fmu/quadrotor) nor the FMUs on the shared
 * instance (fmu/fmi_instance) provide, written once for both layers: the getters and setters
 * of the types without variables (Real and Integer are each layer's own), the directional
 * derivative, Model Exchange, the input and output derivatives, and the status of an
 * asynchronous step (fmi2DoStep never returns fmi2Pending).  Each answers as the function does
 * that it stands in for: an error said to the logger, or OK for a call that asks for nothing.
 *
 * This header defines the functions themselves, as part of the layer's translation unit: the
 * layer's fmi2Functions.c includes it once, after fmi2Functions.h (which exports them), and
 * defines the three hooks it declares below (not_supported, no_variables,
 * last_successful_time).
 */
#ifndef FMI_COMMON_FMI2_UNSUPPORTED_H
#define FMI_COMMON_FMI2_UNSUPPORTED_H

#include <stddef.h>

#include "fmi2Functions.h"

/* An error for `function` of the instance (none said for NULL), `why` the flag that says so. */
static fmi2Status not_supported(fmi2Component c, const char *function, const char *why);
/* OK for no value reference, else an error: the FMU has no variables of that type. */
static fmi2Status no_variables(fmi2Component c, const char *function, size_t nvr);
/* The FMU's time: the end of the last step done (of an instance, not NULL). */
static fmi2Real last_successful_time(fmi2Component c);

#define FMI2_CS_ONLY "Co-Simulation only FMU"
/* The constness of an output array. */
#define FMI2_MUTABLE

/* ------------------------------------------------------------------------- */
/* The types without variables, the directional derivative                    */
/* ------------------------------------------------------------------------- */

/* A getter (constness FMI2_MUTABLE) or setter (const) of a type without variables. */
#define FMI2_NO_VARIABLES(function, type, constness)                                \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                        constness type value[]) {                                   \
        (void)vr;                                                                   \
        (void)value;                                                                \
        return no_variables(c, #function, nvr);                                     \
    }

FMI2_NO_VARIABLES(fmi2GetBoolean, fmi2Boolean, FMI2_MUTABLE)
FMI2_NO_VARIABLES(fmi2GetString, fmi2String, FMI2_MUTABLE)
FMI2_NO_VARIABLES(fmi2SetBoolean, fmi2Boolean, const)
FMI2_NO_VARIABLES(fmi2SetString, fmi2String, const)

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
/* Model Exchange                                                             */
/* ------------------------------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    return not_supported(c, "fmi2EnterEventMode", FMI2_CS_ONLY);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *fmi2eventInfo) {
    (void)fmi2eventInfo;
    return not_supported(c, "fmi2NewDiscreteStates", FMI2_CS_ONLY);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return not_supported(c, "fmi2EnterContinuousTimeMode", FMI2_CS_ONLY);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return not_supported(c, "fmi2CompletedIntegratorStep", FMI2_CS_ONLY);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return not_supported(c, "fmi2SetTime", FMI2_CS_ONLY);
}

/* The Model Exchange functions that take an array of reals. */
#define FMI2_ME_ARRAY(function, constness)                                     \
    fmi2Status function(fmi2Component c, constness fmi2Real x[], size_t nx) { \
        (void)x;                                                              \
        (void)nx;                                                             \
        return not_supported(c, #function, FMI2_CS_ONLY);                     \
    }

FMI2_ME_ARRAY(fmi2SetContinuousStates, const)
FMI2_ME_ARRAY(fmi2GetDerivatives, FMI2_MUTABLE)
FMI2_ME_ARRAY(fmi2GetEventIndicators, FMI2_MUTABLE)
FMI2_ME_ARRAY(fmi2GetContinuousStates, FMI2_MUTABLE)
FMI2_ME_ARRAY(fmi2GetNominalsOfContinuousStates, FMI2_MUTABLE)

/* ------------------------------------------------------------------------- */
/* Co-Simulation                                                              */
/* ------------------------------------------------------------------------- */

/* The input derivatives (constness const) and the output ones (FMI2_MUTABLE): OK for none. */
#define FMI2_NO_IO_DERIVATIVES(function, constness, why)                            \
    fmi2Status function(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                        const fmi2Integer order[], constness fmi2Real value[]) {    \
        (void)vr;                                                                   \
        (void)order;                                                                \
        (void)value;                                                                \
        if (c != NULL && nvr == 0) return fmi2OK;                                   \
        return not_supported(c, #function, why);                                    \
    }

FMI2_NO_IO_DERIVATIVES(fmi2SetRealInputDerivatives, const, "canInterpolateInputs=false")
FMI2_NO_IO_DERIVATIVES(fmi2GetRealOutputDerivatives, FMI2_MUTABLE, "maxOutputDerivativeOrder=0")

fmi2Status fmi2CancelStep(fmi2Component c) {
    return not_supported(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

/* Only defined after fmi2DoStep returned fmi2Pending (it never does). */
#define FMI2_NO_STATUS(function, type)                                          \
    fmi2Status function(fmi2Component c, const fmi2StatusKind s, type *value) { \
        if (c == NULL) return fmi2Error;                                        \
        (void)s;                                                                \
        (void)value;                                                            \
        return fmi2Discard;                                                     \
    }

FMI2_NO_STATUS(fmi2GetStatus, fmi2Status)
FMI2_NO_STATUS(fmi2GetIntegerStatus, fmi2Integer)
FMI2_NO_STATUS(fmi2GetStringStatus, fmi2String)

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (c == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = last_successful_time(c);
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (c == NULL) return fmi2Error;
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

#endif /* FMI_COMMON_FMI2_UNSUPPORTED_H */
