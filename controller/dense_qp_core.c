/*
 * Dense convex QPs and the incremental-MPC tick, in plain C (the hot path of controller.mpc).
 *
 * No Python here: controller/_dense_qp.c wraps it for the library, and the controller FMU
 * exported by the library compiles the same file (dense_qp_core.h declares what it offers).
 *
 *     min 1/2 z' H z + q' z   subject to   Gamma z <= theta        (H positive definite)
 *
 * solved exactly by the dual active-set method of Goldfarb and Idnani (Math. Programming 27,
 * 1983), in the form of quadprog / eiquadprog: start from the unconstrained minimiser, add the
 * most violated constraint, step in primal and dual space, drop constraints whose multiplier would
 * turn negative.  Every iterate is dual feasible, so the first primal-feasible one is the optimum;
 * a constraint that cannot be satisfied shows as an infinite step (the QP is infeasible).
 *
 * The MPC tick (mpc_tick) is IncrementalMpc.solve: one product of the fused matrix with
 * v = [X_bar; u_base; x; x_prev] gives q, the unconstrained move dU* and the constraint margins;
 * dU* is the answer when it is feasible, otherwise the (hard) QP is solved, and when it is
 * infeasible the QP with soft state constraints is solved instead: variables w = [dU; eps], one
 * slack eps_s >= 0 per constrained state (shared by its rows over the horizon), cost
 * + rho' eps + 1/2 zeta |eps|^2 (an exact penalty: Kerrigan and Maciejowski 2000), so the state
 * bounds are violated as little as they can be while input and increment bounds stay hard.
 *
 * Arithmetic is plain IEEE double in a fixed order (build with -ffp-contract=off, no fast-math),
 * so a given input gives the same bits on every x86-64 machine.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */

#include <math.h>
#include <time.h>
#include <stdlib.h>
#include <string.h>

#include "dense_qp_core.h"

static double hypot_safe(double a, double b) {
    double fa = fabs(a), fb = fabs(b);
    if (fa > fb) { double r = fb / fa; return fa * sqrt(1.0 + r * r); }
    if (fb > 0.0) { double r = fa / fb; return fb * sqrt(1.0 + r * r); }
    return 0.0;
}

/* Rotate d so that d[iq+1:] = 0 (updating J), then append d[:iq+1] as column iq of R. */
static int add_constraint(int n, double *R, double *J, double *d, int *iq, double *R_norm) {
    for (int j = n - 1; j >= *iq + 1; --j) {
        double cc = d[j - 1], ss = d[j];
        double h = hypot_safe(cc, ss);
        if (h == 0.0) continue;
        d[j] = 0.0;
        ss /= h;
        cc /= h;
        if (cc < 0.0) { cc = -cc; ss = -ss; d[j - 1] = -h; } else { d[j - 1] = h; }
        double xny = ss / (1.0 + cc);
        for (int k = 0; k < n; ++k) {
            double t1 = J[k * n + j - 1], t2 = J[k * n + j];
            J[k * n + j - 1] = t1 * cc + t2 * ss;
            J[k * n + j] = xny * (t1 + J[k * n + j - 1]) - t2;
        }
    }
    *iq += 1;
    for (int i = 0; i < *iq; ++i) R[i * n + *iq - 1] = d[i];
    if (fabs(d[*iq - 1]) <= 1e-14 * *R_norm) return 0; /* linearly dependent on the active set */
    if (fabs(d[*iq - 1]) > *R_norm) *R_norm = fabs(d[*iq - 1]);
    return 1;
}

/* Remove constraint `row` from the active set (slots 0..iq-1; slot iq is the one being added). */
static void delete_constraint(int n, double *R, double *J, int *A, double *u, int *iq, int row) {
    int qq = -1;
    for (int i = 0; i < *iq; ++i) if (A[i] == row) { qq = i; break; }
    if (qq < 0) return;
    for (int i = qq; i < *iq - 1; ++i) {
        A[i] = A[i + 1];
        u[i] = u[i + 1];
        for (int j = 0; j < n; ++j) R[j * n + i] = R[j * n + i + 1];
    }
    A[*iq - 1] = A[*iq];
    u[*iq - 1] = u[*iq];
    A[*iq] = -1;
    u[*iq] = 0.0;
    for (int j = 0; j < *iq; ++j) R[j * n + *iq - 1] = 0.0;
    *iq -= 1;
    if (*iq == 0) return;
    for (int j = qq; j < *iq; ++j) {
        double cc = R[j * n + j], ss = R[(j + 1) * n + j];
        double h = hypot_safe(cc, ss);
        if (h == 0.0) continue;
        cc /= h;
        ss /= h;
        R[(j + 1) * n + j] = 0.0;
        if (cc < 0.0) { R[j * n + j] = -h; cc = -cc; ss = -ss; } else { R[j * n + j] = h; }
        double xny = ss / (1.0 + cc);
        for (int k = j + 1; k < *iq; ++k) {
            double t1 = R[j * n + k], t2 = R[(j + 1) * n + k];
            R[j * n + k] = t1 * cc + t2 * ss;
            R[(j + 1) * n + k] = xny * (t1 + R[j * n + k]) - t2;
        }
        for (int k = 0; k < n; ++k) {
            double t1 = J[k * n + j], t2 = J[k * n + j + 1];
            J[k * n + j] = t1 * cc + t2 * ss;
            J[k * n + j + 1] = xny * (J[k * n + j] + t1) - t2;
        }
    }
}

/* Slack theta_i - Gamma_i z (>= 0 when row i holds). */
static double slack(const problem_t *p, const double *theta, const double *z, int i) {
    const double *g = p->Gamma + (size_t)i * p->n;
    double s = theta[i];
    for (int j = 0; j < p->n; ++j) s -= g[j] * z[j];
    return s;
}

/*
 * Goldfarb-Idnani on rows 0..rows-1 of p->Gamma, from the unconstrained minimiser z0.
 * On return z is the optimum (QP_OPTIMAL), active[0..*n_active-1] the active rows.
 */
static int gi_solve(const problem_t *p, int rows, const double *q, const double *theta,
                    const double *z0, double *z, int *active, int *n_active, int *iterations) {
    const int n = p->n;
    double J[MAX_VARS * MAX_VARS], R[MAX_VARS * MAX_VARS];
    double d[MAX_VARS], step[MAX_VARS], r[MAX_VARS + 1], u[MAX_VARS + 1];
    double x_old[MAX_VARS], u_old[MAX_VARS + 1];
    int A[MAX_VARS + 1], A_old[MAX_VARS + 1];
    unsigned char excluded[MAX_ROWS];
    double scale[MAX_ROWS];
    int iq = 0, iq_old = 0;
    double R_norm = 1.0;
    const int max_iter = 50 * (n + rows) + 100;
    (void)q;

    memcpy(J, p->J0, sizeof(double) * n * n);
    memset(R, 0, sizeof(R));
    memcpy(z, z0, sizeof(double) * n);
    memset(excluded, 0, (size_t)rows);
    for (int i = 0; i < rows; ++i) scale[i] = 1e-10 * (1.0 + fabs(theta[i]));
    for (int i = 0; i <= MAX_VARS; ++i) { A[i] = -1; u[i] = 0.0; }
    *iterations = 0;

    for (;;) { /* add the most violated constraint */
        if (++*iterations > max_iter) { *n_active = iq; memcpy(active, A, sizeof(int) * iq); return QP_MAX_ITER; }
        int p_row = -1;
        double worst = 0.0;
        for (int i = 0; i < rows; ++i) {
            if (excluded[i]) continue;
            int is_active = 0;
            for (int k = 0; k < iq; ++k) if (A[k] == i) { is_active = 1; break; }
            if (is_active) continue;
            double s = slack(p, theta, z, i);
            if (s < -scale[i] && s / (1.0 + fabs(theta[i])) < worst) { worst = s / (1.0 + fabs(theta[i])); p_row = i; }
        }
        if (p_row < 0) {
            *n_active = iq;
            memcpy(active, A, sizeof(int) * iq);
            return QP_OPTIMAL;
        }
        memcpy(x_old, z, sizeof(double) * n);
        memcpy(u_old, u, sizeof(double) * (iq + 1));
        memcpy(A_old, A, sizeof(int) * (iq + 1));
        iq_old = iq;
        A[iq] = p_row;
        u[iq] = 0.0;
        const double *normal = p->Gamma + (size_t)p_row * n; /* constraint: -normal' z + theta >= 0 */
        double s_p = slack(p, theta, z, p_row);

        for (;;) { /* steps until constraint p_row holds */
            if (++*iterations > max_iter) { *n_active = iq; memcpy(active, A, sizeof(int) * iq); return QP_MAX_ITER; }
            /* d = J' n_p with n_p = -normal */
            for (int i = 0; i < n; ++i) {
                double sum = 0.0;
                for (int k = 0; k < n; ++k) sum -= J[k * n + i] * normal[k];
                d[i] = sum;
            }
            /* primal direction step = J2 d2, dual direction r = R^-1 d1 */
            for (int k = 0; k < n; ++k) {
                double sum = 0.0;
                for (int j = iq; j < n; ++j) sum += J[k * n + j] * d[j];
                step[k] = sum;
            }
            for (int i = iq - 1; i >= 0; --i) {
                double sum = d[i];
                for (int j = i + 1; j < iq; ++j) sum -= R[i * n + j] * r[j];
                r[i] = sum / R[i * n + i];
            }
            /* partial (dual) step length t1, full (primal) step length t2 */
            double t1 = INFINITY, t2 = INFINITY;
            int drop = -1;
            for (int k = 0; k < iq; ++k) {
                if (r[k] > 0.0 && u[k] / r[k] < t1) { t1 = u[k] / r[k]; drop = A[k]; }
            }
            double zz = 0.0, zn = 0.0;
            for (int k = 0; k < n; ++k) { zz += step[k] * step[k]; zn -= step[k] * normal[k]; }
            if (zz > 1e-28 && zn > 0.0) t2 = -s_p / zn;
            double t = t1 < t2 ? t1 : t2;
            if (!(t < INFINITY)) { /* no step makes p_row hold: infeasible */
                *n_active = iq;
                memcpy(active, A, sizeof(int) * iq);
                return QP_INFEASIBLE;
            }
            if (!(t2 < INFINITY)) { /* step in dual space only, then drop */
                for (int k = 0; k < iq; ++k) u[k] -= t * r[k];
                u[iq] += t;
                delete_constraint(n, R, J, A, u, &iq, drop);
                continue;
            }
            for (int k = 0; k < n; ++k) z[k] += t * step[k];
            for (int k = 0; k < iq; ++k) u[k] -= t * r[k];
            u[iq] += t;
            if (t == t2) { /* full step: p_row joins the active set */
                if (!add_constraint(n, R, J, d, &iq, &R_norm)) {
                    /* dependent on the active set: undo this addition and never pick it again */
                    excluded[p_row] = 1;
                    memcpy(z, x_old, sizeof(double) * n);
                    memcpy(u, u_old, sizeof(double) * (iq_old + 1));
                    memcpy(A, A_old, sizeof(int) * (iq_old + 1));
                    memcpy(J, p->J0, sizeof(double) * n * n);
                    memset(R, 0, sizeof(R));
                    /* rebuild the factorisation of the restored active set */
                    int restored = iq_old, count = 0;
                    R_norm = 1.0;
                    for (int a = 0; a < restored; ++a) {
                        const double *g = p->Gamma + (size_t)A_old[a] * n;
                        for (int i = 0; i < n; ++i) {
                            double sum = 0.0;
                            for (int k = 0; k < n; ++k) sum -= J[k * n + i] * g[k];
                            d[i] = sum;
                        }
                        add_constraint(n, R, J, d, &count, &R_norm);
                    }
                    iq = count;
                    break;
                }
                break;
            }
            /* partial step: drop the blocking constraint and try p_row again */
            delete_constraint(n, R, J, A, u, &iq, drop);
            s_p = slack(p, theta, z, p_row);
        }
    }
}

static void matvec(const double *M, int rows, int cols, const double *v, double *out) {
    for (int i = 0; i < rows; ++i) {
        const double *m = M + (size_t)i * cols;
        double sum = 0.0;
        for (int j = 0; j < cols; ++j) sum += m[j] * v[j];
        out[i] = sum;
    }
}

static double cost_of(const problem_t *p, const double *q, const double *z) {
    const int n = p->n;
    double c = 0.0;
    for (int i = 0; i < n; ++i) {
        double hz = 0.0;
        for (int j = 0; j < n; ++j) hz += p->H[i * n + j] * z[j];
        c += z[i] * (0.5 * hz + q[i]);
    }
    return c;
}

/* Width of a tick's output record: see write_tick. */
int dqp_record_width(const problem_t *p) { return 2 * p->n + 2 * p->n_s + 5; }

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/*
 * The output record of a tick:
 * [z (n), cost, status, iterations, n_active, active rows increasing (n + n_s, -1 padded),
 *  slack eps (n_s), wall time of the QP solves in seconds (0 on the unconstrained path)].
 */
static void write_tick(const problem_t *p, const double *q, const double *z, int status,
                       int iterations, int *active, int n_active, const double *eps,
                       double qp_time_s, double *out) {
    const int n = p->n, width_active = p->n + p->n_s;
    for (int i = 1; i < n_active; ++i) {
        int a = active[i], k = i - 1;
        while (k >= 0 && active[k] > a) { active[k + 1] = active[k]; --k; }
        active[k + 1] = a;
    }
    memcpy(out, z, sizeof(double) * n);
    out[n] = cost_of(p, q, z);
    out[n + 1] = status;
    out[n + 2] = iterations;
    out[n + 3] = n_active;
    for (int i = 0; i < width_active; ++i) out[n + 4 + i] = i < n_active ? active[i] : -1.0;
    for (int i = 0; i < p->n_s; ++i) out[n + 4 + width_active + i] = eps[i];
    out[n + 4 + width_active + p->n_s] = qp_time_s;
}

void dqp_mpc_tick(const problem_t *p, const double *v, double *out) {
    const int n = p->n, rows = p->rows, n_s = p->n_s;
    double r[2 * MAX_VARS + MAX_ROWS], theta[MAX_ROWS], z[MAX_VARS], eps[MAX_VARS];
    int active[MAX_VARS + 1], n_active = 0, iterations = 0, status;
    double qp_time = 0.0;
    matvec(p->fused, 2 * n + rows, p->n_e, v, r);
    const double *q = r, *dU = r + n, *margin = r + 2 * n;
    double worst = -INFINITY;
    for (int i = 0; i < n_s; ++i) eps[i] = 0.0;
    for (int i = 0; i < rows; ++i) {
        double m = margin[i] - p->theta0[i];
        if (m > worst) worst = m;
    }
    if (rows == 0 || worst <= p->feas_tol) {
        memcpy(z, dU, sizeof(double) * n);
        status = ST_UNCONSTRAINED;
    } else {
        double started = now_s();
        /* theta = theta0 + Theta_affine [u_base; x; x_prev]; the fused rows hold -Theta_affine */
        for (int i = 0; i < rows; ++i) {
            const double *f = p->fused + (size_t)(2 * n + i) * p->n_e;
            double sum = 0.0;
            for (int j = p->n_aug; j < p->n_e; ++j) sum += f[j] * v[j];
            theta[i] = p->theta0[i] - sum;
        }
        int result = gi_solve(p, rows, q, theta, dU, z, active, &n_active, &iterations);
        if (result == QP_OPTIMAL) {
            status = ST_SOLVED;
        } else if (p->soft != NULL) {
            /* The hard QP is infeasible: the soft one, w = [dU; eps], from its unconstrained
             * minimiser [dU*; -rho / zeta]. */
            const problem_t *s = p->soft;
            double q_w[MAX_VARS], theta_w[MAX_ROWS], w0[MAX_VARS], w[MAX_VARS];
            int it2 = 0;
            memcpy(q_w, q, sizeof(double) * n);
            memcpy(w0, dU, sizeof(double) * n);
            for (int i = 0; i < n_s; ++i) { q_w[n + i] = p->rho[i]; w0[n + i] = -p->rho[i] / p->zeta[i]; }
            memcpy(theta_w, theta, sizeof(double) * rows);
            for (int i = 0; i < n_s; ++i) theta_w[rows + i] = 0.0;
            n_active = 0;
            result = gi_solve(s, s->rows, q_w, theta_w, w0, w, active, &n_active, &it2);
            iterations += it2;
            if (result == QP_OPTIMAL) {
                memcpy(z, w, sizeof(double) * n);
                for (int i = 0; i < n_s; ++i) eps[i] = w[n + i] > 0.0 ? w[n + i] : 0.0;
                status = ST_SOFTENED;
            } else {
                memcpy(z, dU, sizeof(double) * n);
                status = ST_FAILED;
                n_active = 0;
            }
        } else {
            memcpy(z, dU, sizeof(double) * n);
            status = ST_FAILED;
            n_active = 0;
        }
        qp_time = now_s() - started;
    }
    write_tick(p, q, z, status, iterations, active, n_active, eps, qp_time, out);
}

void dqp_problem_release(problem_t *p) {
    if (p == NULL) return;
    dqp_problem_release(p->soft);
    free(p->H); /* the start of the one block holding every constant */
    free(p);
}

/* The QP alone on rows 0..rows-1, from the unconstrained minimiser -H^-1 q: its record in out
 * (the status is the solver's QP_* result). */
void dqp_solve_qp(const problem_t *p, int rows, const double *q, const double *theta,
                  double *out) {
    const int n = p->n;
    double z0[MAX_VARS], z[MAX_VARS], hinv_q[MAX_VARS];
    /* z0 = -H^-1 q = -J0 J0' q */
    for (int i = 0; i < n; ++i) {
        double sum = 0.0;
        for (int k = 0; k < n; ++k) sum += p->J0[k * n + i] * q[k];
        hinv_q[i] = sum;
    }
    for (int i = 0; i < n; ++i) {
        double sum = 0.0;
        for (int k = 0; k < n; ++k) sum += p->J0[i * n + k] * hinv_q[k];
        z0[i] = -sum;
    }
    int active[MAX_VARS + 1], n_active = 0, iterations = 0;
    int result = gi_solve(p, rows, q, theta, z0, z, active, &n_active, &iterations);
    double no_slack[MAX_VARS] = {0.0};
    write_tick(p, q, z, result, iterations, active, n_active, no_slack, 0.0, out);
}
