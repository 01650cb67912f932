/*
 * One UAV's formation controller in plain C: what controller/translational.py
 * (TranslationalController.step), controller/consensus.py (eq. 8), controller/thrust.py
 * (eq. 18-20) and controller/attitude.py (AttitudeController.step) do per tick, on the constants
 * of a ctl_config_t that the library computed (controller/c_controller.py writes them as C).
 *
 * TS tick k (period T_T), section 3.1 and Remark 1:
 *
 *     X_bar(k) = [dX(k) - dX_r(k); C X(k) - C X_r(k)]      error state (eq. 9-10)
 *     u_c(k)   = -k sum_j e_ij ((p_i - p_j) - p_ij)         eq. (8), present neighbours only
 *     u_base   = u_m(k-1) + u_c(k)
 *     dU(k)    = the MPC's first move (dqp_mpc_tick)       eq. (14) / (30)
 *     u(k)     = u_base + dU(k)
 *     (U1, phi_r, theta_r) = eq. (18)-(19) of u(k), saturated; rates by eq. (20)
 *     u_m(k)   = realised force - u_c(k)                    anti-windup
 *
 * RS step (period T_R): X_bar = [dX_R; C_R X_R - (phi_r, theta_r, psi_r)], the MPC's move,
 * U <- clip(U + dU) to the input bounds.
 *
 * The arithmetic is the library's, operation by operation and in its order (build with
 * -ffp-contract=off and without fast-math), so the results equal the Python controller's.
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "c_controller_core.h"

static int all_finite(const double *v, int n) {
    for (int i = 0; i < n; ++i) if (!isfinite(v[i])) return 0;
    return 1;
}

/* Python's max(a, b) and min(a, b): the first argument unless the second is beyond it. */
static double py_max(double a, double b) { return b > a ? b : a; }
static double py_min(double a, double b) { return b < a ? b : a; }

/*
 * Python's math.hypot of two values (CPython's vector_norm: lossless scaling, Dekker's exact
 * squares, compensated sum, one differential correction of the root), which the C library's
 * hypot differs from by an ulp now and then.
 */
typedef struct { double hi, lo; } dl_t;

static dl_t dl_split(double x) { /* Veltkamp: 2^27 + 1 */
    double t = x * 134217729.0, hi = t - (t - x);
    dl_t r = {hi, x - hi};
    return r;
}

static dl_t dl_mul(double x, double y) { /* Dekker's mul12: x y = hi + lo exactly */
    dl_t xx = dl_split(x), yy = dl_split(y);
    double p = xx.hi * yy.hi, q = xx.hi * yy.lo + xx.lo * yy.hi, z = p + q;
    dl_t r = {z, p - z + q + xx.lo * yy.lo};
    return r;
}

static dl_t dl_fast_sum(double a, double b) { /* |a| >= |b| */
    double x = a + b, z = x - a;
    dl_t r = {x, b - z};
    return r;
}

static double py_hypot(double a, double b) {
    double vec[2] = {fabs(a), fabs(b)};
    double max = vec[1] > vec[0] ? vec[1] : vec[0];
    if (isinf(max)) return max;
    if (isnan(a) || isnan(b)) return NAN;
    if (max == 0.0) return max;
    int e;
    frexp(max, &e);
    if (e < -1023) return DBL_MIN * py_hypot(vec[0] / DBL_MIN, vec[1] / DBL_MIN); /* subnormals */
    double scale = ldexp(1.0, -e), csum = 1.0, frac1 = 0.0, frac2 = 0.0;
    dl_t pr, sm;
    for (int i = 0; i < 2; ++i) {
        double x = vec[i] * scale;
        pr = dl_mul(x, x);
        sm = dl_fast_sum(csum, pr.hi);
        csum = sm.hi;
        frac1 += pr.lo;
        frac2 += sm.lo;
    }
    double h = sqrt(csum - 1.0 + (frac1 + frac2));
    pr = dl_mul(-h, h);
    sm = dl_fast_sum(csum, pr.hi);
    csum = sm.hi;
    frac1 += pr.lo;
    frac2 += sm.lo;
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h);
    return h / scale;
}

/* numpy.clip for lo <= hi (NaN stays NaN). */
static double clip(double v, double lo, double hi) {
    if (isnan(v)) return v;
    return v < lo ? lo : (v > hi ? hi : v);
}

/* y = C x for a rows x cols C (row-major), sums in column order. */
static void outputs(const double *C, int rows, int cols, const double *x, double *y) {
    for (int r = 0; r < rows; ++r) {
        double sum = 0.0;
        for (int j = 0; j < cols; ++j) sum += C[r * cols + j] * x[j];
        y[r] = sum;
    }
}

/*
 * IncrementalMpc._saturate: a failed tick's move clipped to the increment and input bounds
 * around u_base (a non-finite result becomes 0).
 */
static void saturate(const double *du_max, const double *u_min, const double *u_max,
                     const double *u_base, double *du) {
    for (int a = 0; a < 3; ++a) {
        double lo = fmax(-du_max[a], u_min[a] - u_base[a]);
        double hi = fmin(du_max[a], u_max[a] - u_base[a]);
        hi = fmax(hi, lo);
        double out = clip(du[a], lo, hi);
        du[a] = isfinite(out) ? out : 0.0;
    }
}

/* The MPC's first move for v (its record in rec); a failed tick's move is saturated. */
static int mpc_move(const problem_t *p, const double *v, const double *du_max,
                    const double *u_min, const double *u_max, const double *u_base,
                    double *rec, double du[3]) {
    dqp_mpc_tick(p, v, rec);
    int status = (int)rec[p->n + 1];
    for (int a = 0; a < 3; ++a) du[a] = rec[a];
    if (status == ST_FAILED) saturate(du_max, u_min, u_max, u_base, du);
    return status;
}

/* Eq. (8) for this UAV at position p (FormationGraph.consensus_force, consensus.py). */
static void consensus(const ctl_config_t *g, const double p[3], const double *neighbours,
                      const int *present, double u_c[3]) {
    int everyone = 1;
    for (int j = 0; j < g->n_neighbours; ++j) if (!present[j]) everyone = 0;
    double degree = g->degree, anchor[3];
    if (everyone) {
        for (int a = 0; a < 3; ++a) anchor[a] = g->anchor[a];
    } else { /* the absent neighbours' edges dropped: e_ij = 0 */
        double weights = 0.0;
        for (int j = 0; j < g->n_neighbours; ++j) if (present[j]) weights += g->weights[j];
        degree = weights;
        for (int a = 0; a < 3; ++a) {
            double sum = 0.0;
            for (int j = 0; j < g->n_neighbours; ++j)
                if (present[j]) sum += g->weights[j] * g->offsets[3 * j + a];
            anchor[a] = weights * g->own_offset[a] - sum;
        }
    }
    for (int a = 0; a < 3; ++a) {
        /* deg_i p_i - sum_j e_ij p_j - (deg_i p_i* - sum_j e_ij p_j*) */
        double sum = 0.0;
        for (int j = 0; j < g->n_neighbours; ++j)
            if (present[j]) sum += g->weights[j] * neighbours[CTL_NEIGHBOUR_SIZE * j + a];
        double error = degree * p[a] - sum - anchor[a];
        u_c[a] = -g->gains[a] * error;
    }
}

/* Eq. (18)-(19) with saturation (thrust.py force_to_thrust_attitude): thrust, roll, pitch and
 * the realised force [u_x, u_y, u_z]. */
static void thrust_attitude(const ctl_config_t *g, const double u[3], double yaw,
                            double *thrust, double *roll, double *pitch, double realised[3]) {
    const double mg = g->mg, u_max = g->thrust_max;
    double vertical = py_min(py_max(u[2] + mg, 0.0), u_max);
    double horizontal = py_hypot(u[0], u[1]);
    /* u_max**2 - vertical**2: Python's float ** 2 is C's pow */
    double by_thrust = sqrt(py_max(pow(u_max, 2.0) - pow(vertical, 2.0), 0.0));
    double limit = py_min(vertical * g->tan_tilt_max, by_thrust);
    double scale = 1.0;
    if (horizontal > limit) scale = horizontal > 0.0 ? limit / horizontal : 0.0;
    double hx = u[0] * scale, hy = u[1] * scale;
    double U1 = sqrt(hx * hx + hy * hy + vertical * vertical);
    if (U1 <= 0.0) {
        *thrust = 0.0;
        *roll = 0.0;
        *pitch = 0.0;
        realised[0] = 0.0;
        realised[1] = 0.0;
        realised[2] = -mg;
        return;
    }
    double s = sin(yaw), c = cos(yaw);
    *thrust = U1;
    *roll = asin(py_max(-1.0, py_min(1.0, (hx * s - hy * c) / U1)));
    *pitch = atan2(hx * c + hy * s, vertical);
    realised[0] = hx;
    realised[1] = hy;
    realised[2] = vertical - mg;
}

void ctl_core_reset(ctl_t *c, const ctl_config_t *config) {
    memset(c, 0, sizeof(*c));
    c->config = config;
    c->thrust = config->mg;
    /* AttitudeTarget.level(m g, U1_max): what holds before the first tick */
    c->target[6] = config->mg;
    c->target[7] = config->thrust_max;
}

int ctl_core_ts_tick(ctl_t *c, const double state[CTL_STATE_SIZE],
                     const double reference[CTL_REFERENCE_SIZE],
                     const double *neighbours, const int *present,
                     double target[CTL_TARGET_SIZE], double *diagnostics) {
    const ctl_config_t *g = c->config;
    const problem_t *p = g->ts;
    const int n_x = g->n_x, n_y = g->n_y, n_aug = n_x + n_y;
    int ok = all_finite(state, CTL_STATE_SIZE) && all_finite(reference, CTL_REFERENCE_SIZE);
    for (int j = 0; ok && j < g->n_neighbours; ++j)
        if (present[j]) ok = all_finite(neighbours + CTL_NEIGHBOUR_SIZE * j, CTL_NEIGHBOUR_SIZE);

    double x[CTL_MAX_TS_STATES] = {0.0}, x_ref[CTL_MAX_TS_STATES] = {0.0};
    double v[3 * CTL_MAX_TS_STATES + 6]; /* n_e = n_aug + 3 + 2 n_x */
    double rec[4 * MAX_VARS + 8], u_c[3] = {0.0}, u_base[3], du[3] = {0.0}, u[3];
    double thrust = 0.0, roll = 0.0, pitch = 0.0, realised[3] = {0.0}, out[CTL_TARGET_SIZE];
    int status = CTL_BAD_INPUT;
    if (ok) {
        /* X_T = [x, vx, y, vy, z, vz] (eq. 5) and r_s = [x_r, vx_r, ...] */
        for (int a = 0; a < 3; ++a) {
            x[2 * a] = state[a];
            x[2 * a + 1] = state[3 + a];
            x_ref[2 * a] = reference[a];
            x_ref[2 * a + 1] = reference[3 + a];
        }
        if (g->inner_loop) { /* [f_x, f_y] of the last thrust along the measured attitude */
            double cphi = cos(state[6]), sphi = sin(state[6]), sth = sin(state[7]);
            double cpsi = cos(state[8]), spsi = sin(state[8]);
            x[6] = c->thrust * (cphi * sth * cpsi + sphi * spsi);
            x[7] = c->thrust * (cphi * sth * spsi - sphi * cpsi);
            for (int i = 0; i < 2 * g->delay; ++i) x[8 + i] = c->sent[i];
        }
        const double *x_prev = c->started ? c->x_prev : x;
        const double *ref_prev = c->started ? c->ref_prev : x_ref;
        /* v = [X_bar; u_base; x; x_prev] */
        double y[3], y_ref[3];
        outputs(g->ts_C, n_y, n_x, x, y);
        outputs(g->ts_C, n_y, n_x, x_ref, y_ref);
        for (int i = 0; i < n_x; ++i) v[i] = (x[i] - x_prev[i]) - (x_ref[i] - ref_prev[i]);
        for (int r = 0; r < n_y; ++r) v[n_x + r] = y[r] - y_ref[r];
        consensus(g, state, neighbours, present, u_c);
        for (int a = 0; a < 3; ++a) {
            u_base[a] = c->u_m[a] + u_c[a];
            v[n_aug + a] = u_base[a];
        }
        for (int i = 0; i < n_x; ++i) {
            v[n_aug + 3 + i] = x[i];
            v[n_aug + 3 + n_x + i] = x_prev[i];
        }
        status = mpc_move(p, v, g->ts_du_max, g->ts_u_min, g->ts_u_max, u_base, rec, du);
        for (int a = 0; a < 3; ++a) u[a] = u_base[a] + du[a];
        double yaw = reference[6];
        thrust_attitude(g, u, yaw, &thrust, &roll, &pitch, realised);
        out[0] = roll;
        out[1] = pitch;
        out[2] = yaw;
        out[3] = (roll - c->angles_prev[0]) / g->period_ts; /* eq. (20) */
        out[4] = (pitch - c->angles_prev[1]) / g->period_ts;
        out[5] = 0.0;
        out[6] = thrust;
        out[7] = g->thrust_max;
        if (!all_finite(out, CTL_TARGET_SIZE) || !all_finite(realised, 3)) status = CTL_BAD_INPUT;
    }
    if (status == CTL_BAD_INPUT) {
        memcpy(target, c->target, sizeof(c->target));
        if (diagnostics != NULL) {
            memset(diagnostics, 0, sizeof(double) * (CTL_TS_DIAGNOSTICS_HEAD + p->n_s));
            diagnostics[CTL_DIAG_STATUS] = CTL_BAD_INPUT;
        }
        return CTL_BAD_INPUT;
    }
    /* commit: u_m(k), the history, the delay line */
    c->angles_prev[0] = roll;
    c->angles_prev[1] = pitch;
    for (int a = 0; a < 3; ++a) c->u_m[a] = realised[a] - u_c[a];
    memcpy(c->x_prev, x, sizeof(double) * n_x);
    memcpy(c->ref_prev, x_ref, sizeof(double) * n_x);
    c->started = 1;
    if (g->delay > 0) {
        memmove(c->sent + 2, c->sent, sizeof(double) * 2 * (g->delay - 1));
        c->sent[0] = realised[0];
        c->sent[1] = realised[1];
    }
    c->thrust = thrust;
    memcpy(c->target, out, sizeof(out));
    memcpy(target, out, sizeof(out));
    if (diagnostics != NULL) {
        const int n = p->n, n_s = p->n_s;
        diagnostics[CTL_DIAG_STATUS] = status;
        diagnostics[CTL_DIAG_ITERATIONS] = rec[n + 2];
        diagnostics[CTL_DIAG_ACTIVE] = rec[n + 3];
        diagnostics[CTL_DIAG_COST] = rec[n];
        diagnostics[CTL_DIAG_QP_TIME] = rec[2 * n + 2 * n_s + 4];
        for (int a = 0; a < 3; ++a) {
            diagnostics[CTL_DIAG_CONSENSUS + a] = u_c[a];
            diagnostics[CTL_DIAG_MOVE + a] = du[a];
        }
        for (int i = 0; i < n_s; ++i) diagnostics[CTL_TS_DIAGNOSTICS_HEAD + i] = rec[2 * n + n_s + 4 + i];
    }
    return status;
}

int ctl_core_rs_step(ctl_t *c, const double state[CTL_STATE_SIZE],
                     const double target[CTL_TARGET_SIZE], double torques[3]) {
    const ctl_config_t *g = c->config;
    if (!all_finite(state, CTL_STATE_SIZE) || !all_finite(target, CTL_TARGET_SIZE)) {
        memcpy(torques, c->torques, sizeof(c->torques));
        return CTL_BAD_INPUT;
    }
    /* X_R = [phi, phi_dot, theta, theta_dot, psi, psi_dot] (eq. 3) */
    double x[6], y[3], v[24], rec[4 * MAX_VARS + 8], du[3], u[3];
    for (int a = 0; a < 3; ++a) {
        x[2 * a] = state[6 + a];
        x[2 * a + 1] = state[9 + a];
    }
    const double *x_prev = c->rs_started ? c->rs_x_prev : x;
    /* v = [dX_R - 0; C_R X_R - (phi_r, theta_r, psi_r); U; X_R; X_R(k-1)] */
    outputs(g->rs_C, 3, 6, x, y);
    for (int i = 0; i < 6; ++i) v[i] = (x[i] - x_prev[i]) - 0.0;
    for (int r = 0; r < 3; ++r) v[6 + r] = y[r] - target[r];
    for (int a = 0; a < 3; ++a) v[9 + a] = c->torques[a];
    for (int i = 0; i < 6; ++i) {
        v[12 + i] = x[i];
        v[18 + i] = x_prev[i];
    }
    int status = mpc_move(g->rs, v, g->rs_du_max, g->rs_u_min, g->rs_u_max, c->torques, rec,
                          du);
    for (int a = 0; a < 3; ++a) u[a] = clip(c->torques[a] + du[a], g->rs_u_min[a], g->rs_u_max[a]);
    if (!all_finite(u, 3)) {
        memcpy(torques, c->torques, sizeof(c->torques));
        return CTL_BAD_INPUT;
    }
    memcpy(c->rs_x_prev, x, sizeof(x));
    c->rs_started = 1;
    memcpy(c->torques, u, sizeof(u));
    memcpy(torques, u, sizeof(u));
    return status;
}
