/*
 * What a model gives the shared instance (instance.c): its state, its period, and what it does
 * at instantiation, at a reset, on a communication step and after a state restore.
 *
 * A model is one translation unit defining the ci_model_* functions below (the formation
 * controller's fmu/formation_controller/model.c, the scenario's fmu/formation_scenario/model.c).
 * The generated variables.h defines the variables (CI_GUID, CI_NVR, CI_VR_TIME, the tables
 * kCiNames, kCiKind, kCiOutput and kCiStart), includes the model's header and names its state
 * type CI_MODEL_STATE: the instance holds that state by value in its FMU state, so that a
 * saved, restored or serialized state is the model's too.
 */
#ifndef FMI_INSTANCE_MODEL_HOOKS_H
#define FMI_INSTANCE_MODEL_HOOKS_H

#include "instance.h"
#include "variables.h"

/* The model's state (what its steps change besides the variables). */
typedef CI_MODEL_STATE CiModelState;

#if defined(__GNUC__)
#define CI_PRINTF(a, b) __attribute__((format(printf, a, b)))
#else
#define CI_PRINTF(a, b)
#endif

/* A message to the host's logger, in the category of `status` (CI_OK: logEvents, only when
 * logging is on); printf-formatted, every '%' of the result replaced. */
void ci_say(const CiHost *host, CiStatus status, const char *fmt, ...) CI_PRINTF(3, 4);

/* T_R [s]: the model's period.  An importer steps it by T_R or by a whole fraction T_R / k
 * (k = 1..1000, fixed by its first step): the model's step runs on each of the k communication
 * steps of a period (ci_model_step says which). */
double ci_model_period(void);

/* Whether the compiled model agrees with its variables: CI_OK, or CI_ERROR said to the host
 * (`function` names the instantiating function); no instance is made on an error. */
CiStatus ci_model_check(const CiHost *host, const char *function);

/* A fresh model: `m` zeroed, `v` at the start values (kCiStart); writes its start outputs. */
void ci_model_reset(CiModelState *m, double v[CI_NVR]);

/* Communication step `substep` (0..substeps - 1) of period `period` (periods done before it)
 * from t, on the inputs in `v`; writes the outputs into `v` (a model that acts once a period
 * acts on its first step, on the inputs at the period's start, and holds its outputs in the
 * others).  CI_OK or CI_WARNING (said): the step is done; CI_ERROR (said, naming `function`):
 * refused, `m` and `v` unchanged, the step not counted. */
CiStatus ci_model_step(CiModelState *m, double v[CI_NVR], long long period, int substep,
                       int substeps, double t, const CiHost *host, const char *function);

/* A state restored into `m` from a copy (saved or deserialized): points whatever pointed into
 * this library's constants at the running instance's (`live`) again. */
void ci_model_relink(CiModelState *m, const CiModelState *live);

#endif /* FMI_INSTANCE_MODEL_HOOKS_H */
