/*
 * The scenario FMU's model: a formation's reference trajectory and disturbances as tables
 * (generated into scenario_tables.c by fmu/scenario_fmu.py), read out on the communication
 * points (model.c).  Their sizes are the macros SCN_N_UAVS, SCN_N_TICKS, SCN_N_STEPS and
 * SCN_STEPS_PER_TICK of the generated variables.h.
 */
#ifndef FORMATION_SCENARIO_H
#define FORMATION_SCENARIO_H

enum {
    SCN_REFERENCE_SIZE = 7,   /* x_r, y_r, z_r, vx_r, vy_r, vz_r, psi_r */
    SCN_DISTURBANCE_SIZE = 6, /* dist_roll, dist_pitch, dist_yaw, dist_x, dist_y, dist_z */
    SCN_PER_UAV = SCN_REFERENCE_SIZE + SCN_DISTURBANCE_SIZE /* the outputs of one UAV */
};

/* The model has no state beyond the instance's step count (C has no empty struct). */
typedef struct {
    int unused;
} scn_state_t;

/* T_R [s]: the communication step. */
extern const double scn_period_s;
/* [uav][tick][SCN_REFERENCE_SIZE], C order: UAV uav's reference at TS tick k (t = k T_T). */
extern const double scn_references[];
/* [uav][step][SCN_DISTURBANCE_SIZE]: over communication step n, [t_n, t_n + T_R]. */
extern const double scn_disturbances[];

#endif /* FORMATION_SCENARIO_H */
