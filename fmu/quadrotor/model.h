/*
 * Quadrotor rigid-body plant: equations of motion and a fixed-step RK4 integrator.
 *
 * This file knows nothing about FMI; the FMI 2.0 glue lives in fmi2Functions.c.
 *
 * World frame ENU (z up). State order:
 *   x y z vx vy vz phi theta psi phi_dot theta_dot psi_dot
 * Input order:
 *   U1 (thrust) U2 (roll) U3 (pitch) U4 (yaw) Omega_r d_roll d_pitch d_yaw d_x d_y d_z
 */
#ifndef QUADROTOR_MODEL_H
#define QUADROTOR_MODEL_H

#define QR_NX 12 /* number of states */
#define QR_NU 11 /* number of inputs */

/* State indices. */
enum {
    QR_X = 0, QR_Y, QR_Z, QR_VX, QR_VY, QR_VZ,
    QR_PHI, QR_THETA, QR_PSI, QR_PHI_DOT, QR_THETA_DOT, QR_PSI_DOT
};

/* Input indices. */
enum {
    QR_U1 = 0, QR_U2, QR_U3, QR_U4, QR_OMEGA_R,
    QR_D_ROLL, QR_D_PITCH, QR_D_YAW, QR_D_X, QR_D_Y, QR_D_Z
};

/* Physical parameters. */
typedef struct {
    double mass;       /* m  [kg] */
    double arm_length; /* l  [m] */
    double Ixx;        /* [kg.m2] */
    double Iyy;        /* [kg.m2] */
    double Izz;        /* [kg.m2] */
    double Jr;         /* rotor inertia [kg.m2] */
    double g;          /* gravity [m/s2] */
} QrParams;

/* Coefficients derived from QrParams (see qr_coefficients). */
typedef struct {
    double inv_m, g;
    double a1, a2, a3;
    double b1, b2, b3, b4, b5;
} QrCoeffs;

/*
 * Check the parameters for physical consistency.
 * Returns NULL when valid, otherwise the name of the first offending parameter
 * and a short reason in *reason.
 */
const char *qr_check_params(const QrParams *p, const char **reason);

/* Compute the derived coefficients (parameters must be valid). */
void qr_coefficients(const QrParams *p, QrCoeffs *c);

/* Right-hand side: dx = f(x, u). */
void qr_derivatives(const QrCoeffs *c, const double x[QR_NX], const double u[QR_NU],
                    double dx[QR_NX]);

/* One classical RK4 step of size h with inputs held constant. */
void qr_rk4_step(const QrCoeffs *c, double x[QR_NX], const double u[QR_NU], double h);

/*
 * Integrate over dt with inputs held constant, using n = ceil(dt / h_max) equal
 * RK4 sub-steps of size dt / n (<= h_max). Returns 0 on success; returns -1 and
 * leaves x unchanged if the result is not finite; returns -2 (x unchanged) if more
 * than 1e12 sub-steps would be needed.
 */
int qr_integrate(const QrCoeffs *c, double x[QR_NX], const double u[QR_NU], double dt,
                 double h_max);

#endif /* QUADROTOR_MODEL_H */
