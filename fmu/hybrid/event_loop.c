/* The hybrid model's event loop at compiled speed.
 *
 * A CasADi model of billiard_unfolding.hybrid (its ODE, its event indicators and its
 * transition, generated as C by CasADi into bu_ode, bu_zero, bu_transition; sizes in
 * hybrid_model.h) integrated over a grid of output times with Dormand and Prince's
 * explicit Runge-Kutta method of order 8 (DOP853, the tableau of Hairer's code in
 * dop853_tableau.h, with its embedded 5th- and 3rd-order error estimate and its 7th-order
 * dense output), as scipy's solve_ivp(method="DOP853") steps it.
 *
 * Events: an indicator (a "zero" output of the model) fires when it becomes negative.
 * After each accepted step the indicators are sampled on the dense output at BU_SAMPLES
 * points of the step, or more, so that they are sampled at least every h_max seconds
 * (steps are at most BU_MAX_SAMPLES h_max long); in the first sub-interval where one goes
 * from >= 0 to < 0, the
 * crossing of each such indicator is bracketed to rounding (Illinois' regula falsi on the
 * dense output), the earliest one is the event, the state there is integrated by a
 * Runge-Kutta step from the step's start, and the model's transition is applied with the
 * indicator's index.  Any indicator still negative after it (a corner, a release) is
 * applied at the same instant, up to BU_MAX_CHAIN times.  Each transition is logged as
 * a row (t, index, x_pre, x_post).
 *
 * Return codes of bu_run: 0 done; 1 the event log is full (cap rows; the event that did
 * not fit is in x_stop at t_stop); 2 the step size fell below rounding; 3 a state that is
 * not finite; 4 a generated function failed; 5 the indicators stay negative after
 * BU_MAX_CHAIN transitions at one instant; 6 more than BU_MAX_STEPS steps within h_max
 * seconds (CVODES's own bound in one output interval).  On codes 2-6, t_stop and x_stop
 * hold the time and the state where the loop stopped.
 */
#include <float.h>
#include <math.h>
#include <string.h>

#include "hybrid_model.h"
#include "dop853_tableau.h"

#define BU_SAMPLES 4
#define BU_MAX_SAMPLES 64
#define BU_MAX_CHAIN 16
#define BU_MAX_STEPS 100000
#define SAFETY 0.9
#define MIN_FACTOR 0.2
#define MAX_FACTOR 10.0

typedef struct {
  const double* p;
  const double* arg[BU_SZ_ARG];
  double* res[BU_SZ_RES];
  BU_INT iw[BU_SZ_IW + 1];
  double w[BU_SZ_W + 1];
  int failed;
} ctx_t;

static void f_ode(ctx_t* c, double t, const double* x, double* out) {
  c->arg[0] = &t;
  c->arg[1] = x;
  c->arg[2] = c->p;
  c->res[0] = out;
  if (bu_ode(c->arg, c->res, c->iw, c->w, 0)) c->failed = 1;
}

static void f_zero(ctx_t* c, double t, const double* x, double* out) {
  c->arg[0] = &t;
  c->arg[1] = x;
  c->arg[2] = c->p;
  c->res[0] = out;
  if (bu_zero(c->arg, c->res, c->iw, c->w, 0)) c->failed = 1;
}

static void f_transition(ctx_t* c, double index, double t, const double* x, double* out) {
  int i;
  for (i = 0; i < BU_SZ_ARG; ++i) c->arg[i] = 0;
  for (i = 0; i < BU_SZ_RES; ++i) c->res[i] = 0;
  c->arg[0] = &index;
  c->arg[1] = &t;
  c->arg[2] = x;
  c->arg[4] = c->p;
  c->res[0] = out;
  if (bu_transition(c->arg, c->res, c->iw, c->w, 0)) c->failed = 1;
}

/* one DOP853 step of size h from (t, x) with K[0] = f(t, x): K[1..12], the new state xn and
 * K[12] = f(t + h, xn).  Only the BU_NDYN components with a derivative are stepped (the
 * others, bookkeeping the transitions change, are constant between events). */
static void rk_step(ctx_t* c, double t, const double* x, double h, double K[][BU_NX], double* xn) {
  double y[BU_NX];
  int s, j, i, d;
  memcpy(y, x, sizeof y);
  memcpy(xn, x, sizeof y);
  for (s = 1; s < 12; ++s) {
    for (d = 0; d < BU_NDYN; ++d) {
      double dy = 0;
      i = BU_DYN[d];
      for (j = 0; j < s; ++j) dy += K[j][i] * DOP_A[s][j];
      y[i] = x[i] + h * dy;
    }
    f_ode(c, t + DOP_C[s] * h, y, K[s]);
  }
  for (d = 0; d < BU_NDYN; ++d) {
    double dy = 0;
    i = BU_DYN[d];
    for (j = 0; j < 12; ++j) dy += K[j][i] * DOP_B[j];
    xn[i] = x[i] + h * dy;
  }
  f_ode(c, t + h, xn, K[12]);
}

/* scipy's DOP853 error norm (an RMS over all BU_NX components; the constant ones have none) */
static double error_norm(const double K[][BU_NX], double h, const double* x, const double* xn, double rtol,
                         double atol) {
  double e5 = 0, e3 = 0;
  int i, j, d;
  for (d = 0; d < BU_NDYN; ++d) {
    double sc, a = 0, b = 0;
    i = BU_DYN[d];
    sc = atol + fmax(fabs(x[i]), fabs(xn[i])) * rtol;
    for (j = 0; j < 13; ++j) {
      a += K[j][i] * DOP_E5[j];
      b += K[j][i] * DOP_E3[j];
    }
    a /= sc;
    b /= sc;
    e5 += a * a;
    e3 += b * b;
  }
  if (e5 == 0 && e3 == 0) return 0;
  return fabs(h) * e5 / sqrt((e5 + 0.01 * e3) * BU_NX);
}

/* the dense output of the accepted step (t, x) -> (t + h, xn): F[0..6] */
static void dense(ctx_t* c, double t, const double* x, const double* xn, double h, double K[][BU_NX],
                  double F[7][BU_NX]) {
  double y[BU_NX];
  int s, j, i, r, e;
  memcpy(y, x, sizeof y);
  for (s = 13; s < 16; ++s) {
    for (e = 0; e < BU_NDYN; ++e) {
      double dy = 0;
      i = BU_DYN[e];
      for (j = 0; j < s; ++j) dy += K[j][i] * DOP_A[s][j];
      y[i] = x[i] + h * dy;
    }
    f_ode(c, t + DOP_C[s] * h, y, K[s]);
  }
  for (e = 0; e < BU_NDYN; ++e) {
    double d;
    i = BU_DYN[e];
    d = xn[i] - x[i];
    F[0][i] = d;
    F[1][i] = h * K[0][i] - d;
    F[2][i] = 2 * d - h * (K[12][i] + K[0][i]);
    for (r = 0; r < 4; ++r) {
      double v = 0;
      for (j = 0; j < 16; ++j) v += DOP_D[r][j] * K[j][i];
      F[3 + r][i] = h * v;
    }
  }
}

static void interp(double t0, const double* x, double h, double F[7][BU_NX], double t, double* out) {
  double s = (t - t0) / h;
  int i, r, e;
  memcpy(out, x, BU_NX * sizeof(double));
  for (e = 0; e < BU_NDYN; ++e) {
    double y = 0;
    i = BU_DYN[e];
    for (r = 0; r < 7; ++r) {
      y += F[6 - r][i];
      y *= (r % 2 == 0) ? s : 1 - s;
    }
    out[i] = x[i] + y;
  }
}

static double rms_scaled(const double* v, const double* sc) {
  double a = 0;
  int i;
  for (i = 0; i < BU_NX; ++i) a += (v[i] / sc[i]) * (v[i] / sc[i]);
  return sqrt(a / BU_NX);
}

/* Hairer's starting step, as scipy's select_initial_step (error estimator order 7) */
static double first_step(ctx_t* c, double t, const double* x, const double* f, double rtol, double atol) {
  double sc[BU_NX], y1[BU_NX], f1[BU_NX], df[BU_NX], d0, d1, d2, h0, h1;
  int i;
  for (i = 0; i < BU_NX; ++i) sc[i] = atol + fabs(x[i]) * rtol;
  d0 = rms_scaled(x, sc);
  d1 = rms_scaled(f, sc);
  h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
  for (i = 0; i < BU_NX; ++i) y1[i] = x[i] + h0 * f[i];
  f_ode(c, t + h0, y1, f1);
  for (i = 0; i < BU_NX; ++i) df[i] = f1[i] - f[i];
  d2 = rms_scaled(df, sc) / h0;
  if (d1 <= 1e-15 && d2 <= 1e-15)
    h1 = fmax(1e-6, h0 * 1e-3);
  else
    h1 = pow(0.01 / fmax(d1, d2), 1.0 / 8.0);
  return fmin(100 * h0, h1);
}

static int finite(const double* x, int n) {
  int i;
  for (i = 0; i < n; ++i)
    if (!isfinite(x[i])) return 0;
  return 1;
}

static double ulp10(double t) { return 10 * fabs(nextafter(t, INFINITY) - t); }

/* what a return code of bu_run means */
const char* bu_status(int code) {
  switch (code) {
    case 0: return "done";
    case 1: return "the event log is full";
    case 2: return "the step size fell below the time resolution";
    case 3: return "the state is not finite";
    case 4: return "a CasADi-generated function failed";
    case 5: return "the event indicators stay negative after 16 transitions at one instant";
    case 6: return "more than 100000 steps within h_max seconds";
    default: return "unknown return code";
  }
}

int bu_nx(void) { return BU_NX; }
int bu_np(void) { return BU_NP; }
int bu_ng(void) { return BU_NG; }

int bu_run(const double* x0, const double* p, const double* tout, long nt, double rtol, double atol, double h_max,
           long cap, double* xout, double* ev, long* n_ev, double* t_stop, double* x_stop) {
  ctx_t c;
  double K[16][BU_NX], F[7][BU_NX];
  double x[BU_NX], xn[BU_NX], xs[BU_NX], pre[BU_NX], post[BU_NX];
  double g0[BU_NG], g1[BU_NG], ga[BU_NG], gb[BU_NG];
  double t, tf, h, h_abs, t_mark, h_check = h_max;
  long k = 1, n = 0, steps = 0;
  int i, rejected, chain;
  const long row = 2 + 2 * BU_NX;

  memset(&c, 0, sizeof c);
  c.p = p;
  *n_ev = 0;
  t = tout[0];
  tf = tout[nt - 1];
  memcpy(x, x0, sizeof x);
  memcpy(xout, x0, sizeof x);
  *t_stop = t;
  memcpy(x_stop, x, sizeof x);
  if (!finite(x, BU_NX)) return 3;
  f_ode(&c, t, x, K[0]);
  f_zero(&c, t, x, g0);
  if (c.failed) return 4;
  if (!finite(K[0], BU_NX)) return 3;
  h_max *= BU_MAX_SAMPLES; /* the longest step: the indicators are sampled at least every h_check seconds */
  t_mark = t;
  h_abs = fmin(first_step(&c, t, x, K[0], rtol, atol), h_max);

  while (t < tf) {
    double t1, err = 0, factor, a, b;
    int found = -1, s, ns;
    if (tf - t <= ulp10(t)) break;
    rejected = 0;
    /* one accepted step */
    for (;;) {
      double min_step = ulp10(t);
      if (t - t_mark >= h_check) {
        t_mark = t;
        steps = 0;
      }
      if (++steps > BU_MAX_STEPS) {
        *t_stop = t;
        memcpy(x_stop, x, sizeof x);
        return 6;
      }
      if (h_abs > h_max) h_abs = h_max;
      if (h_abs < min_step) {
        *t_stop = t;
        memcpy(x_stop, x, sizeof x);
        return 2;
      }
      t1 = t + h_abs;
      if (t1 > tf) t1 = tf;
      h = t1 - t;
      rk_step(&c, t, x, h, K, xn);
      if (c.failed) return 4;
      err = error_norm((const double(*)[BU_NX])K, h, x, xn, rtol, atol);
      if (err < 1) {
        factor = (err == 0) ? MAX_FACTOR : fmin(MAX_FACTOR, SAFETY * pow(err, -1.0 / 8.0));
        if (rejected) factor = fmin(1.0, factor);
        h_abs = h * factor;
        break;
      }
      h_abs = h * fmax(MIN_FACTOR, SAFETY * pow(err, -1.0 / 8.0)); /* NaN: fmax gives MIN_FACTOR */
      rejected = 1;
    }
    if (!finite(xn, BU_NX)) {
      *t_stop = t;
      memcpy(x_stop, x, sizeof x);
      return 3;
    }
    dense(&c, t, x, xn, h, K, F);
    f_zero(&c, t1, xn, g1);
    if (c.failed) return 4;
    /* the first sub-interval of the step where an indicator goes from >= 0 to < 0 */
    memcpy(ga, g0, sizeof ga);
    a = t;
    b = t1;
    ns = (int)ceil(h / h_check - 1e-9);
    if (ns < BU_SAMPLES) ns = BU_SAMPLES;
    for (s = 1; s <= ns && found < 0; ++s) {
      b = (s == ns) ? t1 : t + h * s / ns;
      if (s == ns) {
        memcpy(gb, g1, sizeof gb);
      } else {
        interp(t, x, h, F, b, xs);
        f_zero(&c, b, xs, gb);
      }
      for (i = 0; i < BU_NG; ++i)
        if (ga[i] >= 0 && gb[i] < 0) found = i;
      if (found < 0) {
        memcpy(ga, gb, sizeof ga);
        a = b;
      }
    }
    if (c.failed) return 4;
    if (found < 0) {
      while (k < nt && tout[k] <= t1) {
        if (tout[k] == t1)
          memcpy(xout + k * BU_NX, xn, sizeof xn);
        else
          interp(t, x, h, F, tout[k], xout + k * BU_NX);
        ++k;
      }
      t = t1;
      memcpy(x, xn, sizeof x);
      memcpy(K[0], K[12], sizeof x);
      memcpy(g0, g1, sizeof g0);
      continue;
    }
    {
      /* the earliest crossing in [a, b]: each crossing indicator bracketed to rounding */
      double te = b, gi[BU_NG];
      int idx = -1;
      for (i = 0; i < BU_NG; ++i) {
        double lo = a, hi = b, flo = ga[i], fhi = gb[i];
        int side = 0, it;
        if (!(ga[i] >= 0 && gb[i] < 0)) continue;
        for (it = 0; it < 200 && hi - lo > 2 * ulp10(hi) / 10; ++it) {
          double m = (flo - fhi != 0) ? hi - fhi * (hi - lo) / (fhi - flo) : 0.5 * (lo + hi), fm;
          if (!(m > lo && m < hi)) m = 0.5 * (lo + hi);
          if (!(m > lo && m < hi)) break;
          interp(t, x, h, F, m, xs);
          f_zero(&c, m, xs, gi);
          fm = gi[i];
          if (fm < 0) {
            hi = m;
            fhi = fm;
            if (side == -1) flo *= 0.5;
            side = -1;
          } else {
            lo = m;
            flo = fm;
            if (side == 1) fhi *= 0.5;
            side = 1;
          }
        }
        if (idx < 0 || hi < te) {
          te = hi;
          idx = i;
        }
      }
      if (c.failed) return 4;
      while (k < nt && tout[k] <= te) {
        interp(t, x, h, F, tout[k], xout + k * BU_NX);
        ++k;
      }
      /* the state at the event: a Runge-Kutta step from the step's start */
      if (te > t) {
        rk_step(&c, t, x, te - t, K, pre);
      } else {
        memcpy(pre, x, sizeof pre);
      }
      if (c.failed) return 4;
      if (!finite(pre, BU_NX)) {
        *t_stop = t;
        memcpy(x_stop, x, sizeof x);
        return 3;
      }
      for (chain = 0;; ++chain) {
        if (n >= cap) {
          *t_stop = te;
          memcpy(x_stop, pre, sizeof pre);
          *n_ev = n;
          return 1;
        }
        f_transition(&c, (double)idx, te, pre, post);
        if (c.failed) return 4;
        ev[n * row] = te;
        ev[n * row + 1] = idx;
        memcpy(ev + n * row + 2, pre, sizeof pre);
        memcpy(ev + n * row + 2 + BU_NX, post, sizeof post);
        ++n;
        *n_ev = n;
        f_zero(&c, te, post, g0);
        if (c.failed) return 4;
        idx = -1;
        for (i = 0; i < BU_NG && idx < 0; ++i)
          if (g0[i] < 0) idx = i;
        if (idx < 0) break;
        if (chain + 1 >= BU_MAX_CHAIN) {
          *t_stop = te;
          memcpy(x_stop, post, sizeof post);
          return 5;
        }
        memcpy(pre, post, sizeof pre);
      }
      t = te;
      memcpy(x, post, sizeof x);
      if (!finite(x, BU_NX)) {
        *t_stop = t;
        memcpy(x_stop, x, sizeof x);
        return 3;
      }
      f_ode(&c, t, x, K[0]);
      if (c.failed) return 4;
    }
  }
  for (; k < nt; ++k) memcpy(xout + k * BU_NX, x, sizeof x);
  return 0;
}

/* the model's force at n points: U[k] = force(t[k], X + k * stride, p) (stride 0: one state) */
int bu_force_rows(const double* t, const double* X, long n, long stride, const double* p, double* U) {
  ctx_t c;
  long k;
  memset(&c, 0, sizeof c);
  for (k = 0; k < n; ++k) {
    c.arg[0] = t + k;
    c.arg[1] = X + k * stride;
    c.arg[2] = p;
    c.res[0] = U + k * BU_NU;
    if (bu_force(c.arg, c.res, c.iw, c.w, 0)) return 4;
  }
  return 0;
}

int bu_nu(void) { return BU_NU; }
