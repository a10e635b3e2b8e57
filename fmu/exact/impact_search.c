/* The closed form's impact search, compiled: the crossings of q_inf_j with the lattice lines
 * k L_j, from given Taylor series, sorted, with the state of every axis at each crossing and
 * the corner pairs.
 *
 * Built and called by billiard_unfolding.exact_compiled (ctypes) for
 * billiard_unfolding.exact, whose module docstring states the rules; the numpy path there
 * (exact._crossings, exact._corner_partners, _Series.states) is the same search step by step
 * and the reference of the tests.  No equation of the model is written here: Python computes
 * every number of the model (the errors at the anchors, the Taylor matrices, the reference,
 * the lengths, the tolerances) and passes them as arrays; this file only evaluates the given
 * series (Horner), bounds them, finds sign changes, runs a safeguarded Newton and sorts.
 *
 * Layout of the arrays (C order, doubles):
 *   Z (axes, n + 1, 4)   the errors e = (q - y, dq - v, qh - y, vh - v) at the anchors tau_m
 *                        (tau_m = t0 + m H for m < n, tau_n = t1);
 *   K (axes, 2, 4, nt)   the Taylor matrices' rows of q and dq: coefficient k of component c
 *                        (0: q - y, 1: dq - v) of e(tau_m + d) in powers of d is
 *                        sum_i K[a, c, i, k] Z[a, m, i];
 *   V (nt, nsub + 1)     the powers s^k of the sub-grid s_j on which dq is sampled (row 1: s_j);
 *   P                    the scalars (P_* below), then per axis P_AXIS values (AX_*);
 *   I                    the sizes (I_* below), 64-bit integers;
 *   S (starts, 4)        impacts given by the caller (the edge starts): t, axis, k, dir;
 *   out (cap, 5 + 4 axes) per impact, sorted by t (then axis, k, dir): t, axis, k, dir,
 *                        q_inf (axes), dq_inf (axes), partner (its row or -1), the lattice cell
 *                        floor(q_inf / L) of every axis before and after it (axes each).
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

enum { P_T0, P_T1, P_H, P_HLAST, P_TKEEP, P_GROWTH, P_STEP_TOL, P_ROOT_TOL, P_CORNER_DT, P_CORNER_DIST,
       P_REACH, P_NSCALAR };
enum { AX_Y0, AX_V, AX_L, AX_SNAP, AX_HAS_EXCL, AX_EXCL, P_AXIS };
enum { I_AXES, I_N, I_NT, I_NSUB, I_ITER, I_NSTART, I_CAP, I_LOCATE, I_NSIZES };
enum { CF_OK = 0, CF_FULL = 1, CF_REACH = 2, CF_SIZES = 3 };

#define CF_MAXNT 64
#define CF_MAXSUB 1024

int cf_abi(void) { return 3; }

/* p(s) = sum_k c[k] s^k */
static double horner(const double *c, int nt, double s) {
    double acc = c[nt - 1];
    for (int k = nt - 2; k >= 0; --k) acc = acc * s + c[k];
    return acc;
}

/* p(s) and p'(s) */
static double horner_d(const double *c, int nt, double s, double *dp) {
    double acc = c[nt - 1], d = 0.0;
    for (int k = nt - 2; k >= 0; --k) {
        d = d * s + acc;
        acc = acc * s + c[k];
    }
    *dp = d;
    return acc;
}

/* the root of sgn (p(s) - target) in [lo, hi] (increasing there), safeguarded Newton from s:
 * a step that leaves the bracket is a bisection (exact._solve, one row) */
static double solve(const double *c, int nt, double target, double lo, double hi, double sgn, double s,
                    double tol_f, int iters, double step_tol) {
    for (int it = 0; it < iters; ++it) {
        double fp, f = horner_d(c, nt, s, &fp);
        f = sgn * (f - target);
        fp = sgn * fp;
        if (f > 0) hi = s;
        else lo = s;
        double s_new = s - f / (fp > 0 ? fp : 1.0);
        if (fp <= 0 || s_new < lo || s_new > hi) s_new = 0.5 * (lo + hi);
        int done = fabs(s_new - s) <= step_tol || fabs(f) <= tol_f;
        s = s_new;
        if (done) break;
    }
    return s;
}

/* a value of q on the lattice of one axis: q (within tol of a line k L: k L), and
 * floor(q / L), ceil(q / L), which count the lines between two values */
typedef struct {
    double q, fl, ce;
} End;

/* floor, ceil and the nearest integer of |x| < 2^51 (the libm calls are not inlined without SSE4.1) */
#define SMALL 2251799813685248.0
static inline double floor_s(double x) {
    double t = (double)(long long)x;
    return t > x ? t - 1.0 : t;
}
static inline double ceil_s(double x) {
    double t = (double)(long long)x;
    return t < x ? t + 1.0 : t;
}
static inline double round_s(double x) { /* ties away from zero; only a tie's side differs from rint */
    return (double)(long long)(x >= 0 ? x + 0.5 : x - 0.5);
}

/* End of q_raw; 0 if |q / L| is not below lim (too far out to count lines) */
static inline int lattice(double q_raw, double L, double tol, double lim, double *q, double *fl, double *ce) {
    double x = q_raw / L, k = fabs(x) < SMALL ? round_s(x) : nearbyint(x);
    *q = fabs(q_raw - k * L) <= tol ? k * L : q_raw;
    if (*q != q_raw) x = *q / L;
    if (!(fabs(x) < lim)) return 0;
    const int small = fabs(x) < SMALL;
    *fl = small ? floor_s(x) : floor(x);
    *ce = small ? ceil_s(x) : ceil(x);
    return 1;
}

typedef struct {
    const double *P, *Z, *K, *V;
    long axes, n;
    int nt, nsub;
    double hp[CF_MAXNT], hp_last[CF_MAXNT]; /* H^k, and (h_last / H)^k H^k for the last interval */
} Series;

static double tau(const Series *S, long m) {
    return m == S->n ? S->P[P_T1] : S->P[P_T0] + (double)m * S->P[P_H];
}

/* q(s) - Y_m and dq(s), s = (t - tau_m) / h_m in [0, 1] (exact._Series.series, one row):
 * the coefficients in d = t - tau_m of the errors of q and dq, times h_m^k, plus the reference's */
static void series(const Series *S, long a, long m, double *qa, double *dq) {
    const int nt = S->nt;
    const double *ax = S->P + P_NSCALAR + P_AXIS * a;
    const double h = m == S->n - 1 ? S->P[P_HLAST] : S->P[P_H];
    const double *pw = m == S->n - 1 ? S->hp_last : S->hp;
    const double *z = S->Z + (a * (S->n + 1) + m) * 4;
    const double *K0 = S->K + a * 8 * nt, *K1 = K0 + 4 * nt;
    const double z0 = z[0], z1 = z[1], z2 = z[2], z3 = z[3];
    for (int k = 0; k < nt; ++k) {
        qa[k] = (z0 * K0[k] + z1 * K0[nt + k] + z2 * K0[2 * nt + k] + z3 * K0[3 * nt + k]) * pw[k];
        dq[k] = (z0 * K1[k] + z1 * K1[nt + k] + z2 * K1[2 * nt + k] + z3 * K1[3 * nt + k]) * pw[k];
    }
    qa[1] += ax[AX_V] * h;
    dq[0] += ax[AX_V];
}

static int by_time(const void *x, const void *y) {
    const double *a = (const double *)x, *b = (const double *)y;
    for (int i = 0; i < 4; ++i)
        if (a[i] != b[i]) return a[i] < b[i] ? -1 : 1;
    return 0;
}

typedef struct {
    double *out;
    long width, cap, kept;
    double t_keep;
} Records;

/* an impact at t on the line k L of axis a crossed in direction dir; with own, q and dq of
 * axis a there (else computed with the other axes' after the sort) */
static void record(Records *R, double t, long a, double k, double dir, int own, double q, double dq) {
    if (!(t < R->t_keep)) return;
    if (R->out && R->kept < R->cap) {
        double *row = R->out + R->kept * R->width;
        const long axes = (R->width - 5) / 4;
        row[0] = t, row[1] = (double)a, row[2] = k, row[3] = dir;
        row[4 + a] = q, row[4 + axes + a] = dq;
        row[4 + 2 * axes] = own;
    }
    ++R->kept;
}

/* the roots of dq in (0, 1) on interval m (dq not proven monotone): sign changes on the
 * sub-grid refined by Newton, zeros at the sub-points themselves; appended to brk as breaks
 * of q (in increasing s); returns how many (exact._dq_roots_grid, one row) */
static int dq_roots(const Series *S, const double *qa, const double *dq, double Ym, double L, double tol,
                    double *brk_s, End *brk, int iters, const End **bad) {
    const int nt = S->nt, nsub = S->nsub;
    const double *P = S->P, *V = S->V, *sub = S->V + (nsub + 1);
    double D[CF_MAXSUB + 1], scale = 0.0;
    for (int j = 0; j <= nsub; ++j) D[j] = dq[0];
    for (int k = 1; k < nt; ++k) {
        const double c = dq[k], *vk = V + k * (nsub + 1);
        for (int j = 0; j <= nsub; ++j) D[j] += c * vk[j];
    }
    for (int k = 0; k < nt; ++k) scale += fabs(dq[k]);
    int nb = 0;
    for (int j = 0; j < nsub; ++j) {
        double sl = (D[j] > 0) - (D[j] < 0), sr = (D[j + 1] > 0) - (D[j + 1] < 0);
        double r[2] = {-1.0, -1.0};
        if (j > 0 && sl == 0) r[0] = sub[j];
        if (sl == 0) { /* a zero of dq at the sub-point (a ball at rest): the sign of ddq there follows */
            double slope = 0.0;
            for (int k = 1; k < nt; ++k) slope += k * dq[k] * V[(k - 1) * (nsub + 1) + j];
            sl = (slope > 0) - (slope < 0);
        }
        if (sl * sr < 0)
            r[1] = solve(dq, nt, 0.0, sub[j], sub[j + 1], sr, 0.5 * (sub[j] + sub[j + 1]), P[P_ROOT_TOL] * scale,
                         iters, P[P_STEP_TOL]);
        for (int i = 0; i < 2; ++i) {
            if (!(r[i] > 0.0 && r[i] < 1.0)) continue;
            brk_s[nb] = r[i];
            End *e = &brk[nb];
            if (!lattice(Ym + horner(qa, nt, r[i]), L, tol, P[P_REACH], &e->q, &e->fl, &e->ce) && !*bad) *bad = e;
            ++nb;
        }
    }
    return nb;
}

/* one axis: its constants and what the search of its intervals shares */
typedef struct {
    const Series *S;
    Records *R;
    const double *ax;
    long a;
    int locate, iters;
    double qa[CF_MAXNT], dq[CF_MAXNT];
    long have; /* the interval whose series qa, dq hold (-1: none) */
} Axis;

static void need_series(Axis *X, long m) {
    if (X->have != m) {
        series(X->S, X->a, m, X->qa, X->dq);
        X->have = m;
    }
}

/* the crossings of the piece [s1, s2] of interval m where q goes monotonically from e1 to e2 */
static void piece(Axis *X, long m, int first, double s1, double s2, End e1, End e2) {
    const Series *S = X->S;
    const double *P = S->P, *ax = X->ax;
    const double q1 = e1.q, q2 = e2.q, L = ax[AX_L];
    if (q2 == q1) return;
    const int inc = q2 > q1;
    double k_lo = inc ? e1.fl + 1 : e2.ce;
    double k_hi = inc ? e2.fl : e1.ce - 1;
    if (first && ax[AX_HAS_EXCL] != 0.0) {
        /* the edge the ball starts on is not crossed again at t = 0 */
        if (inc && k_lo == ax[AX_EXCL]) k_lo += 1;
        else if (!inc && k_hi == ax[AX_EXCL]) k_hi -= 1;
    }
    if (k_hi < k_lo) return;
    const double tm = tau(S, m), h = m == S->n - 1 ? P[P_HLAST] : P[P_H];
    if (!X->locate && tm + s2 * h < X->R->t_keep) {
        /* counted where they lie: only a piece that ends past t_keep needs the times */
        X->R->kept += (long)(k_hi - k_lo + 1);
        return;
    }
    need_series(X, m);
    const double sgn = inc ? 1.0 : -1.0, span = q2 - q1, Ym = ax[AX_Y0] + ax[AX_V] * tm;
    for (double k = k_lo; k <= k_hi; k += 1.0) {
        const double target = k * L;
        double s0 = s1 + (target - q1) / span * (s2 - s1);
        s0 = s0 < s1 ? s1 : s0 > s2 ? s2 : s0;
        const double s = solve(X->qa, S->nt, target - Ym, s1, s2, sgn, s0,
                               P[P_ROOT_TOL] * (fabs(target) > L ? fabs(target) : L), X->iters, P[P_STEP_TOL]);
        double dqs;
        const double qs = horner_d(X->qa, S->nt, s, &dqs);
        (void)dqs;
        record(X->R, tm + s * h, X->a, k, sgn, 1, Ym + qs, horner(X->dq, S->nt, s));
    }
}

/* Returns CF_* ; info[0]: the impacts kept (t < t_keep, starts included), info[1], info[2]: with
 * CF_REACH the axis and the position beyond P_REACH lattice lengths. */
int cf_impacts(const double *P, const int64_t *I, const double *Z, const double *K, const double *V,
               const double *S0, double *out, double *info) {
    const long axes = I[I_AXES], n = I[I_N], nstart = I[I_NSTART];
    const int nt = (int)I[I_NT], nsub = (int)I[I_NSUB], iters = (int)I[I_ITER];
    const int locate = I[I_LOCATE] != 0;
    info[0] = info[1] = info[2] = 0.0;
    if (nt < 2 || nt > CF_MAXNT || nsub < 1 || nsub > CF_MAXSUB || axes < 1 || n < 1) return CF_SIZES;
    Series ser = {P, Z, K, V, axes, n, nt, nsub, {0}, {0}};
    {
        const double H = P[P_H], hl = P[P_HLAST], r = hl == H ? 1.0 : hl / H;
        for (int k = 0; k < nt; ++k) {
            ser.hp[k] = pow(H, k);
            ser.hp_last[k] = pow(r, k) * ser.hp[k];
        }
    }
    Records R = {locate ? out : NULL, 5 + 4 * axes, locate ? I[I_CAP] : 0, 0, P[P_TKEEP]};
    const double H = P[P_H], growth = P[P_GROWTH], lim = P[P_REACH], t0 = P[P_T0];
    double brk_s[2 * CF_MAXSUB + 2]; /* a zero at a sub-point and a sign change after it, per sub-interval */
    End brk[2 * CF_MAXSUB + 2];
    for (long a = 0; a < axes; ++a) {
        Axis X = {&ser, &R, P + P_NSCALAR + P_AXIS * a, a, locate, iters, {0}, {0}, -1};
        const double y0 = X.ax[AX_Y0], v = X.ax[AX_V], L = X.ax[AX_L], tol = X.ax[AX_SNAP];
        const double *z = Z + a * (n + 1) * 4;
        double q1, f1, c1, q2, f2, c2; /* the Ends of the interval, in registers */
        const End *bad = NULL;
        End worst;
        if (!lattice(y0 + v * t0 + z[0], L, tol, lim, &q1, &f1, &c1)) {
            worst.q = q1;
            bad = &worst;
        }
        /* values strictly inside the cell [f1 L, (f1 + 1) L], farther than 2 tol from its lines,
         * are neither snapped nor in another cell: their End is (q, f1, f1 + 1) (a margin of
         * twice tol leaves the values near a line to lattice) */
        double cell = f1, in_lo = f1 * L + 2 * tol, in_hi = (f1 + 1) * L - 2 * tol;
        const double av = fabs(v);
        for (long m = 0; m < n && !bad; ++m, z += 4, q1 = q2, f1 = f2, c1 = c2) {
            const double q_raw = y0 + v * (m + 1 == n ? P[P_T1] : t0 + (double)(m + 1) * H) + z[4];
            const int inside = q_raw > in_lo && q_raw < in_hi;
            /* monotone where dq cannot vanish: by the growth bound (most intervals), else by the series */
            double zmax = fabs(z[0]), z1 = fabs(z[1]), z2 = fabs(z[2]), z3 = fabs(z[3]);
            zmax = z1 > zmax ? z1 : zmax;
            zmax = z2 > zmax ? z2 : zmax;
            zmax = z3 > zmax ? z3 : zmax;
            const int is_free = av > growth * zmax;
            if (inside) {
                q2 = q_raw, f2 = cell, c2 = cell + 1.0;
                if (is_free && f1 == cell) continue; /* monotone within one cell: no line crossed */
            } else {
                if (!lattice(q_raw, L, tol, lim, &q2, &f2, &c2)) {
                    worst.q = q2;
                    bad = &worst;
                    break;
                }
                cell = f2, in_lo = f2 * L + 2 * tol, in_hi = (f2 + 1) * L - 2 * tol;
            }
            const End e1 = {q1, f1, c1}, e2 = {q2, f2, c2};
            if (is_free) {
                if (q2 != q1 && (q2 > q1 ? f2 != f1 : c2 != c1)) piece(&X, m, m == 0, 0.0, 1.0, e1, e2);
                continue;
            }
            need_series(&X, m);
            double rest = 0.0;
            for (int k = 1; k < nt; ++k) rest += fabs(X.dq[k]);
            if (fabs(X.dq[0]) > rest) {
                piece(&X, m, m == 0, 0.0, 1.0, e1, e2);
                continue;
            }
            /* split where dq changes sign */
            const double Ym = y0 + v * tau(&ser, m);
            brk_s[0] = 0.0, brk[0] = e1;
            int nb = 2 + dq_roots(&ser, X.qa, X.dq, Ym, L, tol, brk_s + 1, brk + 1, iters, &bad);
            brk_s[nb - 1] = 1.0, brk[nb - 1] = e2;
            if (bad) break;
            for (int p = 0; p + 1 < nb; ++p) piece(&X, m, m == 0 && p == 0, brk_s[p], brk_s[p + 1], brk[p], brk[p + 1]);
        }
        if (bad) { /* the first value of the axis too far out */
            info[1] = (double)a;
            info[2] = fabs(bad->q);
            return CF_REACH;
        }
    }
    if (!locate) {
        info[0] = (double)R.kept;
        return CF_OK;
    }
    for (long i = 0; i < nstart; ++i)
        record(&R, S0[4 * i], (long)S0[4 * i + 1], S0[4 * i + 2], S0[4 * i + 3], 0, 0.0, 0.0);
    info[0] = (double)R.kept;
    if (R.kept > R.cap) return CF_FULL;
    const long w = R.width, count = R.kept, PART = 4 + 2 * axes, BEFORE = 5 + 2 * axes, AFTER = 5 + 3 * axes;
    qsort(out, (size_t)count, (size_t)w * sizeof(double), by_time);
    /* the state of every axis at each impact, from the series of its anchor interval (as the
     * sum of the terms with the powers of d, exact._Series.states), and its cell */
    double dk[CF_MAXNT];
    for (long i = 0; i < count; ++i) {
        double *row = out + i * w, t = row[0];
        double fm = floor((t - t0) / H);
        long m = fm < 0 ? 0 : fm > (double)(n - 1) ? n - 1 : (long)fm;
        double d = t - tau(&ser, m);
        const long own = row[PART] != 0.0 ? (long)row[1] : -1;
        dk[0] = 1.0;
        for (int k = 1; k < nt; ++k) dk[k] = dk[k - 1] * d;
        for (long a = 0; a < axes; ++a) {
            const double *ax = P + P_NSCALAR + P_AXIS * a;
            if (a == own) {
                row[BEFORE + a] = row[AFTER + a] = floor(row[4 + a] / ax[AX_L]);
                continue;
            }
            const double *z = Z + (a * (n + 1) + m) * 4, *Ka = K + a * nt * 8;
            double e0 = 0, e1 = 0; /* sum_i z_i sum_k K[a, c, i, k] d^k */
            for (int i = 0; i < 4; ++i) {
                const double *k0 = Ka + i * nt, *k1 = Ka + (4 + i) * nt;
                double s0 = 0, s1 = 0;
                for (int k = 0; k < nt; ++k) {
                    s0 += k0[k] * dk[k];
                    s1 += k1[k] * dk[k];
                }
                e0 += s0 * z[i];
                e1 += s1 * z[i];
            }
            row[4 + a] = ax[AX_Y0] + t * ax[AX_V] + e0;
            row[4 + axes + a] = ax[AX_V] + e1;
            row[BEFORE + a] = row[AFTER + a] = floor(row[4 + a] / ax[AX_L]);
        }
        row[PART] = -1.0;
    }
    /* corners: a hit of another axis within P_CORNER_DT whose distance apart (the time apart
     * times the speed along the other axis) is at most P_CORNER_DIST; one partner each, in order */
    for (long i = 0; i + 1 < count; ++i) {
        double *ri = out + i * w;
        for (long i2 = i + 1; i2 < count; ++i2) {
            double *r2 = out + i2 * w;
            double dt = r2[0] - ri[0];
            if (dt > P[P_CORNER_DT]) break;
            long ja = (long)ri[1], jb = (long)r2[1];
            double va = fabs(ri[4 + axes + jb]), vb = fabs(r2[4 + axes + ja]);
            if (ja != jb && ri[PART] < 0 && r2[PART] < 0 && dt * (va > vb ? va : vb) <= P[P_CORNER_DIST]) {
                ri[PART] = (double)i2;
                r2[PART] = (double)i;
            }
        }
    }
    /* the cells on the two sides of the line crossed, on its axis and on the partner's */
    for (long i = 0; i < count; ++i) {
        double *row = out + i * w;
        for (int own = 0; own < 2; ++own) {
            const double *src = own ? row : row[PART] >= 0 ? out + (long)row[PART] * w : NULL;
            if (!src) continue;
            long j = (long)src[1];
            double k = src[2], up = src[3] > 0;
            row[BEFORE + j] = up ? k - 1 : k;
            row[AFTER + j] = up ? k : k - 1;
        }
    }
    return CF_OK;
}
