/* ---- constrained commutation: the engine's priority path on DAQP (allocator/emit_limits.py) ----
   The same steps as allocator.Plan.step on the "daqp" backend, in the same order:
     box (peak, slew window with back-EMF, forced coils) → fast path (DAQP equality QP,
     unscaled, acceptance tests of allocator/backends/daqp_.py) → else the scaled driver
     (allocator/backends/_driver.py): equality QP on equilibrated rows, and where the
     demand is not met the two stages (stage 1: lifted least squares, polished onto its
     exact active face; stage 2: least loss on the stage-1 face) → the judge's status.
   Everything is sized at compile time; the DAQP workspaces are set up once by
   cbl_init (the only allocation) and only updated by cbl_step. */

#define CBL_RTOL 1e-7           /* QP_WRENCH_RTOL: the demand counts as met */
#define CBL_WRENCH_TOL 1e-7     /* the driver's _meets on scaled data */
#define CBL_BOUND_RTOL 1e-6     /* the judge's bound tolerance (of the current scale) */
#define CBL_RANK_RATIO 1e-10    /* equality_rows: Hadamard ratio below which the SVD decides */
#define CBL_POLISH_RATIO 1e-6   /* near_singular */
#define CBL_SV_RTOL 1e-9        /* singular values below this x the largest are 0 */
#define CBL_RANGE_RTOL 1e-9     /* demand outside the range of the rows: unreachable */
#define CBL_RELAX_BOUND 1e9     /* scaled bounds beyond this go to DAQP as infinite */
#define CBL_RCOND 1e-10         /* least-squares cut-off of the stage-1 polish */
#define CBL_JACOBI_SWEEPS 30    /* the fixed bound of the one-sided Jacobi SVD */
#define CBL_WEIGHT_FLOOR 1e-6   /* weight of a coil forced into the problem by the window */

/* the rows of one QP: DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense, as the Python
   backend updates (the working set reset on every update) */
#define CBL_MASK (DAQP_UPDATE_M | DAQP_UPDATE_d | DAQP_UPDATE_sense)

static double cbl_maxabs(const double *v, int n)
{
    double s = 0;
    int j;
    for (j = 0; j < n; ++j)
        if (fabs(v[j]) > s) s = fabs(v[j]);
    return s;
}

static double cbl_clip(double v, double lo, double hi)
{
    /* numpy.clip(v, lo, hi) = min(max(v, lo), hi) */
    double t = v < lo ? lo : v;
    return t > hi ? hi : t;
}

/* ---- DAQP slots ---- */
static int cbl_slot_setup(cbl_slot *s, int rows, int k, int lifted)
{
    int i, nx = lifted ? k + rows : k, nb = nx;
    double t = 0;
    memset(s, 0, sizeof *s);
    s->rows = rows;
    s->nx = nx;
    s->nb = nb;
    s->k = k;
    for (i = 0; i < nx; ++i) {
        s->H[i * nx + i] = lifted ? (i < k ? 0.0 : 1.0) : 1.0;
        s->f[i] = 0.0;
    }
    for (i = 0; i < rows; ++i) {
        if (lifted)
            s->A[i * nx + k + i] = -1.0;
        else
            s->A[i * nx + i] = 1.0;
    }
    for (i = 0; i < nb; ++i) {
        s->bu[i] = HUGE_VAL;
        s->bl[i] = -HUGE_VAL;
        s->sense[i] = 0;
    }
    for (i = nb; i < nb + rows; ++i) {
        s->bu[i] = 0.0;
        s->bl[i] = 0.0;
        s->sense[i] = 5; /* equality: active and immutable */
    }
    s->qp.n = nx;
    s->qp.m = nb + rows;
    s->qp.ms = nb;
    s->qp.H = s->H;
    s->qp.f = s->f;
    s->qp.A = s->A;
    s->qp.bupper = s->bu;
    s->qp.blower = s->bl;
    s->qp.sense = s->sense;
    s->qp.break_points = NULL;
    s->qp.nh = 0;
    s->qp.problem_type = 0;
    allocate_daqp_settings(&s->work);
    if (s->work.settings == NULL) return -100;
    i = setup_daqp_main(&s->qp, &s->work, &t, 0);
    if (i < 0) return i;
    s->work.settings->primal_tol = CBL_PRIMAL_TOL; /* the backend's DEFAULT_SETTINGS */
    s->ready = 1;
    return 0;
}

/* One QP on slot s: rows (rows x k, row-major, stride k) g, right-hand side b, bounds on
   the first k variables. Returns DAQP's exit flag (1 optimal, -1 infeasible), or -99 when
   DAQP refused the update. The answer in s->x. */
static int cbl_slot_solve(cbl_slot *s, const double *g, const double *b, const double *lb,
                          const double *ub, long *iters)
{
    const int rows = s->rows, k = s->k, nx = s->nx, nb = s->nb;
    int i, j, up;
    DAQPResult res;
    for (j = 0; j < k; ++j) {
        s->bl[j] = lb[j];
        s->bu[j] = ub[j];
    }
    for (i = 0; i < rows; ++i) {
        s->bl[nb + i] = b[i];
        s->bu[nb + i] = b[i];
        for (j = 0; j < k; ++j) s->A[i * nx + j] = g[i * k + j];
    }
    for (i = 0; i < nb; ++i) s->sense[i] = 0;
    for (i = nb; i < nb + rows; ++i) s->sense[i] = 5;
    up = daqp_update_ldp(CBL_MASK, &s->work, &s->qp);
    if (up < 0) return -99;
    memset(&res, 0, sizeof res);
    res.x = s->x;
    res.lam = s->lam;
    daqp_solve(&res, &s->work);
    *iters += res.iter;
    return res.exitflag;
}

/* ---- small dense linear algebra (fixed bounds) ---- */

/* det(M)/prod(diag(M)) of the symmetric r x r matrix q (allocator.backends._scale._hadamard) */
static double cbl_hadamard(const double *q, int r)
{
    double prod, a[CBL_M * CBL_M], det = 1, t;
    int i, j, c, piv;
    if (r == 1) return q[0] > 0 ? 1.0 : 0.0;
    if (r == 2) {
        prod = q[0] * q[3];
        return prod > 0 ? (prod - q[1] * q[1]) / prod : 0.0;
    }
    if (r == 3) {
        const double qa = q[0], qb = q[1], qc = q[2], qe = q[4], qf = q[5], qi = q[8];
        prod = qa * qe * qi;
        if (!(prod > 0)) return 0.0;
        return (qa * (qe * qi - qf * qf) - qb * (qb * qi - qc * qf) + qc * (qb * qf - qc * qe)) /
               prod;
    }
    prod = 1;
    for (i = 0; i < r; ++i) prod *= q[i * r + i];
    if (!(prod > 0)) return 0.0;
    for (i = 0; i < r * r; ++i) a[i] = q[i];
    for (c = 0; c < r; ++c) { /* LU with partial pivoting */
        piv = c;
        for (i = c + 1; i < r; ++i)
            if (fabs(a[i * r + c]) > fabs(a[piv * r + c])) piv = i;
        if (a[piv * r + c] == 0) return 0.0;
        if (piv != c) {
            for (j = 0; j < r; ++j) {
                t = a[c * r + j];
                a[c * r + j] = a[piv * r + j];
                a[piv * r + j] = t;
            }
            det = -det;
        }
        det *= a[c * r + c];
        for (i = c + 1; i < r; ++i) {
            t = a[i * r + c] / a[c * r + c];
            for (j = c; j < r; ++j) a[i * r + j] -= t * a[c * r + j];
        }
    }
    return det / prod;
}

/* Gram matrix q = g gᵀ of the r x k rows g */
static void cbl_gram(const double *g, int r, int k, double *q)
{
    int a, b, j;
    for (a = 0; a < r; ++a)
        for (b = a; b < r; ++b) {
            double s = 0;
            for (j = 0; j < k; ++j) s += g[a * k + j] * g[b * k + j];
            q[a * r + b] = q[b * r + a] = s;
        }
}

/* One-sided Jacobi SVD of the r x k rows g (r <= CBL_M): on return the rows of bt are
   mutually orthogonal, bt = Qᵀ g with Q orthogonal (qt holds Qᵀ, r x r), sorted by
   decreasing norm sv (the singular values). At most CBL_JACOBI_SWEEPS sweeps. */
static void cbl_svd_rows(const double *g, int r, int k, double *bt, double *qt, double *sv)
{
    int i, j, p, q, sweep, rotated;
    for (i = 0; i < r * k; ++i) bt[i] = g[i];
    for (i = 0; i < r; ++i)
        for (j = 0; j < r; ++j) qt[i * r + j] = i == j ? 1.0 : 0.0;
    for (sweep = 0; sweep < CBL_JACOBI_SWEEPS; ++sweep) {
        rotated = 0;
        for (p = 0; p < r; ++p)
            for (q = p + 1; q < r; ++q) {
                double al = 0, be = 0, ga = 0, zeta, t, c, s;
                for (j = 0; j < k; ++j) {
                    al += bt[p * k + j] * bt[p * k + j];
                    be += bt[q * k + j] * bt[q * k + j];
                    ga += bt[p * k + j] * bt[q * k + j];
                }
                if (!(fabs(ga) > 1e-17 * sqrt(al * be)) || ga == 0) continue;
                rotated = 1;
                zeta = (be - al) / (2 * ga);
                t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1 + zeta * zeta));
                c = 1 / sqrt(1 + t * t);
                s = c * t;
                for (j = 0; j < k; ++j) {
                    const double x = bt[p * k + j], y = bt[q * k + j];
                    bt[p * k + j] = c * x - s * y;
                    bt[q * k + j] = s * x + c * y;
                }
                for (j = 0; j < r; ++j) {
                    const double x = qt[p * r + j], y = qt[q * r + j];
                    qt[p * r + j] = c * x - s * y;
                    qt[q * r + j] = s * x + c * y;
                }
            }
        if (!rotated) break;
    }
    for (i = 0; i < r; ++i) {
        double s = 0;
        for (j = 0; j < k; ++j) s += bt[i * k + j] * bt[i * k + j];
        sv[i] = sqrt(s);
    }
    for (i = 1; i < r; ++i) /* insertion sort, decreasing */
        for (p = i; p > 0 && sv[p] > sv[p - 1]; --p) {
            double t = sv[p];
            sv[p] = sv[p - 1];
            sv[p - 1] = t;
            for (j = 0; j < k; ++j) {
                t = bt[p * k + j];
                bt[p * k + j] = bt[(p - 1) * k + j];
                bt[(p - 1) * k + j] = t;
            }
            for (j = 0; j < r; ++j) {
                t = qt[p * r + j];
                qt[p * r + j] = qt[(p - 1) * r + j];
                qt[(p - 1) * r + j] = t;
            }
        }
}

/* allocator.backends._scale.equality_rows: g u = b (r x k) as full-row-rank equilibrated
   rows ge (*rr x k), be. Returns 0, or 1 when b is outside the range of g (unreachable). */
static int cbl_eq_rows(const double *g, const double *b, int r, int k, double *ge, double *be,
                       int *rr)
{
    double rows[CBL_M], q[CBL_M * CBL_M], bt[CBL_M * CBL_NMAX], qt[CBL_M * CBL_M], sv[CBL_M];
    double tmp[CBL_M * CBL_NMAX], tb[CBL_M], proj[CBL_M], outside, bmax;
    int i, j, m = 0, rank;
    for (i = 0; i < r; ++i) {
        rows[i] = cbl_maxabs(g + i * k, k);
        if (rows[i] == 0) {
            if (b[i] != 0) return 1;
            continue;
        }
        for (j = 0; j < k; ++j) tmp[m * k + j] = g[i * k + j] / rows[i];
        tb[m] = b[i] / rows[i];
        ++m;
    }
    if (m == 0) {
        *rr = 0;
        return 0;
    }
    if (m <= k) {
        cbl_gram(tmp, m, k, q);
        if (cbl_hadamard(q, m) > CBL_RANK_RATIO) {
            for (i = 0; i < m * k; ++i) ge[i] = tmp[i];
            for (i = 0; i < m; ++i) be[i] = tb[i];
            *rr = m;
            return 0;
        }
    }
    cbl_svd_rows(tmp, m, k, bt, qt, sv);
    rank = 0;
    for (i = 0; i < m; ++i)
        if (sv[i] > CBL_SV_RTOL * sv[0]) ++rank;
    for (i = 0; i < rank; ++i) {
        double s = 0;
        for (j = 0; j < m; ++j) s += qt[i * m + j] * tb[j];
        proj[i] = s;
    }
    outside = 0;
    bmax = cbl_maxabs(tb, m);
    for (j = 0; j < m; ++j) {
        double s = tb[j];
        for (i = 0; i < rank; ++i) s -= qt[i * m + j] * proj[i];
        if (fabs(s) > outside) outside = fabs(s);
    }
    if (outside > CBL_RANGE_RTOL * (bmax > 1e-300 ? bmax : 1e-300)) return 1;
    for (i = 0; i < rank; ++i) {
        for (j = 0; j < k; ++j) ge[i * k + j] = bt[i * k + j];
        be[i] = proj[i];
    }
    *rr = rank;
    return 0;
}

/* allocator.backends._scale.near_singular of the r x k rows g */
static int cbl_near_singular(const double *g, int r, int k)
{
    double tmp[CBL_M * CBL_NMAX], q[CBL_M * CBL_M], rows;
    int i, j;
    if (r == 0) return 0;
    if (r > k) return 1;
    for (i = 0; i < r; ++i) {
        rows = cbl_maxabs(g + i * k, k);
        if (!(rows > 0)) return 1;
        for (j = 0; j < k; ++j) tmp[i * k + j] = g[i * k + j] / rows;
    }
    cbl_gram(tmp, r, k, q);
    return !(cbl_hadamard(q, r) > CBL_POLISH_RATIO);
}

/* the driver's _meets: max|g x − b| <= WRENCH_TOL max(1, max|b|) */
static int cbl_meets(const double *g, const double *b, const double *x, int r, int k)
{
    double e = 0, bm = cbl_maxabs(b, r);
    int i, j;
    for (i = 0; i < r; ++i) {
        double s = 0;
        for (j = 0; j < k; ++j) s += g[i * k + j] * x[j];
        s -= b[i];
        if (fabs(s) > e) e = fabs(s);
    }
    return e <= CBL_WRENCH_TOL * (bm > 1 ? bm : 1);
}

/* Minimum-norm least squares x of g x ≈ rhs (r x k), singular values below
   CBL_RCOND x the largest cut (numpy.linalg.lstsq(..., rcond)) */
static void cbl_lstsq(const double *g, const double *rhs, int r, int k, double *x)
{
    double bt[CBL_M * CBL_NMAX], qt[CBL_M * CBL_M], sv[CBL_M];
    int i, j;
    cbl_svd_rows(g, r, k, bt, qt, sv);
    for (j = 0; j < k; ++j) x[j] = 0;
    for (i = 0; i < r; ++i) {
        double c = 0;
        if (!(sv[i] > CBL_RCOND * sv[0])) continue;
        for (j = 0; j < r; ++j) c += qt[i * r + j] * rhs[j];
        c /= sv[i] * sv[i];
        for (j = 0; j < k; ++j) x[j] += c * bt[i * k + j];
    }
}

/* allocator.backends._polish.refine_ls: the exact stage-1 minimiser on the active face of u
   (sg, sw: M x k rows and demand with the priority weights). Returns 0 (u replaced) or 1. */
static int cbl_refine_ls(const double *sg, const double *sw, const double *lb, const double *ub,
                         double *u, int k)
{
    static const double tols[3] = {1e-7, 1e-5, 1e-3};
    double scale = cbl_maxabs(u, k), uu[CBL_NMAX], gf[CBL_M * CBL_NMAX], rhs[CBL_M];
    double step[CBL_NMAX], grad[CBL_NMAX], res[CBL_M], gtol, slack;
    int at_lo[CBL_NMAX], at_hi[CBL_NMAX], fr[CBL_NMAX], t, i, j, nf, ok;
    if (scale < 1) scale = 1;
    gtol = cbl_maxabs(sg, CBL_M * k) * cbl_maxabs(sw, CBL_M);
    gtol = 1e-9 * (gtol > 1 ? gtol : 1);
    for (t = 0; t < 3; ++t) {
        const double tol = tols[t] * scale;
        nf = 0;
        for (j = 0; j < k; ++j) {
            const int lo_hit = u[j] <= lb[j] + tol;
            const int hi_hit = (u[j] >= ub[j] - tol) && !lo_hit;
            const int pinned = lo_hit && (u[j] >= ub[j] - tol);
            at_lo[j] = lo_hit && !pinned;
            at_hi[j] = hi_hit;
            uu[j] = lo_hit ? lb[j] : (hi_hit ? ub[j] : u[j]);
            if (!(lo_hit || hi_hit)) fr[nf++] = j;
        }
        if (nf) {
            for (i = 0; i < CBL_M; ++i) {
                double s = 0;
                for (j = 0; j < k; ++j) s += sg[i * k + j] * uu[j];
                rhs[i] = sw[i] - s;
                for (j = 0; j < nf; ++j) gf[i * nf + j] = sg[i * k + fr[j]];
            }
            cbl_lstsq(gf, rhs, CBL_M, nf, step);
            for (j = 0; j < nf; ++j) uu[fr[j]] += step[j];
        }
        slack = cbl_maxabs(uu, k);
        slack = 1e-9 * (slack > 1 ? slack : 1);
        ok = 1;
        for (j = 0; j < k; ++j)
            if (uu[j] < lb[j] - slack || uu[j] > ub[j] + slack) ok = 0;
        if (!ok) continue;
        for (i = 0; i < CBL_M; ++i) {
            double s = -sw[i];
            for (j = 0; j < k; ++j) s += sg[i * k + j] * uu[j];
            res[i] = s;
        }
        for (j = 0; j < k; ++j) {
            double s = 0;
            for (i = 0; i < CBL_M; ++i) s += sg[i * k + j] * res[i];
            grad[j] = s;
        }
        for (j = 0; j < k; ++j)
            if ((at_lo[j] && grad[j] < -gtol) || (at_hi[j] && grad[j] > gtol)) ok = 0;
        for (j = 0; j < nf; ++j)
            if (fabs(grad[fr[j]]) > gtol) ok = 0;
        if (!ok) continue;
        for (j = 0; j < k; ++j) u[j] = cbl_clip(uu[j], lb[j], ub[j]);
        return 0;
    }
    return 1;
}

/* Bounded-variable least squares from scratch (the role of scipy's BVLS in the Python
   driver, allocator.backends._driver.bvls_stage1): an active-set method of the Lawson-Hanson
   kind, min ½‖sg u − sw‖² over lb <= u <= ub, with minimum-norm steps on the free set
   (its columns may be dependent: M rows). Coils pinned by a zero-width box stay there.
   At most CBL_BVLS_ITER outer and inner steps each; the caller polishes and certifies the
   point (cbl_refine_ls), so an unconverged point is refused there, never returned. */
#define CBL_BVLS_ITER (8 * CBL_NMAX + 8)
static void cbl_bvls(const double *sg, const double *sw, const double *lb, const double *ub,
                     double *u, int k)
{
    double res[CBL_M], gf[CBL_M * CBL_NMAX], rhs[CBL_M], z[CBL_NMAX], gtol;
    int fr[CBL_NMAX], isfree[CBL_NMAX], outer, inner, i, j, nf, best;
    gtol = cbl_maxabs(sg, CBL_M * k) * cbl_maxabs(sw, CBL_M);
    gtol = 1e-12 * (gtol > 1 ? gtol : 1);
    for (j = 0; j < k; ++j) { /* from the box's point nearest 0; the coils inside it free */
        u[j] = cbl_clip(0.0, lb[j], ub[j]);
        isfree[j] = lb[j] < u[j] && u[j] < ub[j];
    }
    for (outer = 0; outer < CBL_BVLS_ITER; ++outer) {
        double top = gtol;
        for (i = 0; i < CBL_M; ++i) {
            double s = -sw[i];
            for (j = 0; j < k; ++j) s += sg[i * k + j] * u[j];
            res[i] = s;
        }
        best = -1;
        for (j = 0; j < k; ++j) {
            double s = 0;
            for (i = 0; i < CBL_M; ++i) s -= sg[i * k + j] * res[i];
            /* s: the descent direction −∇ */
            if (isfree[j] || lb[j] >= ub[j]) continue;
            if ((u[j] <= lb[j] && s > top) || (u[j] >= ub[j] && -s > top)) {
                top = fabs(s);
                best = j;
            }
        }
        /* KKT: no bound whose release lowers the error (after a first solve on the
           coils that start free) */
        if (best < 0 && outer > 0) return;
        if (best >= 0) isfree[best] = 1;
        nf = 0;
        for (j = 0; j < k; ++j) nf += isfree[j];
        if (nf == 0) return;
        for (inner = 0; inner < CBL_BVLS_ITER; ++inner) {
            double alpha = 1;
            int hit = 0;
            nf = 0;
            for (j = 0; j < k; ++j)
                if (isfree[j]) fr[nf++] = j;
            for (i = 0; i < CBL_M; ++i) {
                double s = sw[i];
                for (j = 0; j < k; ++j)
                    if (!isfree[j]) s -= sg[i * k + j] * u[j];
                rhs[i] = s;
                for (j = 0; j < nf; ++j) gf[i * nf + j] = sg[i * k + fr[j]];
            }
            cbl_lstsq(gf, rhs, CBL_M, nf, z);
            for (j = 0; j < nf; ++j) {
                const int c = fr[j];
                double a = 1;
                if (z[j] < lb[c]) a = (lb[c] - u[c]) / (z[j] - u[c]);
                else if (z[j] > ub[c]) a = (ub[c] - u[c]) / (z[j] - u[c]);
                if (a < alpha) alpha = a;
                if (a < 1) hit = 1;
            }
            if (alpha < 0) alpha = 0;
            for (j = 0; j < nf; ++j) {
                const int c = fr[j];
                u[c] = hit ? cbl_clip(u[c] + alpha * (z[j] - u[c]), lb[c], ub[c]) : z[j];
            }
            if (!hit) break;
            for (j = 0; j < nf; ++j) { /* the coils that reached a bound leave the free set */
                const int c = fr[j];
                const double tol = 1e-14 * (1 + fabs(u[c]));
                if (u[c] <= lb[c] + tol) {
                    u[c] = lb[c];
                    isfree[c] = 0;
                } else if (u[c] >= ub[c] - tol) {
                    u[c] = ub[c];
                    isfree[c] = 0;
                }
            }
        }
    }
}

/* ---- the priority driver on scaled data (allocator.backends._driver.drive) ----
   g, w: M x k rows and demand (scaled), lb, ub: bounds. Writes u; returns CB_OK (demand
   met), CB_WRENCH_LIMITED, CB_SOLVER_FAILED or CB_UNREPRODUCED. */
static int cbl_drive(cbl_workspace *ws, const double *g, const double *w, const double *lb,
                     const double *ub, int k, double *u, long *iters)
{
    double ge[CBL_M * CBL_NMAX], be[CBL_M], sg[CBL_M * CBL_NMAX], sw[CBL_M];
    double z[CBL_M], grad[CBL_NMAX], res[CBL_M];
    double gf[CBL_M * CBL_NMAX], rf[CBL_M], lbf[CBL_NMAX], ubf[CBL_NMAX], tau, atol;
    int rr, i, j, flag, fixed[CBL_NMAX], fr[CBL_NMAX], nf, unreach;
    cbl_slot *s;
    /* form E: the equality QP on equilibrated rows */
    unreach = cbl_eq_rows(g, w, CBL_M, k, ge, be, &rr);
    if (!unreach) {
        if (rr == 0) {
            for (j = 0; j < k; ++j) u[j] = cbl_clip(0.0, lb[j], ub[j]);
            flag = 1;
        } else {
            s = &ws->e[rr - 1][k - 1];
            flag = cbl_slot_solve(s, ge, be, lb, ub, iters);
            for (j = 0; j < k; ++j) u[j] = s->x[j];
        }
        if (flag == 1 && cbl_meets(g, w, u, CBL_M, k)) {
            /* the Python driver polishes near-singular rows (refine_eq), whose rescue
               (two stages, then a certificate) the C does not carry */
            if (cbl_near_singular(g, CBL_M, k)) return CB_UNREPRODUCED;
            return CB_OK;
        }
        /* DAQP stopped on a limit (cycling, iterations): the driver's active-set polish of
           that point is not carried */
        if (flag != 1 && flag != -1 && flag != -99) return CB_UNREPRODUCED;
    }
    /* stage 1: min ‖S(G u − w)‖² in the box, lifted: min ½‖r‖² s.t. S G u − r = S w
       (the −I block of the rows was written at set-up) */
    for (i = 0; i < CBL_M; ++i) {
        sw[i] = cbl_s[i] * w[i];
        for (j = 0; j < k; ++j) sg[i * k + j] = g[i * k + j] * cbl_s[i];
    }
    s = &ws->l[k - 1];
    flag = cbl_slot_solve(s, sg, sw, lb, ub, iters);
    if (flag != 1) return CB_SOLVER_FAILED;
    for (j = 0; j < k; ++j) u[j] = cbl_clip(s->x[j], lb[j], ub[j]);
    /* only its wrench matters: exact on its active face; where DAQP's point is on no
       optimal face, an exact least squares from scratch, polished the same way */
    if (cbl_refine_ls(sg, sw, lb, ub, u, k)) {
        cbl_bvls(sg, sw, lb, ub, u, k);
        if (cbl_refine_ls(sg, sw, lb, ub, u, k)) return CB_UNREPRODUCED;
    }
    /* stage 2 on the stage-1 face: the coils with a nonzero gradient held at their bound */
    for (i = 0; i < CBL_M; ++i) {
        double a = 0, b = -sw[i];
        for (j = 0; j < k; ++j) {
            a += g[i * k + j] * u[j];
            b += sg[i * k + j] * u[j];
        }
        z[i] = a;
        res[i] = b;
    }
    tau = 0;
    for (j = 0; j < k; ++j) {
        double a = 0, b = 0;
        for (i = 0; i < CBL_M; ++i) {
            a += sg[i * k + j] * res[i];
            b += fabs(sg[i * k + j]) * fabs(res[i]);
        }
        grad[j] = a;
        if (b > tau) tau = b;
    }
    tau *= 1e-9;
    atol = cbl_maxabs(u, k);
    atol = 1e-9 * (atol > 1 ? atol : 1);
    nf = 0;
    for (j = 0; j < k; ++j) {
        const int at_lo = grad[j] > tau && u[j] <= lb[j] + atol;
        const int at_hi = grad[j] < -tau && u[j] >= ub[j] - atol && !at_lo;
        fixed[j] = at_lo || at_hi;
        if (at_lo) u[j] = lb[j];
        else if (at_hi) u[j] = ub[j];
        else fr[nf++] = j;
    }
    if (nf) {
        for (i = 0; i < CBL_M; ++i) {
            double a = z[i];
            for (j = 0; j < k; ++j)
                if (fixed[j]) a -= g[i * k + j] * u[j];
            rf[i] = a;
            for (j = 0; j < nf; ++j) gf[i * nf + j] = g[i * k + fr[j]];
        }
        for (j = 0; j < nf; ++j) {
            lbf[j] = lb[fr[j]];
            ubf[j] = ub[fr[j]];
        }
        if (cbl_eq_rows(gf, rf, CBL_M, nf, ge, be, &rr)) return CB_UNREPRODUCED;
        if (rr == 0) {
            for (j = 0; j < nf; ++j) u[fr[j]] = cbl_clip(0.0, lbf[j], ubf[j]);
        } else {
            s = &ws->e[rr - 1][nf - 1];
            flag = cbl_slot_solve(s, ge, be, lbf, ubf, iters);
            /* not solved on the face: the driver's polishes and full stage 2 are not carried */
            if (flag != 1 || !cbl_meets(gf, rf, s->x, CBL_M, nf)) return CB_UNREPRODUCED;
            for (j = 0; j < nf; ++j) u[fr[j]] = s->x[j];
        }
    }
    return cbl_meets(g, w, u, CBL_M, k) ? CB_OK : CB_WRENCH_LIMITED;
}

/* ---- one sample ---- */
static int cbl_finite(const double *v, int n)
{
    int j;
    for (j = 0; j < n; ++j)
        if (!(fabs(v[j]) <= DBL_MAX)) return 0;
    return 1;
}

/* allocator.backends.daqp_._solve_slot: the unscaled equality QP in the scaled variables
   u = i/√d; 1 (i written) when it is accepted, else 0 */
static int cbl_fast(cbl_workspace *ws, const double *gam, const double *w, const double *d,
                    const double *lo, const double *hi, int k, double *i_out, long *iters)
{
    double sq[CBL_NMAX], bl[CBL_NMAX], bu[CBL_NMAX], g[CBL_M * CBL_NMAX], rr = 0, ww = 0, xx = 0;
    cbl_slot *s = &ws->e[CBL_M - 1][k - 1];
    long it = 0; /* counted only when accepted, as the engine reports its iterations */
    int i, j, flag, inside = 1;
    if (k < CBL_M) return 0; /* no such workspace in the backend (M rows need M coils) */
    for (j = 0; j < k; ++j) {
        sq[j] = sqrt(d[j]);
        bl[j] = lo[j] / sq[j];
        bu[j] = hi[j] / sq[j];
    }
    for (i = 0; i < CBL_M; ++i)
        for (j = 0; j < k; ++j) g[i * k + j] = gam[i * k + j] * sq[j];
    flag = cbl_slot_solve(s, g, w, bl, bu, &it);
    if (flag != 1) return 0;
    for (i = 0; i < CBL_M; ++i) {
        double r = -w[i];
        for (j = 0; j < k; ++j) r += g[i * k + j] * s->x[j];
        rr += r * r;
        ww += w[i] * w[i];
    }
    if (!(rr <= CBL_RTOL * CBL_RTOL * ww / CBL_M)) return 0;
    for (j = 0; j < k; ++j) {
        xx += s->x[j] * s->x[j];
        if (!(bl[j] <= s->x[j] && s->x[j] <= bu[j])) inside = 0;
    }
    if (!inside) {
        const double t = 1e-9 * sqrt(xx);
        for (j = 0; j < k; ++j)
            if (!(bl[j] <= s->x[j] + t && s->x[j] - t <= bu[j])) return 0;
    }
    for (j = 0; j < k; ++j) i_out[j] = s->x[j] * sq[j];
    *iters += it;
    return 1;
}

/* allocator.backends._judge.judge's status of the currents i (k coils) */
static int cbl_judge(const double *gam, const double *w, const double *d, const double *lo,
                     const double *hi, const double *i, int k, int driver)
{
    double viol = -HUGE_VAL, dead = 0, err = 0, wmax, prod = 0;
    int r, j;
    if (!cbl_finite(i, k)) return CB_SOLVER_FAILED;
    for (j = 0; j < k; ++j) {
        if (lo[j] - i[j] > viol) viol = lo[j] - i[j];
        if (i[j] - hi[j] > viol) viol = i[j] - hi[j];
        if (d[j] == 0 && fabs(i[j]) > dead) dead = fabs(i[j]);
    }
    if (viol > 0 || dead > 0) {
        double sc = -1;
        for (j = 0; j < k; ++j) {
            if (fabs(lo[j]) <= DBL_MAX && fabs(lo[j]) > sc) sc = fabs(lo[j]);
            if (fabs(hi[j]) <= DBL_MAX && fabs(hi[j]) > sc) sc = fabs(hi[j]);
        }
        if (sc < 0) sc = cbl_maxabs(i, k);
        if (viol > CBL_BOUND_RTOL * sc || dead > CBL_BOUND_RTOL * sc) return CB_SOLVER_FAILED;
    }
    wmax = cbl_maxabs(w, CBL_M);
    for (r = 0; r < CBL_M; ++r) {
        double s = 0, p = 0;
        for (j = 0; j < k; ++j) {
            s += gam[r * k + j] * i[j];
            p += fabs(gam[r * k + j]) * fabs(i[j]);
        }
        s -= w[r];
        if (fabs(s) > err) err = fabs(s);
        if (p > prod) prod = p;
    }
    if (err <= CBL_RTOL * wmax) return CB_OK;
    if (wmax < 1e-5 * prod) wmax = 1e-5 * prod;
    if (wmax > 0 && err <= CBL_RTOL * wmax) return CB_OK;
    /* not met: a wrench_limited answer of the driver stands (its stage-1 face is the
       polish's KKT point); a demand the driver said was met is not certified here */
    return driver == CB_WRENCH_LIMITED ? CB_WRENCH_LIMITED : CB_UNREPRODUCED;
}

/* QpBackend.solve_core without the fast path: pinned coils, scaling, driver, judge */
static int cbl_generic(cbl_workspace *ws, const double *gam, const double *w, const double *d,
                       const double *lo, const double *hi, int k, double *i_out, long *iters)
{
    double wf[CBL_M], fixed[CBL_NMAX], g[CBL_M * CBL_NMAX], lb[CBL_NMAX], ub[CBL_NMAX];
    double sq[CBL_NMAX], w1[CBL_M], u[CBL_NMAX], c, sigma, forced, slack;
    int on[CBL_NMAX], na = 0, i, j, any_pinned = 0, rc, relax_any = 0;
    for (i = 0; i < CBL_M; ++i) wf[i] = w[i];
    for (j = 0; j < k; ++j) {
        const int pinned = lo[j] == hi[j] && d[j] > 0;
        fixed[j] = pinned ? lo[j] : 0.0;
        any_pinned |= pinned;
        if (d[j] > 0 && !pinned) on[na++] = j;
    }
    if (any_pinned)
        for (i = 0; i < CBL_M; ++i) {
            double s = 0;
            for (j = 0; j < k; ++j) s += gam[i * k + j] * fixed[j];
            wf[i] = w[i] - s;
        }
    for (j = 0; j < k; ++j) i_out[j] = 0;
    rc = CB_OK;
    if (na > 0) {
        for (j = 0; j < na; ++j) {
            sq[j] = sqrt(d[on[j]]);
            lb[j] = lo[on[j]] / sq[j];
            ub[j] = hi[on[j]] / sq[j];
        }
        for (i = 0; i < CBL_M; ++i)
            for (j = 0; j < na; ++j) g[i * na + j] = gam[i * k + on[j]] * sq[j];
        c = cbl_maxabs(g, CBL_M * na);
        if (!(c > 0)) {
            c = 0;
            sigma = 0;
        } else {
            forced = 0;
            for (j = 0; j < na; ++j) {
                if (lb[j] > forced) forced = lb[j];
                if (-ub[j] > forced) forced = -ub[j];
            }
            sigma = cbl_maxabs(wf, CBL_M) / c;
            if (forced > sigma) sigma = forced;
            if (!(sigma <= DBL_MAX)) return CB_DOMAIN; /* beyond any representable current */
        }
        if (c == 0 || sigma == 0) {
            for (j = 0; j < na; ++j) u[j] = cbl_clip(0.0, lb[j], ub[j]);
        } else {
            for (i = 0; i < CBL_M * na; ++i) g[i] /= c;
            for (i = 0; i < CBL_M; ++i) w1[i] = wf[i] / (c * sigma);
            for (j = 0; j < na; ++j) {
                lb[j] /= sigma;
                ub[j] /= sigma;
            }
            for (j = 0; j < na; ++j) { /* allocator.backends._scale.relax */
                if (lb[j] < -CBL_RELAX_BOUND) {
                    relax_any |= lb[j] > -HUGE_VAL;
                    lb[j] = -HUGE_VAL;
                }
                if (ub[j] > CBL_RELAX_BOUND) {
                    relax_any |= ub[j] < HUGE_VAL;
                    ub[j] = HUGE_VAL;
                }
            }
            rc = cbl_drive(ws, g, w1, lb, ub, na, u, iters);
            if (rc != CB_OK && rc != CB_WRENCH_LIMITED) return rc;
            if (relax_any) { /* a relaxed bound broken: the Python driver solves again */
                slack = cbl_maxabs(u, na);
                slack = 1e-9 * (slack > 1 ? slack : 1);
                for (j = 0; j < na; ++j) {
                    const double l0 = lo[on[j]] / sq[j] / sigma, u0 = hi[on[j]] / sq[j] / sigma;
                    if (u[j] < l0 - slack || u[j] > u0 + slack) return CB_UNREPRODUCED;
                }
            }
            for (j = 0; j < na; ++j) u[j] *= sigma;
        }
        for (j = 0; j < na; ++j) i_out[on[j]] = u[j] * sq[j];
    }
    for (j = 0; j < k; ++j) i_out[j] += fixed[j];
    return cbl_judge(gam, w, d, lo, hi, i_out, k, rc);
}

int cbl_init(cbl_workspace *ws)
{
    int r, k, rc;
    memset(ws, 0, sizeof *ws);
    for (k = 1; k <= CBL_NMAX; ++k) {
        for (r = 1; r <= CBL_M && r <= k; ++r) {
            rc = cbl_slot_setup(&ws->e[r - 1][k - 1], r, k, 0);
            if (rc < 0) {
                cbl_free(ws);
                return CB_SOLVER_FAILED;
            }
        }
        rc = cbl_slot_setup(&ws->l[k - 1], CBL_M, k, 1);
        if (rc < 0) {
            cbl_free(ws);
            return CB_SOLVER_FAILED;
        }
    }
    ws->ready = 1;
    return CB_OK;
}

static void cbl_slot_free(cbl_slot *s)
{
    if (!s->ready && s->work.settings == NULL) return;
    free_daqp_workspace(&s->work); /* frees the settings too */
    free_daqp_ldp(&s->work);
    s->ready = 0;
}

void cbl_free(cbl_workspace *ws)
{
    int r, k;
    for (k = 0; k < CBL_NMAX; ++k) {
        for (r = 0; r < CBL_M; ++r) cbl_slot_free(&ws->e[r][k]);
        cbl_slot_free(&ws->l[k]);
    }
    ws->ready = 0;
}

int cbl_step(cbl_workspace *ws, const double pose[CBL_P], const double w[CBL_M],
             const double nu[CBL_M], const double prev[CBL_N], double cur[CBL_N],
             double err[CBL_M], long *iterations)
{
    double d[CBL_A], dfull[CBL_N], lof[CBL_N], hif[CBL_N], gall[CBL_M * CBL_N];
    double gam[CBL_M * CBL_NMAX], dk[CBL_NMAX], lo[CBL_NMAX], hi[CBL_NMAX], ik[CBL_NMAX];
    double gk[CBL_M * CBL_NMAX], dd[CBL_NMAX], lk[CBL_NMAX], hk[CBL_NMAX];
    int act[CBL_A], coils[CBL_NMAX], stuck[CBL_N], allc[CBL_N], k, j, r, rc, moving = 0;
    int slew = CBL_SLEW && prev != NULL, nstuck = 0, q, kp;
    long it = 0;
    if (ws == NULL || !ws->ready) return CB_NOT_READY;
    if (!cbl_finite(pose, CBL_P) || !cbl_finite(w, CBL_M)) return CB_DOMAIN;
    if (nu != NULL && !cbl_finite(nu, CBL_M)) return CB_DOMAIN;
    if (prev != NULL && !cbl_finite(prev, CBL_N)) return CB_DOMAIN;
    rc = cb_model_domain(pose);
    if (rc != CB_OK) return rc;
    rc = cbl_sch_active(pose, act, d);
    if (rc != CB_OK) return rc;
    if (nu != NULL)
        for (r = 0; r < CBL_M; ++r) moving |= nu[r] != 0;
    k = CBL_A;
    for (j = 0; j < CBL_A; ++j) coils[j] = act[j];
    for (j = 0; j < CBL_N; ++j) dfull[j] = 0;
    for (j = 0; j < CBL_A; ++j) dfull[act[j]] = d[j];
    if (slew) {
        double emf, base, slo, shi, nlo, nhi;
        if (moving) {
            for (j = 0; j < CBL_N; ++j) allc[j] = j;
            rc = cb_model_gamma(pose, CBL_N, allc, gall);
            if (rc != CB_OK) return rc;
        }
        for (j = 0; j < CBL_N; ++j) {
            const double cap = dfull[j] == 0 ? 0.0 : dfull[j] * cbl_peak[j];
            emf = 0;
            if (moving)
                for (r = 0; r < CBL_M; ++r) emf += nu[r] * gall[r * CBL_N + j];
            base = cbl_ra[j] * prev[j] - cbl_rg[j] * emf;
            slo = base - cbl_gv[j];
            shi = base + cbl_gv[j];
            /* allocator.limits.check_window: the window's width lost to round-off */
            if (!(fabs(shi - slo - cbl_gv2[j]) <= cbl_gvtol[j])) return CB_DOMAIN;
            nlo = -cap > slo ? -cap : slo;
            nlo = nlo < shi ? nlo : shi;
            nhi = cap < shi ? cap : shi;
            nhi = nhi > slo ? nhi : slo;
            lof[j] = nlo;
            hif[j] = nhi;
            stuck[j] = dfull[j] == 0 && (nlo > 0 || nhi < 0);
            if (stuck[j]) {
                dfull[j] = CBL_WEIGHT_FLOOR;
                ++nstuck;
            }
        }
        if (nstuck) { /* numpy.union1d: the active and forced coils, sorted */
            k = 0;
            for (j = 0; j < CBL_N; ++j) {
                int in = stuck[j];
                for (q = 0; q < CBL_A && !in; ++q) in = act[q] == j;
                if (in) coils[k++] = j;
            }
        }
        for (j = 0; j < k; ++j) {
            dk[j] = dfull[coils[j]];
            lo[j] = lof[coils[j]];
            hi[j] = hif[coils[j]];
        }
    } else {
        for (j = 0; j < k; ++j) {
            const double cap = d[j] == 0 ? 0.0 : d[j] * cbl_peak[coils[j]];
            dk[j] = d[j];
            lo[j] = -cap;
            hi[j] = cap;
        }
    }
    if (slew && moving) {
        for (r = 0; r < CBL_M; ++r)
            for (j = 0; j < k; ++j) gam[r * k + j] = gall[r * CBL_N + coils[j]];
    } else {
        rc = cb_model_gamma(pose, k, coils, gam);
        if (rc != CB_OK) return rc;
    }
    /* the fast path on the coils with d > 0 (the others carry 0) */
    kp = 0;
    for (j = 0; j < k; ++j)
        if (dk[j] > 0) {
            for (r = 0; r < CBL_M; ++r) gk[r * CBL_NMAX + kp] = gam[r * k + j];
            dd[kp] = dk[j];
            lk[kp] = lo[j];
            hk[kp] = hi[j];
            ++kp;
        }
    for (r = 0; r < CBL_M; ++r) /* to stride kp */
        for (j = 0; j < kp; ++j) gk[r * kp + j] = gk[r * CBL_NMAX + j];
    {
        int ok = 1;
        for (j = 0; j < k; ++j) /* a coil of weight 0 must admit 0 */
            if (dk[j] == 0 && !(lo[j] <= 0 && 0 <= hi[j])) ok = 0;
        if (ok && kp > 0 && cbl_fast(ws, gk, w, dd, lk, hk, kp, ik, &it)) {
            double tmp[CBL_NMAX];
            q = 0; /* back to the k coils (weight 0: current 0) */
            for (j = 0; j < k; ++j) tmp[j] = dk[j] > 0 ? ik[q++] : 0.0;
            for (j = 0; j < k; ++j) ik[j] = tmp[j];
            rc = CB_OK;
        } else {
            rc = cbl_generic(ws, gam, w, dk, lo, hi, k, ik, &it);
        }
    }
    if (iterations != NULL) *iterations = it;
    if (rc != CB_OK && rc != CB_WRENCH_LIMITED) return rc;
    for (j = 0; j < CBL_N; ++j) cur[j] = 0;
    for (j = 0; j < k; ++j) cur[coils[j]] = ik[j];
    for (r = 0; r < CBL_M; ++r) {
        double s = -w[r];
        for (j = 0; j < k; ++j) s += gam[r * k + j] * ik[j];
        err[r] = s;
    }
    return rc;
}

long cbl_run(cbl_workspace *ws, long count, const double *poses, const double *w,
             const double *nu, const double *prev0, double *cur, double *err, int *status,
             long *iterations)
{
    long s, failed = 0;
    const double *prev = prev0;
    for (s = 0; s < count; ++s) {
        status[s] = cbl_step(ws, poses + CBL_P * s, w + CBL_M * s,
                             nu == NULL ? NULL : nu + CBL_M * s, prev, cur + CBL_N * s,
                             err + CBL_M * s, iterations + s);
        if (status[s] == CB_OK || status[s] == CB_WRENCH_LIMITED)
            prev = cur + CBL_N * s;
        else
            ++failed;
    }
    return failed;
}

int cbl_commands(const double cur[CBL_N], double cmd[CBL_N])
{
    int k;
    if (!cbl_finite(cur, CBL_N)) return CB_DOMAIN;
    for (k = 0; k < CBL_N; ++k) cmd[k] = CBL_COMMAND(k);
    return CB_OK;
}
