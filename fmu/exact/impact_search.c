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
 *   K (axes, 4, nt * 4)  the Taylor matrices: coefficient k of e(tau_m + d) in powers of d is
 *                        sum_i Z[a, m, i] K[a, i, 4 k + c] (component c);
 *   P                    the scalars (P_* below), then per axis P_AXIS values (AX_*);
 *   I                    the sizes (I_* below), 64-bit integers;
 *   S (starts, 4)        impacts given by the caller (the edge starts): t, axis, k, dir;
 *   out (cap, 5 + 2 axes) per impact: t, axis, k, dir, q_inf (axes), dq_inf (axes), partner.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

enum { P_T0, P_T1, P_H, P_HLAST, P_TKEEP, P_GROWTH, P_STEP_TOL, P_ROOT_TOL, P_CORNER_DT, P_CORNER_DIST,
       P_REACH, P_NSCALAR };
enum { AX_Y0, AX_V, AX_L, AX_SNAP, AX_HAS_EXCL, AX_EXCL, P_AXIS };
enum { I_AXES, I_N, I_NT, I_NSUB, I_ITER, I_NSTART, I_CAP, I_LOCATE, I_NSIZES };
enum { CF_OK = 0, CF_FULL = 1, CF_REACH = 2, CF_SIZES = 3, CF_MEMORY = 4 };

#define CF_MAXNT 64
#define CF_MAXSUB 1024

int cf_abi(void) { return 1; }

/* p(s) = sum_k c[k] s^k and its derivative */
static double horner(const double *c, int nt, double s) {
    double acc = c[nt - 1];
    for (int k = nt - 2; k >= 0; --k) acc = acc * s + c[k];
    return acc;
}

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

static double snap(double q, double L, double tol) {
    double k = nearbyint(q / L);
    return fabs(q - k * L) <= tol ? k * L : q;
}

typedef struct {
    const double *P, *Z, *K;
    long axes, n;
    int nt;
    double hp[CF_MAXNT], hp_last[CF_MAXNT]; /* H^k, and (h_last / H)^k H^k for the last interval */
} Series;

static double tau(const Series *S, long m) {
    return m == S->n ? S->P[P_T1] : S->P[P_T0] + (double)m * S->P[P_H];
}

/* the coefficients (in d = t - tau_m) of components 0 and 1 of e on interval m of axis a */
static void coefficients(const Series *S, long a, long m, double *c0, double *c1) {
    const double *z = S->Z + (a * (S->n + 1) + m) * 4;
    const double *K = S->K + a * 4 * (S->nt * 4);
    for (int k = 0; k < S->nt; ++k) {
        double s0 = 0.0, s1 = 0.0;
        for (int i = 0; i < 4; ++i) {
            s0 += z[i] * K[i * S->nt * 4 + 4 * k];
            s1 += z[i] * K[i * S->nt * 4 + 4 * k + 1];
        }
        c0[k] = s0;
        c1[k] = s1;
    }
}

/* q(s) - Y_m and dq(s), s = (t - tau_m) / h_m in [0, 1] (exact._Series.series, one row) */
static void series(const Series *S, long a, long m, double *qa, double *dq) {
    const double *P = S->P, *ax = S->P + P_NSCALAR + P_AXIS * a;
    double h = m == S->n - 1 ? P[P_HLAST] : P[P_H];
    const double *pw = m == S->n - 1 ? S->hp_last : S->hp;
    coefficients(S, a, m, qa, dq);
    for (int k = 0; k < S->nt; ++k) {
        qa[k] *= pw[k];
        dq[k] *= pw[k];
    }
    if (S->nt > 1) qa[1] += ax[AX_V] * h;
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

static void record(Records *R, double t, long a, double k, double dir) {
    if (!(t < R->t_keep)) return;
    if (R->out && R->kept < R->cap) {
        double *row = R->out + R->kept * R->width;
        row[0] = t, row[1] = (double)a, row[2] = k, row[3] = dir;
    }
    ++R->kept;
}

/* Returns CF_* ; info[0]: the impacts kept (t < t_keep, starts included), info[1], info[2]: with
 * CF_REACH the axis and the position beyond P_REACH lattice lengths. */
int cf_impacts(const double *P, const int64_t *I, const double *Z, const double *K, const double *S0,
               double *out, double *info) {
    const long axes = I[I_AXES], n = I[I_N], nstart = I[I_NSTART];
    const int nt = (int)I[I_NT], nsub = (int)I[I_NSUB], iters = (int)I[I_ITER];
    const int locate = I[I_LOCATE] != 0;
    info[0] = info[1] = info[2] = 0.0;
    if (nt < 2 || nt > CF_MAXNT || nsub < 1 || nsub > CF_MAXSUB || axes < 1 || n < 1) return CF_SIZES;
    Series ser = {P, Z, K, axes, n, nt, {0}, {0}};
    {
        const double H = P[P_H], hl = P[P_HLAST], r = hl == H ? 1.0 : hl / H;
        for (int k = 0; k < nt; ++k) {
            ser.hp[k] = pow(H, k);
            ser.hp_last[k] = pow(r, k) * ser.hp[k];
        }
    }
    Records R = {locate ? out : NULL, 5 + 2 * axes, locate ? I[I_CAP] : 0, 0, P[P_TKEEP]};
    const double H = P[P_H], growth = P[P_GROWTH];
    double qa[CF_MAXNT], dq[CF_MAXNT], Dv[CF_MAXSUB + 1];
    double brk_s[2 * CF_MAXSUB + 2], brk_q[2 * CF_MAXSUB + 2];
    for (long a = 0; a < axes; ++a) {
        const double *ax = P + P_NSCALAR + P_AXIS * a;
        const double y0 = ax[AX_Y0], v = ax[AX_V], L = ax[AX_L], tol = ax[AX_SNAP];
        const double *za = Z + a * (n + 1) * 4;
        double q_next = snap(y0 + v * tau(&ser, 0) + za[0], L, tol);
        for (long m = 0; m < n; ++m) {
            const double *z = za + m * 4;
            const double Ym = y0 + v * tau(&ser, m);
            const double q_lo = q_next;
            q_next = snap(y0 + v * tau(&ser, m + 1) + z[4], L, tol);
            double zmax = 0.0;
            for (int i = 0; i < 4; ++i) zmax = fmax(zmax, fabs(z[i]));
            int have = 0, nb = 2;
            brk_s[0] = 0.0, brk_q[0] = q_lo;
            /* monotone where dq cannot vanish: by the growth bound, else by the series */
            if (!(fabs(v) > growth * zmax)) {
                series(&ser, a, m, qa, dq);
                have = 1;
                double rest = 0.0;
                for (int k = 1; k < nt; ++k) rest += fabs(dq[k]);
                if (!(fabs(dq[0]) > rest)) {
                    /* the roots of dq: sign changes on the sub-grid, refined by Newton */
                    double scale = 0.0;
                    for (int k = 0; k < nt; ++k) scale += fabs(dq[k]);
                    for (int j = 0; j <= nsub; ++j) Dv[j] = horner(dq, nt, (double)j / nsub);
                    nb = 1;
                    for (int j = 0; j < nsub; ++j) {
                        double sl = (Dv[j] > 0) - (Dv[j] < 0), sr = (Dv[j + 1] > 0) - (Dv[j + 1] < 0);
                        double r = -1.0;
                        if (j > 0 && sl == 0) {
                            brk_s[nb] = (double)j / nsub;
                            brk_q[nb] = snap(Ym + horner(qa, nt, brk_s[nb]), L, tol);
                            ++nb;
                        }
                        if (sl * sr < 0) {
                            double lo = (double)j / nsub, hi = (double)(j + 1) / nsub;
                            r = solve(dq, nt, 0.0, lo, hi, sr, 0.5 * (lo + hi), P[P_ROOT_TOL] * scale, iters,
                                      P[P_STEP_TOL]);
                            if (r > 0.0 && r < 1.0) {
                                brk_s[nb] = r;
                                brk_q[nb] = snap(Ym + horner(qa, nt, r), L, tol);
                                ++nb;
                            }
                        }
                    }
                    ++nb;
                }
            }
            brk_s[nb - 1] = 1.0, brk_q[nb - 1] = q_next;
            const double h = m == n - 1 ? P[P_HLAST] : H, tm = tau(&ser, m);
            for (int p = 0; p + 1 < nb; ++p) {
                double q1 = brk_q[p], q2 = brk_q[p + 1], s1 = brk_s[p], s2 = brk_s[p + 1];
                double reach = fmax(fabs(q1), fabs(q2)) / L;
                if (!(reach < P[P_REACH])) {
                    info[1] = (double)a;
                    info[2] = reach * L;
                    return CF_REACH;
                }
                if (q2 == q1) continue;
                int inc = q2 > q1;
                double k_lo = inc ? floor(q1 / L) + 1 : ceil(q2 / L);
                double k_hi = inc ? floor(q2 / L) : ceil(q1 / L) - 1;
                if (m == 0 && p == 0 && ax[AX_HAS_EXCL] != 0.0) {
                    /* the edge the ball starts on is not crossed again at t = 0 */
                    if (inc && k_lo == ax[AX_EXCL]) k_lo += 1;
                    else if (!inc && k_hi == ax[AX_EXCL]) k_hi -= 1;
                }
                if (k_hi < k_lo) continue;
                if (!locate) {
                    /* counted where they lie: only the crossings of the piece that ends past
                     * t_keep need their times */
                    if (tm + s2 * h < R.t_keep) {
                        R.kept += (long)(k_hi - k_lo + 1);
                        continue;
                    }
                }
                if (!have) {
                    series(&ser, a, m, qa, dq);
                    have = 1;
                }
                double sgn = inc ? 1.0 : -1.0, span = q2 - q1;
                for (double k = k_lo; k <= k_hi; k += 1.0) {
                    double target = k * L;
                    double s0 = s1 + (target - q1) / span * (s2 - s1);
                    s0 = s0 < s1 ? s1 : s0 > s2 ? s2 : s0;
                    double s = solve(qa, nt, target - Ym, s1, s2, sgn, s0,
                                     P[P_ROOT_TOL] * fmax(fabs(target), L), iters, P[P_STEP_TOL]);
                    record(&R, tm + s * h, a, k, sgn);
                }
            }
        }
    }
    if (!locate) {
        info[0] = (double)R.kept;
        return CF_OK;
    }
    for (long i = 0; i < nstart; ++i) record(&R, S0[4 * i], (long)S0[4 * i + 1], S0[4 * i + 2], S0[4 * i + 3]);
    info[0] = (double)R.kept;
    if (R.kept > R.cap) return CF_FULL;
    const long w = R.width, count = R.kept;
    qsort(out, (size_t)count, (size_t)w * sizeof(double), by_time);
    /* the state of every axis at each impact, from the series of its anchor interval */
    double c0[CF_MAXNT], c1[CF_MAXNT];
    for (long i = 0; i < count; ++i) {
        double *row = out + i * w, t = row[0];
        double fm = floor((t - P[P_T0]) / H);
        long m = fm < 0 ? 0 : fm > (double)(n - 1) ? n - 1 : (long)fm;
        double d = t - tau(&ser, m);
        for (long a = 0; a < axes; ++a) {
            const double *ax = P + P_NSCALAR + P_AXIS * a;
            coefficients(&ser, a, m, c0, c1);
            row[4 + a] = ax[AX_Y0] + t * ax[AX_V] + horner(c0, nt, d);
            row[4 + axes + a] = ax[AX_V] + horner(c1, nt, d);
        }
        row[4 + 2 * axes] = -1.0;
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
            double speed = fmax(fabs(ri[4 + axes + jb]), fabs(r2[4 + axes + ja]));
            if (ja != jb && ri[4 + 2 * axes] < 0 && r2[4 + 2 * axes] < 0 && dt * speed <= P[P_CORNER_DIST]) {
                ri[4 + 2 * axes] = (double)i2;
                r2[4 + 2 * axes] = (double)i;
            }
        }
    }
    return CF_OK;
}
