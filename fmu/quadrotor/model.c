/*
 * Quadrotor rigid-body plant: equations of motion and a fixed-step RK4 integrator.
 * See model.h. No FMI dependency.
 */
#include "model.h"

#include <math.h>
#include <string.h>

const char *qr_check_params(const QrParams *p, const char **reason) {
    static const char *const must_be_positive = "must be finite and > 0";
    static const char *const must_be_non_negative = "must be finite and >= 0";

    if (!(isfinite(p->mass) && p->mass > 0.0)) {
        *reason = must_be_positive;
        return "mass";
    }
    if (!(isfinite(p->arm_length) && p->arm_length > 0.0)) {
        *reason = must_be_positive;
        return "arm_length";
    }
    if (!(isfinite(p->Ixx) && p->Ixx > 0.0)) {
        *reason = must_be_positive;
        return "Ixx";
    }
    if (!(isfinite(p->Iyy) && p->Iyy > 0.0)) {
        *reason = must_be_positive;
        return "Iyy";
    }
    if (!(isfinite(p->Izz) && p->Izz > 0.0)) {
        *reason = must_be_positive;
        return "Izz";
    }
    if (!(isfinite(p->Jr) && p->Jr >= 0.0)) {
        *reason = must_be_non_negative;
        return "Jr";
    }
    if (!(isfinite(p->g) && p->g >= 0.0)) {
        *reason = must_be_non_negative;
        return "g";
    }
    *reason = NULL;
    return NULL;
}

void qr_coefficients(const QrParams *p, QrCoeffs *c) {
    c->inv_m = 1.0 / p->mass;
    c->g = p->g;
    c->a1 = p->arm_length / p->Ixx;
    c->a2 = p->arm_length / p->Iyy;
    c->a3 = 1.0 / p->Izz;
    c->b1 = (p->Iyy - p->Izz) / p->Ixx;
    c->b2 = p->Jr / p->Ixx;
    c->b3 = (p->Izz - p->Ixx) / p->Iyy;
    c->b4 = p->Jr / p->Iyy;
    c->b5 = (p->Ixx - p->Iyy) / p->Izz;
}

void qr_derivatives(const QrCoeffs *c, const double x[QR_NX], const double u[QR_NU],
                    double dx[QR_NX]) {
    const double cphi = cos(x[QR_PHI]), sphi = sin(x[QR_PHI]);
    const double cth = cos(x[QR_THETA]), sth = sin(x[QR_THETA]);
    const double cpsi = cos(x[QR_PSI]), spsi = sin(x[QR_PSI]);
    const double p = x[QR_PHI_DOT], q = x[QR_THETA_DOT], r = x[QR_PSI_DOT];
    const double thrust_per_mass = u[QR_U1] * c->inv_m;
    const double omega_r = u[QR_OMEGA_R];

    dx[QR_X] = x[QR_VX];
    dx[QR_Y] = x[QR_VY];
    dx[QR_Z] = x[QR_VZ];
    dx[QR_VX] = thrust_per_mass * (cphi * sth * cpsi + sphi * spsi) + u[QR_D_X];
    dx[QR_VY] = thrust_per_mass * (cphi * sth * spsi - sphi * cpsi) + u[QR_D_Y];
    dx[QR_VZ] = thrust_per_mass * (cphi * cth) - c->g + u[QR_D_Z];
    dx[QR_PHI] = p;
    dx[QR_THETA] = q;
    dx[QR_PSI] = r;
    dx[QR_PHI_DOT] = c->a1 * u[QR_U2] + c->b1 * q * r + c->b2 * omega_r * q + u[QR_D_ROLL];
    dx[QR_THETA_DOT] = c->a2 * u[QR_U3] + c->b3 * p * r - c->b4 * omega_r * p + u[QR_D_PITCH];
    dx[QR_PSI_DOT] = c->a3 * u[QR_U4] + c->b5 * p * q + u[QR_D_YAW];
}

void qr_rk4_step(const QrCoeffs *c, double x[QR_NX], const double u[QR_NU], double h) {
    double k1[QR_NX], k2[QR_NX], k3[QR_NX], k4[QR_NX], tmp[QR_NX];
    const double h2 = 0.5 * h, h6 = h / 6.0;
    int i;

    qr_derivatives(c, x, u, k1);
    for (i = 0; i < QR_NX; i++) tmp[i] = x[i] + h2 * k1[i];
    qr_derivatives(c, tmp, u, k2);
    for (i = 0; i < QR_NX; i++) tmp[i] = x[i] + h2 * k2[i];
    qr_derivatives(c, tmp, u, k3);
    for (i = 0; i < QR_NX; i++) tmp[i] = x[i] + h * k3[i];
    qr_derivatives(c, tmp, u, k4);
    for (i = 0; i < QR_NX; i++) x[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
}

int qr_integrate(const QrCoeffs *c, double x[QR_NX], const double u[QR_NU], double dt,
                 double h_max) {
    double work[QR_NX];
    double n_steps, h;
    long long k, n;
    int i;

    if (!(dt > 0.0)) return 0;

    /* Tolerate dt being a multiple of h_max up to rounding. */
    n_steps = ceil(dt / h_max * (1.0 - 1e-12));
    if (n_steps < 1.0) n_steps = 1.0;
    if (!(n_steps <= 1e12)) return -2;
    n = (long long)n_steps;
    h = dt / n_steps;

    memcpy(work, x, sizeof(work));
    for (k = 0; k < n; k++) qr_rk4_step(c, work, u, h);

    for (i = 0; i < QR_NX; i++) {
        if (!isfinite(work[i])) return -1;
    }
    memcpy(x, work, sizeof(work));
    return 0;
}
