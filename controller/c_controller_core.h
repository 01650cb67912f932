/*
 * One UAV's formation controller in plain C (c_controller_core.c): the TS tick (IMPC or RMPC,
 * the consensus term of eq. 8, eq. 18-20) and the RS step, on constants that the library
 * computed and wrote as C (controller/c_controller.py generates a translation unit holding
 * them and the three functions ctl_reset, ctl_ts_tick and ctl_rs_step, declared at the end).
 */
#ifndef C_CONTROLLER_CORE_H
#define C_CONTROLLER_CORE_H

#include "dense_qp_core.h"

#define CTL_MAX_NEIGHBOURS 32
#define CTL_MAX_DELAY 8        /* inner-loop delay line, TS ticks */
#define CTL_MAX_TS_STATES 32   /* X_T with the inner loop's states: 6 + 2 + 2 d */
#define CTL_MAX_SLACKS 16

/* Sizes of the arrays of the API. */
#define CTL_STATE_SIZE 12      /* x, y, z, vx, vy, vz, phi, theta, psi, phi_dot, theta_dot, psi_dot */
#define CTL_REFERENCE_SIZE 7   /* x_r, y_r, z_r, vx_r, vy_r, vz_r, psi_r */
#define CTL_NEIGHBOUR_SIZE 6   /* x, y, z, vx, vy, vz of a neighbour */
#define CTL_TARGET_SIZE 8      /* roll, pitch, yaw, roll_rate, pitch_rate, yaw_rate, thrust, max */

/* Returns of ctl_ts_tick and ctl_rs_step: the QP's status, ST_* of dense_qp_core.h (0..3),
 * or this when an input is not finite or the result would not be (nothing was changed). */
#define CTL_BAD_INPUT (-1)

/* Diagnostics of a TS tick (the first CTL_TS_DIAGNOSTICS_HEAD values, then the slacks). */
enum {
    CTL_DIAG_STATUS = 0,      /* ST_* or CTL_BAD_INPUT */
    CTL_DIAG_ITERATIONS = 1,  /* QP iterations */
    CTL_DIAG_ACTIVE = 2,      /* active constraint rows */
    CTL_DIAG_COST = 3,        /* 1/2 dU' H dU + q' dU */
    CTL_DIAG_QP_TIME = 4,     /* wall time of the QP solves [s] */
    CTL_DIAG_CONSENSUS = 5,   /* u_c of eq. (8), three values [N] */
    CTL_DIAG_MOVE = 8,        /* dU(k), three values [N] */
    CTL_TS_DIAGNOSTICS_HEAD = 11 /* then eps, one per constrained state (ctl_config_t.ts->n_s) */
};

/* Everything constant of one UAV's controller, computed by the library. */
typedef struct {
    /* --- TS: the incremental MPC of eq. (9)-(17) or (22)-(34) */
    const problem_t *ts;      /* its tick (n_e = n_aug + 3 + 2 n_x) */
    int n_x;                  /* plant states of the TS model (6, or 8 + 2 d with the inner loop) */
    int n_y;                  /* outputs (3) */
    const double *ts_C;       /* n_y x n_x, the output matrix C_T */
    const double *ts_u_min, *ts_u_max, *ts_du_max; /* 3 each: the bounds on u and |dU| */
    double period_ts;         /* T_T [s] */
    int inner_loop;           /* 1: X_T extended by [f_x, f_y, u(k-1) .. u(k-d)] */
    int delay;                /* d */
    /* --- eq. (18)-(20) */
    double mg;                /* hover thrust m g [N] */
    double thrust_max;        /* U1_max [N] */
    double tan_tilt_max;      /* tan of the commanded-tilt bound */
    /* --- eq. (8): u_c,i = -k sum_j e_ij ((p_i - p_j) - (p_i* - p_j*)) */
    int n_neighbours;
    const double *weights;    /* e_ij of the neighbours */
    const double *offsets;    /* p_j* of the neighbours, 3 each */
    const double *own_offset; /* p_i* */
    double degree;            /* sum_j e_ij with every neighbour present */
    const double *anchor;     /* deg_i p_i* - sum_j e_ij p_j*, 3, with every neighbour present */
    const double *gains;      /* k_x, k_y, k_z [N/m] */
    /* --- RS: the hover model's MPC */
    const problem_t *rs;
    const double *rs_C;       /* 3 x 6, C_R */
    const double *rs_u_min, *rs_u_max, *rs_du_max;
} ctl_config_t;

/* What changes from tick to tick. */
typedef struct {
    const ctl_config_t *config;
    /* TS */
    int started;                          /* 0 before the first tick: x(k-1) = x(k) */
    double x_prev[CTL_MAX_TS_STATES];     /* X_T(k-1) */
    double ref_prev[CTL_MAX_TS_STATES];   /* X_T,r(k-1) */
    double u_m[3];                        /* u_m(k-1), Remark 1 */
    double sent[2 * CTL_MAX_DELAY];       /* realised horizontal commands, newest first */
    double thrust;                        /* last U1 [N] */
    double angles_prev[2];                /* phi_r(k-1), theta_r(k-1), eq. (20) */
    double target[CTL_TARGET_SIZE];       /* last target (a level hover before the first tick) */
    /* RS */
    int rs_started;
    double rs_x_prev[6];
    double torques[3];                    /* U2, U3, U4 */
} ctl_t;

void ctl_core_reset(ctl_t *c, const ctl_config_t *config);
int ctl_core_ts_tick(ctl_t *c, const double state[CTL_STATE_SIZE],
                     const double reference[CTL_REFERENCE_SIZE],
                     const double *neighbours, const int *present,
                     double target[CTL_TARGET_SIZE], double *diagnostics);
int ctl_core_rs_step(ctl_t *c, const double state[CTL_STATE_SIZE],
                     const double target[CTL_TARGET_SIZE], double torques[3]);

/* --- The generated translation unit's API (its constants are this UAV's). */

/* This UAV's neighbours, in the order of ctl_ts_tick's neighbour inputs: their UAV numbers
 * (1-based, -1 beyond ctl_neighbour_count). */
extern const int ctl_neighbour_count;
extern const int ctl_neighbour_uav[CTL_MAX_NEIGHBOURS];
/* T_T and T_R [s], and the length of ctl_ts_tick's diagnostics (CTL_TS_DIAGNOSTICS_HEAD + n_s). */
extern const double ctl_ts_period_s;
extern const double ctl_rs_period_s;
extern const int ctl_ts_diagnostics_size;

/* A fresh controller: hover start, as a new Python controller. */
void ctl_reset(ctl_t *c);

/* One TS tick.  state: the UAV's own (CTL_STATE_SIZE); reference: CTL_REFERENCE_SIZE;
 * neighbours: CTL_NEIGHBOUR_SIZE per neighbour, in the generated order (ctl_neighbour_uav);
 * present: per neighbour, 0 when it is left out of eq. (8) (missing, crashed: its values are not
 * read); target: CTL_TARGET_SIZE; diagnostics: ctl_ts_diagnostics_size values, or NULL.
 * Returns the QP's status (ST_*), or CTL_BAD_INPUT (target holds the last target, nothing
 * changed). */
int ctl_ts_tick(ctl_t *c, const double state[CTL_STATE_SIZE],
                const double reference[CTL_REFERENCE_SIZE], const double *neighbours,
                const int *present, double target[CTL_TARGET_SIZE], double *diagnostics);

/* One RS step: torques [U2, U3, U4] for the state and the latest target.  Returns the QP's
 * status (ST_*), or CTL_BAD_INPUT (torques hold the last ones, nothing changed). */
int ctl_rs_step(ctl_t *c, const double state[CTL_STATE_SIZE],
                const double target[CTL_TARGET_SIZE], double torques[3]);

#endif /* C_CONTROLLER_CORE_H */
