/*
 * The dense QP and the incremental-MPC tick (dense_qp_core.c): what the Python extension
 * (_dense_qp.c) and a generated controller FMU call.  See dense_qp_core.c for the method.
 */
#ifndef DENSE_QP_CORE_H
#define DENSE_QP_CORE_H

#define MAX_VARS 16
#define MAX_ROWS 1024

enum { ST_UNCONSTRAINED = 0, ST_SOLVED = 1, ST_SOFTENED = 2, ST_FAILED = 3 };
enum { QP_OPTIMAL = 0, QP_INFEASIBLE = 1, QP_MAX_ITER = 2 };

typedef struct problem problem_t;
struct problem {
    int n;            /* decision variables (Nc * m) */
    int rows;         /* constraint rows */
    int n_e;          /* length of v */
    int n_aug;        /* length of X_bar, the head of v (Theta depends on the rest only) */
    double *H;        /* n x n */
    double *J0;       /* n x n, L^-T with H = L L' (row-major) */
    double *Gamma;    /* rows x n */
    double *fused;    /* (2 n + rows) x n_e: [q; dU*; Gamma dU* - Theta_affine v] */
    double *theta0;   /* rows */
    double feas_tol;  /* unconstrained optimum accepted when max(margin - theta0) <= this */
    /* The soft problem (n_s > 0): n + n_s variables w = [dU; eps], rows + n_s rows
     * [Gamma, -E; 0, -I], its own H and J0; the linear cost of eps is rho, its Hessian zeta. */
    int n_s;
    double *rho;      /* n_s */
    double *zeta;     /* n_s */
    problem_t *soft;
};

/* Width of a tick's output record (dqp_mpc_tick, dqp_solve_qp): 2 n + 2 n_s + 5. */
int dqp_record_width(const problem_t *p);

/* One MPC tick: v = [X_bar; u_base; x; x_prev] (n_e values) -> its record in out. */
void dqp_mpc_tick(const problem_t *p, const double *v, double *out);

/* The QP on rows 0..rows-1 of Gamma for the linear cost q and bounds theta -> its record. */
void dqp_solve_qp(const problem_t *p, int rows, const double *q, const double *theta,
                  double *out);

/* Free a problem whose blocks were malloc'd (H the start of its one block) and its soft one. */
void dqp_problem_release(problem_t *p);

#endif /* DENSE_QP_CORE_H */
