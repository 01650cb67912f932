/*
 * The Python extension controller._dense_qp: make_problem, tick_batch and solve_qp over the
 * plain-C core (dense_qp_core.c, which also compiles into the exported controller FMU).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdlib.h>
#include <string.h>

#include "dense_qp_core.h"

/* ------------------------------------------------------------------ Python glue */

static void problem_free(PyObject *capsule) {
    dqp_problem_release(PyCapsule_GetPointer(capsule, "dense_qp.problem"));
}

static int get_doubles(PyObject *obj, Py_ssize_t expected, const char *name, Py_buffer *view) {
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (view->format == NULL || strcmp(view->format, "d") != 0 ||
        view->len != expected * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd contiguous float64 values", name, expected);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Copy the float64 buffers objs[0..count-1] (sizes[i] values each) into one malloc'd block. */
static double *copy_block(int count, PyObject **objs, const Py_ssize_t *sizes, const char **names,
                          double ***targets) {
    Py_ssize_t total = 0;
    for (int i = 0; i < count; ++i) total += sizes[i];
    double *block = malloc(sizeof(double) * (size_t)(total > 0 ? total : 1));
    if (block == NULL) { PyErr_NoMemory(); return NULL; }
    double *cursor = block;
    for (int i = 0; i < count; ++i) {
        Py_buffer view;
        if (get_doubles(objs[i], sizes[i], names[i], &view) < 0) { free(block); return NULL; }
        memcpy(cursor, view.buf, sizeof(double) * (size_t)sizes[i]);
        PyBuffer_Release(&view);
        *targets[i] = cursor;
        cursor += sizes[i];
    }
    return block;
}

static PyObject *make_problem(PyObject *self, PyObject *args) {
    (void)self;
    int n, rows, n_e, n_aug, n_s;
    double feas_tol;
    PyObject *H, *J0, *Gamma, *fused, *theta0, *rho, *zeta, *H_w, *J0_w, *Gamma_w;
    if (!PyArg_ParseTuple(args, "iiiidOOOOOiOOOOO", &n, &rows, &n_e, &n_aug, &feas_tol,
                          &H, &J0, &Gamma, &fused, &theta0, &n_s, &rho, &zeta, &H_w, &J0_w,
                          &Gamma_w))
        return NULL;
    if (n < 1 || n_s < 0 || n + n_s > MAX_VARS || rows < 0 || rows + n_s > MAX_ROWS || n_e < 0 ||
        n_aug < 0 || n_aug > n_e) {
        PyErr_Format(PyExc_ValueError, "problem too large for the dense solver (%d variables, "
                     "%d slacks, %d rows; at most %d variables and slacks, %d rows)", n, n_s, rows,
                     MAX_VARS, MAX_ROWS);
        return NULL;
    }
    problem_t *p = calloc(1, sizeof(problem_t));
    if (p == NULL) return PyErr_NoMemory();
    {
        PyObject *objs[5] = {H, J0, Gamma, fused, theta0};
        Py_ssize_t sizes[5] = {(Py_ssize_t)n * n, (Py_ssize_t)n * n, (Py_ssize_t)rows * n,
                               (Py_ssize_t)(2 * n + rows) * n_e, rows};
        const char *names[5] = {"H", "J0", "Gamma", "fused", "theta0"};
        double **targets[5] = {&p->H, &p->J0, &p->Gamma, &p->fused, &p->theta0};
        if (copy_block(5, objs, sizes, names, targets) == NULL) { free(p); return NULL; }
    }
    p->n = n; p->rows = rows; p->n_e = n_e; p->n_aug = n_aug; p->feas_tol = feas_tol;
    p->n_s = n_s;
    if (n_s > 0) {
        problem_t *s = calloc(1, sizeof(problem_t));
        if (s == NULL) { dqp_problem_release(p); return PyErr_NoMemory(); }
        const int n_w = n + n_s, rows_w = rows + n_s;
        PyObject *objs[5] = {H_w, J0_w, Gamma_w, rho, zeta};
        Py_ssize_t sizes[5] = {(Py_ssize_t)n_w * n_w, (Py_ssize_t)n_w * n_w,
                               (Py_ssize_t)rows_w * n_w, n_s, n_s};
        const char *names[5] = {"H_w", "J0_w", "Gamma_w", "rho", "zeta"};
        double *unused_rho, *unused_zeta;
        double **targets[5] = {&s->H, &s->J0, &s->Gamma, &unused_rho, &unused_zeta};
        if (copy_block(5, objs, sizes, names, targets) == NULL) { free(s); dqp_problem_release(p); return NULL; }
        s->n = n_w; s->rows = rows_w;
        p->rho = unused_rho; p->zeta = unused_zeta; /* inside s's block, freed with it */
        p->soft = s;
    }
    return PyCapsule_New(p, "dense_qp.problem", problem_free);
}

static PyObject *tick_batch(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *capsule, *v_obj, *out_obj;
    if (!PyArg_ParseTuple(args, "OOO", &capsule, &v_obj, &out_obj)) return NULL;
    problem_t *p = PyCapsule_GetPointer(capsule, "dense_qp.problem");
    if (p == NULL) return NULL;
    Py_buffer v, out;
    if (PyObject_GetBuffer(v_obj, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(out_obj, &out, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&v);
        return NULL;
    }
    Py_ssize_t width = dqp_record_width(p), count = p->n_e ? v.len / (Py_ssize_t)sizeof(double) / p->n_e : 0;
    if (strcmp(v.format, "d") != 0 || strcmp(out.format, "d") != 0 || p->n_e == 0 ||
        v.len != count * p->n_e * (Py_ssize_t)sizeof(double) ||
        out.len != count * width * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&v);
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_ValueError, "tick_batch: v must be (k, n_e) and out (k, record width) float64");
        return NULL;
    }
    const double *vs = v.buf;
    double *os = out.buf;
    for (Py_ssize_t k = 0; k < count; ++k) dqp_mpc_tick(p, vs + k * p->n_e, os + k * width);
    PyBuffer_Release(&v);
    PyBuffer_Release(&out);
    Py_RETURN_NONE;
}

static PyObject *solve_qp(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *capsule, *q_obj, *theta_obj, *out_obj;
    int rows;
    if (!PyArg_ParseTuple(args, "OOOiO", &capsule, &q_obj, &theta_obj, &rows, &out_obj)) return NULL;
    problem_t *p = PyCapsule_GetPointer(capsule, "dense_qp.problem");
    if (p == NULL) return NULL;
    if (rows < 0 || rows > p->rows) { PyErr_SetString(PyExc_ValueError, "solve_qp: bad row count"); return NULL; }
    Py_buffer q, theta, out;
    if (get_doubles(q_obj, p->n, "q", &q) < 0) return NULL;
    if (get_doubles(theta_obj, p->rows, "theta", &theta) < 0) { PyBuffer_Release(&q); return NULL; }
    if (PyObject_GetBuffer(out_obj, &out, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0 ||
        out.len != (Py_ssize_t)sizeof(double) * dqp_record_width(p) || strcmp(out.format, "d") != 0) {
        if (!PyErr_Occurred()) { PyBuffer_Release(&out); PyErr_SetString(PyExc_ValueError, "solve_qp: out must be the record width, float64"); }
        PyBuffer_Release(&q);
        PyBuffer_Release(&theta);
        return NULL;
    }
    dqp_solve_qp(p, rows, q.buf, theta.buf, out.buf);
    PyBuffer_Release(&q);
    PyBuffer_Release(&theta);
    PyBuffer_Release(&out);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"make_problem", make_problem, METH_VARARGS,
     "make_problem(n, rows, n_e, n_aug, feas_tol, H, J0, Gamma, fused, theta0, n_s, rho, zeta, "
     "H_w, J0_w, Gamma_w)"},
    {"tick_batch", tick_batch, METH_VARARGS,
     "tick_batch(problem, v (k, n_e), out (k, 2 n + 2 n_s + 5)): one MPC tick per row of v"},
    {"solve_qp", solve_qp, METH_VARARGS,
     "solve_qp(problem, q, theta, rows, out (record width)): the QP on the first `rows` rows"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_dense_qp", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__dense_qp(void) { return PyModule_Create(&module); }
