/* allocator._native: the typed calls' common path in C (issue 27).

   Built at install time (setup.py) with DAQP's vendored C sources; when it could not be
   built, allocator falls back to the same steps in Python (allocator/_native_api.py).

   - problem_arrays(gam, w, d): AllocationProblem's common case, checked in one pass:
     read-only C-contiguous copies, or None (the general checks then name the fault).
   - box_arrays(lo, hi): Limits' common box, the same way.
   - floor_clear(gam, scale, d, floor2): True where σ_min(S Γ D^½) >= floor is clear
     (a Cholesky factorisation with a pivot margin), else False: the caller decides.
   - solve3(cols, d, w, ratio_min, wrench_tol): closed_form.solve_one (eq. 16 of one
     3-component sample on floats), bit for bit; NotImplemented for anything but lists
     or tuples of floats (the Python function then runs).
   - Workspace(m, n, settings, rtol): one DAQP workspace of form E, the scaled equality QP
         min ½‖u‖²  s.t.  (Γ√d) u = w,  lo/√d <= u <= hi/√d,   i = √d u,
     and Workspace.solve(gam, w, d, lo, hi, check), the steps of
     allocator.backends.daqp_._solve_slot in the same order: (x, iterations) when the
     answer is accepted, else an int code (the Python path then takes over):
         -1  a fused value check failed (check_sample_values names the field),
         -2  DAQP refused the update or did not answer optimal, or the answer failed the
             fused judge (the generic driver solves it),
         -3  not this path (another shape or number of coils with d > 0, a weight < 0,
             NaN or > 1 beside coils at 0, an array that is not an aligned float64
             ndarray; any strides are read in place).
     Arrays longer than the workspace's n are the reduced form: exactly n coils with
     d > 0, the others at d = 0 carry 0 (the answer has the arrays' length).
   The GIL is held throughout (a solve takes a few µs), so one workspace is never used
   by two threads at once. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_21_API_VERSION
#include <numpy/arrayobject.h>

#include <float.h>
#include <math.h>
#include <string.h>

#include "api.h"
#include "utils.h"

/* allocator.problem._SHORT: the longest vector of the construction fast paths */
#define NAT_SHORT 64

#define NAT_MASK (DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense)
/* the longest arrays of Workspace.solve's reduced form (coils at weight 0 beside n) */
#define NAT_FULL 512

static int nat_is_f64(PyObject *o, int ndim)
{
    PyArrayObject *a;
    if (!PyArray_Check(o)) return 0;
    a = (PyArrayObject *)o;
    return PyArray_NDIM(a) == ndim && PyArray_TYPE(a) == NPY_DOUBLE && PyArray_ISNOTSWAPPED(a);
}

/* a float64 array of ndim axes that can be read in place (any strides) */
static int nat_is_aligned_f64(PyObject *o, int ndim)
{
    return nat_is_f64(o, ndim) && PyArray_ISALIGNED((PyArrayObject *)o);
}

/* entry j of a 1-D array, entry (i, j) of a 2-D one, through the strides */
#define NAT_AT1(a, j) (*(const double *)(PyArray_BYTES(a) + (j) * PyArray_STRIDE(a, 0)))
#define NAT_AT2(a, i, j)                                                                  \
    (*(const double *)(PyArray_BYTES(a) + (i) * PyArray_STRIDE(a, 0)                      \
                       + (j) * PyArray_STRIDE(a, 1)))

/* a read-only C-contiguous copy */
static PyObject *nat_frozen_copy(PyObject *o)
{
    PyObject *c = PyArray_NewCopy((PyArrayObject *)o, NPY_CORDER);
    if (c != NULL) PyArray_CLEARFLAGS((PyArrayObject *)c, NPY_ARRAY_WRITEABLE);
    return c;
}

static int nat_all_finite(const double *v, npy_intp k)
{
    npy_intp j;
    for (j = 0; j < k; ++j)
        if (!(fabs(v[j]) <= DBL_MAX)) return 0;
    return 1;
}

/* ---- construction ---- */

static PyObject *nat_problem_arrays(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *g = NULL, *w = NULL, *d = NULL, *out;
    npy_intp m, n, j;
    const double *dv;
    (void)self;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "problem_arrays(gam, w, d)");
        return NULL;
    }
    if (!(nat_is_f64(args[0], 2) && nat_is_f64(args[1], 1) && nat_is_f64(args[2], 1)))
        Py_RETURN_NONE;
    m = PyArray_DIM((PyArrayObject *)args[0], 0);
    n = PyArray_DIM((PyArrayObject *)args[0], 1);
    if (!(m > 0 && m <= NAT_SHORT && n > 0 && n <= NAT_SHORT
          && PyArray_DIM((PyArrayObject *)args[1], 0) == m
          && PyArray_DIM((PyArrayObject *)args[2], 0) == n))
        Py_RETURN_NONE;
    g = nat_frozen_copy(args[0]);
    w = g ? nat_frozen_copy(args[1]) : NULL;
    d = w ? nat_frozen_copy(args[2]) : NULL;
    if (d == NULL) goto fail;
    dv = (const double *)PyArray_DATA((PyArrayObject *)d);
    for (j = 0; j < n; ++j)
        if (!(dv[j] > 0.0 && dv[j] <= 1.0)) goto none; /* NaN fails too */
    if (!nat_all_finite((const double *)PyArray_DATA((PyArrayObject *)g), m * n)
        || !nat_all_finite((const double *)PyArray_DATA((PyArrayObject *)w), m))
        goto none;
    out = PyTuple_Pack(3, g, w, d);
    Py_DECREF(g);
    Py_DECREF(w);
    Py_DECREF(d);
    return out;
none:
    Py_DECREF(g);
    Py_DECREF(w);
    Py_DECREF(d);
    Py_RETURN_NONE;
fail:
    Py_XDECREF(g);
    Py_XDECREF(w);
    return NULL;
}

static PyObject *nat_box_arrays(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *lo = NULL, *hi = NULL, *out;
    npy_intp n, j;
    const double *a, *b;
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "box_arrays(lower, upper)");
        return NULL;
    }
    if (!(nat_is_f64(args[0], 1) && nat_is_f64(args[1], 1))) Py_RETURN_NONE;
    n = PyArray_DIM((PyArrayObject *)args[0], 0);
    if (!(n > 0 && n <= NAT_SHORT && PyArray_DIM((PyArrayObject *)args[1], 0) == n))
        Py_RETURN_NONE;
    lo = nat_frozen_copy(args[0]);
    hi = lo ? nat_frozen_copy(args[1]) : NULL;
    if (hi == NULL) {
        Py_XDECREF(lo);
        return NULL;
    }
    a = (const double *)PyArray_DATA((PyArrayObject *)lo);
    b = (const double *)PyArray_DATA((PyArrayObject *)hi);
    for (j = 0; j < n; ++j) {
        /* lower <= upper (NaN fails), no lower +inf, no upper -inf */
        if (!(a[j] <= b[j] && a[j] < HUGE_VAL && b[j] > -HUGE_VAL)) {
            Py_DECREF(lo);
            Py_DECREF(hi);
            Py_RETURN_NONE;
        }
    }
    out = PyTuple_Pack(2, lo, hi);
    Py_DECREF(lo);
    Py_DECREF(hi);
    return out;
}

/* ---- eq. 16 of one 3-component sample (allocator.backends.closed_form.solve_one) ----
   The same operations in the same order on doubles (this file is compiled without
   reassociation or contraction, setup.py), so the answers equal the Python floats' to the
   last bit. Python's max() is written out: the first of equal values, and a NaN kept only
   where it comes first. */

/* the Python value max(a, b, c) */
static double nat_pymax3(double a, double b, double c)
{
    double r = a;
    if (b > r) r = b;
    if (c > r) r = c;
    return r;
}

/* the floats of a list or tuple of exactly k floats into out; 0 when it is not one */
static int nat_floats(PyObject *seq, Py_ssize_t k, double *out)
{
    Py_ssize_t j;
    PyObject **items;
    if (!(PyList_CheckExact(seq) || PyTuple_CheckExact(seq))) return 0;
    if (PySequence_Fast_GET_SIZE(seq) != k) return 0;
    items = PySequence_Fast_ITEMS(seq);
    for (j = 0; j < k; ++j) {
        if (!PyFloat_CheckExact(items[j])) return 0;
        out[j] = PyFloat_AS_DOUBLE(items[j]);
    }
    return 1;
}

static PyObject *nat_solve3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double g[3 * NAT_SHORT], d[NAT_SHORT], w[3], i[NAT_SHORT];
    double m00 = 0, m01 = 0, m02 = 0, m11 = 0, m12 = 0, m22 = 0;
    double c00, c01, c02, c11, c12, c22, det, prod, ratio, l0, l1, l2;
    double rx = 0, rz = 0, rt = 0, err;
    Py_ssize_t a, k;
    PyObject *cols, *out;
    (void)self;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "solve3(cols, d, w, ratio_min, wrench_tol)");
        return NULL;
    }
    cols = args[0];
    if (!(PyList_CheckExact(cols) || PyTuple_CheckExact(cols))) Py_RETURN_NOTIMPLEMENTED;
    a = PySequence_Fast_GET_SIZE(cols);
    if (a > NAT_SHORT || !nat_floats(args[1], a, d) || !nat_floats(args[2], 3, w)
        || !PyFloat_CheckExact(args[3]) || !PyFloat_CheckExact(args[4]))
        Py_RETURN_NOTIMPLEMENTED;
    for (k = 0; k < a; ++k)
        if (!nat_floats(PySequence_Fast_ITEMS(cols)[k], 3, g + 3 * k)) Py_RETURN_NOTIMPLEMENTED;
    for (k = 0; k < a; ++k) {
        const double gx = g[3 * k], gz = g[3 * k + 1], gt = g[3 * k + 2], dk = d[k];
        const double dgx = dk * gx, dgz = dk * gz, dgt = dk * gt;
        m00 += dgx * gx;
        m01 += dgx * gz;
        m02 += dgx * gt;
        m11 += dgz * gz;
        m12 += dgz * gt;
        m22 += dgt * gt;
    }
    /* _cofactor3 */
    c00 = m11 * m22 - m12 * m12;
    c01 = m02 * m12 - m01 * m22;
    c02 = m01 * m12 - m02 * m11;
    det = m00 * c00 + m01 * c01 + m02 * c02;
    prod = m00 * m11 * m22;
    ratio = prod > 0.0 ? det / prod : 0.0;
    if (!(ratio > PyFloat_AS_DOUBLE(args[3]))) Py_RETURN_NONE;
    c11 = m00 * m22 - m02 * m02;
    c12 = m01 * m02 - m00 * m12;
    c22 = m00 * m11 - m01 * m01;
    l0 = (c00 * w[0] + c01 * w[1] + c02 * w[2]) / det;
    l1 = (c01 * w[0] + c11 * w[1] + c12 * w[2]) / det;
    l2 = (c02 * w[0] + c12 * w[1] + c22 * w[2]) / det;
    for (k = 0; k < a; ++k) {
        const double gx = g[3 * k], gz = g[3 * k + 1], gt = g[3 * k + 2];
        const double ik = d[k] * (gx * l0 + gz * l1 + gt * l2);
        i[k] = ik;
        rx += gx * ik;
        rz += gz * ik;
        rt += gt * ik;
    }
    err = nat_pymax3(fabs(rx - w[0]), fabs(rz - w[1]), fabs(rt - w[2]));
    if (!(err <= PyFloat_AS_DOUBLE(args[4]) * nat_pymax3(fabs(w[0]), fabs(w[1]), fabs(w[2]))))
        Py_RETURN_NONE;
    out = PyList_New(a);
    if (out == NULL) return NULL;
    for (k = 0; k < a; ++k) {
        PyObject *v = PyFloat_FromDouble(i[k]);
        if (v == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, k, v);
    }
    return out;
}

/* ---- sigma_min(S Γ D^½) >= floor, where it is clear (closed_form.floor_clear) ----
   M = S Γ D Γᵀ S − floor² I by its Cholesky factorisation; 1 when every pivot exceeds
   NAT_PIVOT_MARGIN times the largest diagonal entry of S Γ D Γᵀ S (then LAPACK's
   factorisation of the same M, whose pivots differ by rounding, succeeds too), 0 when it
   is not clear (the caller's own test decides). */
#define NAT_PIVOT_MARGIN 1e-8
#define NAT_ROWS 8

static PyObject *nat_floor_clear(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    PyArrayObject *ga, *sa, *da;
    double m[NAT_ROWS * NAT_ROWS], sc[NAT_ROWS], floor2, top = 0;
    npy_intp r, c, k, a, rows;
    (void)self;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "floor_clear(gam, scale, d, floor2)");
        return NULL;
    }
    if (!(nat_is_aligned_f64(args[0], 2) && nat_is_aligned_f64(args[1], 1)
          && nat_is_aligned_f64(args[2], 1) && PyFloat_CheckExact(args[3])))
        Py_RETURN_FALSE;
    ga = (PyArrayObject *)args[0];
    sa = (PyArrayObject *)args[1];
    da = (PyArrayObject *)args[2];
    rows = PyArray_DIM(ga, 0);
    a = PyArray_DIM(ga, 1);
    floor2 = PyFloat_AS_DOUBLE(args[3]);
    if (!(rows > 0 && rows <= NAT_ROWS && PyArray_DIM(sa, 0) == rows && PyArray_DIM(da, 0) == a
          && floor2 >= 0.0 && floor2 <= DBL_MAX))
        Py_RETURN_FALSE;
    for (r = 0; r < rows; ++r) sc[r] = NAT_AT1(sa, r);
    for (r = 0; r < rows; ++r)
        for (c = 0; c <= r; ++c) {
            double t = 0;
            for (k = 0; k < a; ++k) t += NAT_AT2(ga, r, k) * NAT_AT1(da, k) * NAT_AT2(ga, c, k);
            m[r * NAT_ROWS + c] = sc[r] * sc[c] * t;
        }
    for (r = 0; r < rows; ++r) {
        const double v = m[r * NAT_ROWS + r];
        if (!(fabs(v) <= DBL_MAX)) Py_RETURN_FALSE; /* NaN or inf: not clear */
        if (v > top) top = v;
        m[r * NAT_ROWS + r] = v - floor2;
    }
    /* the lower factor in place, row by row */
    for (r = 0; r < rows; ++r) {
        for (c = 0; c <= r; ++c) {
            double t = m[r * NAT_ROWS + c];
            for (k = 0; k < c; ++k) t -= m[r * NAT_ROWS + k] * m[c * NAT_ROWS + k];
            if (c == r) {
                if (!(t > NAT_PIVOT_MARGIN * top)) Py_RETURN_FALSE;
                m[r * NAT_ROWS + r] = sqrt(t);
            } else {
                m[r * NAT_ROWS + c] = t / m[c * NAT_ROWS + c];
            }
        }
    }
    Py_RETURN_TRUE;
}

/* ---- the DAQP workspace of form E ---- */

typedef struct {
    PyObject_HEAD
    int m, n, ready;
    double rtol; /* the fused judge's wrench tolerance (QP_WRENCH_RTOL) */
    DAQPProblem qp;
    DAQPWorkspace work;
    double *buf; /* H (n*n) | f (n) | A (m*n) | bu (n+m) | bl (n+m) | sq (n) | u (n) */
    double *H, *f, *A, *bu, *bl, *sq, *u;
    int *sense;
} NatWorkspace;

static void nat_ws_dealloc(NatWorkspace *s)
{
    if (s->ready) {
        free_daqp_workspace(&s->work); /* frees the settings too */
        free_daqp_ldp(&s->work);
    } else if (s->work.settings != NULL) {
        free(s->work.settings);
    }
    PyMem_Free(s->buf);
    PyMem_Free(s->sense);
    Py_TYPE(s)->tp_free((PyObject *)s);
}

/* one DAQPSettings field by its name (the keys of daqp.Model().settings) */
static int nat_set(DAQPSettings *st, const char *key, PyObject *value)
{
#define NAT_F(name)                                                                       \
    if (strcmp(key, #name) == 0) {                                                        \
        double v = PyFloat_AsDouble(value);                                               \
        if (v == -1.0 && PyErr_Occurred()) return -1;                                     \
        st->name = v;                                                                     \
        return 0;                                                                         \
    }
#define NAT_I(name)                                                                       \
    if (strcmp(key, #name) == 0) {                                                        \
        long v = PyLong_AsLong(value);                                                    \
        if (v == -1 && PyErr_Occurred()) return -1;                                       \
        st->name = (int)v;                                                                \
        return 0;                                                                         \
    }
    NAT_F(primal_tol)
    NAT_F(dual_tol)
    NAT_F(zero_tol)
    NAT_F(pivot_tol)
    NAT_F(progress_tol)
    NAT_I(cycle_tol)
    NAT_I(iter_limit)
    NAT_F(fval_bound)
    NAT_F(eps_prox)
    NAT_F(eta_prox)
    NAT_F(rho_soft)
    NAT_F(w_soft)
    NAT_F(rel_subopt)
    NAT_F(abs_subopt)
    NAT_F(sing_tol)
    NAT_F(refactor_tol)
    NAT_F(time_limit)
    NAT_I(eq_reduction)
    NAT_I(presolve)
#undef NAT_F
#undef NAT_I
    PyErr_Format(PyExc_ValueError, "Workspace: DAQP has no setting %s", key);
    return -1;
}

static int nat_ws_init(NatWorkspace *s, PyObject *args, PyObject *kwds)
{
    int m, n, i, rc;
    PyObject *settings, *key, *value;
    Py_ssize_t pos = 0;
    double t = 0;
    static char *kw[] = {"m", "n", "settings", "rtol", NULL};
    if (s->buf != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Workspace: already set up");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "iiO!d", kw, &m, &n, &PyDict_Type, &settings,
                                     &s->rtol))
        return -1;
    if (!(s->rtol > 0.0 && s->rtol < 1.0)) {
        PyErr_Format(PyExc_ValueError, "Workspace: needs 0 < rtol < 1, got %g", s->rtol);
        return -1;
    }
    if (!(m > 0 && n >= m && n <= NAT_SHORT)) {
        PyErr_Format(PyExc_ValueError, "Workspace: needs 0 < m <= n <= %d, got m=%d n=%d",
                     NAT_SHORT, m, n);
        return -1;
    }
    s->m = m;
    s->n = n;
    s->buf = PyMem_Calloc((size_t)(n * n + n + m * n + 2 * (n + m) + 2 * n), sizeof(double));
    s->sense = PyMem_Calloc((size_t)(n + m), sizeof(int));
    if (s->buf == NULL || s->sense == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    s->H = s->buf;
    s->f = s->H + n * n;
    s->A = s->f + n;
    s->bu = s->A + m * n;
    s->bl = s->bu + n + m;
    s->sq = s->bl + n + m;
    s->u = s->sq + n;
    for (i = 0; i < n; ++i) {
        s->H[i * n + i] = 1.0;
        s->bu[i] = HUGE_VAL;
        s->bl[i] = -HUGE_VAL;
    }
    for (i = 0; i < m; ++i) {
        s->A[i * n + i] = 1.0; /* independent rows for the set-up */
        s->sense[n + i] = 5;   /* equality: active and immutable */
    }
    memset(&s->qp, 0, sizeof s->qp);
    s->qp.n = n;
    s->qp.m = n + m;
    s->qp.ms = n;
    s->qp.H = s->H;
    s->qp.f = s->f;
    s->qp.A = s->A;
    s->qp.bupper = s->bu;
    s->qp.blower = s->bl;
    s->qp.sense = s->sense;
    memset(&s->work, 0, sizeof s->work);
    allocate_daqp_settings(&s->work);
    if (s->work.settings == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    rc = setup_daqp_main(&s->qp, &s->work, &t, 0);
    if (rc < 0) {
        /* (setup_daqp_main frees the settings on failure) */
        s->work.settings = NULL;
        PyErr_Format(PyExc_ValueError, "Workspace: DAQP setup exit flag %d", rc);
        return -1;
    }
    s->ready = 1;
    /* the settings after the set-up, as daqp.Model's setter applies them */
    while (PyDict_Next(settings, &pos, &key, &value)) {
        const char *k = PyUnicode_AsUTF8(key);
        if (k == NULL || nat_set(s->work.settings, k, value) < 0) return -1;
    }
    return 0;
}

static PyObject *nat_ws_solve(NatWorkspace *s, PyObject *const *args, Py_ssize_t nargs)
{
    const int m = s->m, n = s->n;
    PyArrayObject *ga, *wa, *da, *la, *ha;
    double rr = 0, ww = 0, xx = 0, *x, *u = s->u, *wv = s->bl + n; /* w is in the bounds */
    int i, j, check, up, inside = 1, cnt = 0, idx[NAT_FULL];
    npy_intp full;
    DAQPResult res;
    PyObject *xo;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError, "solve(gam, w, d, lo, hi, check)");
        return NULL;
    }
    if (!s->ready) {
        PyErr_SetString(PyExc_RuntimeError,
                        "Workspace: not set up (call Workspace(m, n, settings, rtol))");
        return NULL;
    }
    if (!(nat_is_aligned_f64(args[0], 2) && nat_is_aligned_f64(args[1], 1)
          && nat_is_aligned_f64(args[2], 1) && nat_is_aligned_f64(args[3], 1)
          && nat_is_aligned_f64(args[4], 1)))
        return PyLong_FromLong(-3);
    ga = (PyArrayObject *)args[0];
    wa = (PyArrayObject *)args[1];
    da = (PyArrayObject *)args[2];
    la = (PyArrayObject *)args[3];
    ha = (PyArrayObject *)args[4];
    full = PyArray_DIM(da, 0);
    if (!(full >= n && full <= NAT_FULL && PyArray_DIM(ga, 0) == m && PyArray_DIM(ga, 1) == full
          && PyArray_DIM(wa, 0) == m && PyArray_DIM(la, 0) == full
          && PyArray_DIM(ha, 0) == full))
        return PyLong_FromLong(-3);
    check = PyObject_IsTrue(args[5]);
    if (check < 0) return NULL;
    /* the coils of this workspace: every weight > 0 (n of them); with more entries, the
       others at weight 0 exactly (the reduced form: they carry 0), every weight <= 1 */
    for (j = 0; j < full; ++j) {
        const double dj = NAT_AT1(da, j);
        if (dj > 0.0) {
            if (cnt == n) return PyLong_FromLong(-3); /* another workspace's */
            idx[cnt++] = j;
        } else if (!(dj == 0.0 && full > n)) {
            return PyLong_FromLong(-3); /* NaN, < 0, or 0 in the full form: Python's */
        }
        if (full > n && !(dj <= 1.0)) return PyLong_FromLong(-3);
    }
    if (cnt != n) return PyLong_FromLong(-3);
    if (check) {
        /* the fused checks of _solve_slot and _sample_reduced: no NaN or crossed bound,
           d <= 1, finite Γ (every coil) and w, a coil of weight 0 admits 0 */
        for (j = 0; j < full; ++j) {
            const double lj = NAT_AT1(la, j), hj = NAT_AT1(ha, j), dj = NAT_AT1(da, j);
            if (!(lj <= hj && dj <= 1.0)) return PyLong_FromLong(-1);
            if (dj == 0.0 && !(lj <= 0.0 && 0.0 <= hj)) return PyLong_FromLong(-1);
        }
        for (i = 0; i < m; ++i) {
            if (!(fabs(NAT_AT1(wa, i)) <= DBL_MAX)) return PyLong_FromLong(-1);
            for (j = 0; j < full; ++j)
                if (!(fabs(NAT_AT2(ga, i, j)) <= DBL_MAX)) return PyLong_FromLong(-1);
        }
    }
    /* the scaled variables u = i/√d of the coils with d > 0: bounds, equality rows, Γ√d;
       the working set reset (sense passed on every update, as the Python backend does) */
    for (j = 0; j < n; ++j) {
        const int c = idx[j];
        const double q = sqrt(NAT_AT1(da, c));
        s->sq[j] = q;
        s->bl[j] = NAT_AT1(la, c) / q;
        s->bu[j] = NAT_AT1(ha, c) / q;
        s->sense[j] = 0;
    }
    for (i = 0; i < m; ++i) {
        const double wi = NAT_AT1(wa, i);
        s->bl[n + i] = wi;
        s->bu[n + i] = wi;
        s->sense[n + i] = 5;
        for (j = 0; j < n; ++j) s->A[i * n + j] = NAT_AT2(ga, i, idx[j]) * s->sq[j];
    }
    up = daqp_update_ldp(NAT_MASK, &s->work, &s->qp);
    if (up < 0) return PyLong_FromLong(-2);
    memset(&res, 0, sizeof res);
    res.x = u;
    res.lam = NULL;
    daqp_solve(&res, &s->work);
    if (res.exitflag != 1) return PyLong_FromLong(-2);
    /* the fused judge: ‖G u − w‖₂² <= rtol²‖w‖₂²/m, every bound within 1e-9‖u‖ */
    for (i = 0; i < m; ++i) {
        double r = 0;
        for (j = 0; j < n; ++j) r += s->A[i * n + j] * u[j];
        r -= wv[i];
        rr += r * r;
        ww += wv[i] * wv[i];
    }
    if (!(rr <= s->rtol * s->rtol * ww / m)) return PyLong_FromLong(-2);
    for (j = 0; j < n; ++j) {
        xx += u[j] * u[j];
        if (!(s->bl[j] <= u[j] && u[j] <= s->bu[j])) inside = 0;
    }
    if (!inside) {
        const double t = 1e-9 * sqrt(xx);
        for (j = 0; j < n; ++j)
            if (!(s->bl[j] <= u[j] + t && u[j] - t <= s->bu[j])) return PyLong_FromLong(-2);
    }
    xo = PyArray_ZEROS(1, &full, NPY_DOUBLE, 0);
    if (xo == NULL) return NULL;
    x = (double *)PyArray_DATA((PyArrayObject *)xo);
    for (j = 0; j < n; ++j) x[idx[j]] = u[j] * s->sq[j];
    {
        PyObject *it = PyLong_FromLong((long)res.iter), *out;
        if (it == NULL) {
            Py_DECREF(xo);
            return NULL;
        }
        out = PyTuple_Pack(2, xo, it);
        Py_DECREF(xo);
        Py_DECREF(it);
        return out;
    }
}

static PyObject *nat_ws_shape(NatWorkspace *s, void *closure)
{
    (void)closure;
    return Py_BuildValue("(ii)", s->m, s->n);
}

static PyMethodDef nat_ws_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))nat_ws_solve, METH_FASTCALL,
     "solve(gam, w, d, lo, hi, check) -> (currents, iterations) or an int code"},
    {NULL, NULL, 0, NULL}};

static PyGetSetDef nat_ws_getset[] = {
    {"shape", (getter)nat_ws_shape, NULL, "(m, n): rows and coils", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject NatWorkspaceType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "allocator._native.Workspace",
    .tp_basicsize = sizeof(NatWorkspace),
    .tp_dealloc = (destructor)nat_ws_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Workspace(m, n, settings, rtol): a DAQP workspace of form E (see the module).",
    .tp_methods = nat_ws_methods,
    .tp_getset = nat_ws_getset,
    .tp_init = (initproc)nat_ws_init,
    .tp_new = PyType_GenericNew,
};

static PyMethodDef nat_methods[] = {
    {"problem_arrays", (PyCFunction)(void (*)(void))nat_problem_arrays, METH_FASTCALL,
     "problem_arrays(gam, w, d) -> read-only copies, or None (not the common problem)"},
    {"solve3", (PyCFunction)(void (*)(void))nat_solve3, METH_FASTCALL,
     "solve3(cols, d, w, ratio_min, wrench_tol) -> currents, None (a test fails) or NotImplemented"},
    {"floor_clear", (PyCFunction)(void (*)(void))nat_floor_clear, METH_FASTCALL,
     "floor_clear(gam, scale, d, floor2) -> True where sigma_min(S G D^1/2) >= floor is clear"},
    {"box_arrays", (PyCFunction)(void (*)(void))nat_box_arrays, METH_FASTCALL,
     "box_arrays(lower, upper) -> read-only copies, or None (not the common box)"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef nat_module = {PyModuleDef_HEAD_INIT, "allocator._native",
                                        "The typed calls' common path in C (issue 27).", -1,
                                        nat_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__native(void)
{
    PyObject *mod;
    import_array();
    if (PyType_Ready(&NatWorkspaceType) < 0) return NULL;
    mod = PyModule_Create(&nat_module);
    if (mod == NULL) return NULL;
    Py_INCREF(&NatWorkspaceType);
    if (PyModule_AddObject(mod, "Workspace", (PyObject *)&NatWorkspaceType) < 0) {
        Py_DECREF(&NatWorkspaceType);
        Py_DECREF(mod);
        return NULL;
    }
    if (PyModule_AddIntConstant(mod, "SHORT", NAT_SHORT) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
