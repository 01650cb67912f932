/*
 * The states of the FMI Co-Simulation state machine that both instances walk through, the
 * plant's (fmu/quadrotor/instance.c) and the shared one (fmu/fmi_instance/instance.c): the same
 * in FMI 2.0 and 3.0, as these FMUs have no Event Mode and no Configuration Mode.  Each
 * instance keeps its mode as an int in its FMU state, so the values are part of the serialized
 * form: never renumber them.
 */
#ifndef FMI_COMMON_FMI_MODES_H
#define FMI_COMMON_FMI_MODES_H

typedef enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP_COMPLETE = 3,
    MODE_TERMINATED = 4
} FmiMode;

#endif /* FMI_COMMON_FMI_MODES_H */
