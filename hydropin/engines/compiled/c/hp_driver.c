/* hydropin compiled time loop (integrators, inputs, output sampling, budgets).

   Compiled by hydropin/engines/compiled/codegen.py together with a casadi-generated right-hand side:
   the build writes hp_config.h (sizes of the generated functions, HP_DRIVER_VERSION), hp_abi.h (the
   codes, the options struct and the prototypes, generated from hydropin/engines/abi.py) and
   hp_rhs_gen.c next to this file, so gcc sees one translation unit and can inline the RHS into
   the stepping loops (a large RHS is a translation unit of its own, and hp_rhs_gen.c declares it). Python calls hp_simulate() once per simulation or batch; no Python runs per
   step. Every status, method, input kind and watch level is named by its HP_* macro of hp_abi.h. */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE 1   /* clock_gettime, read; the glibc default set (gnu17), not strict POSIX */
#endif
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#if defined(__AVX__)
#include <immintrin.h>   /* (the lanes' mask tests, in a unit built for AVX) */
#endif

#include "hp_config.h"   /* NX, NU, NP, NQ, HP_WITH_JAC, HP_STROKE_M, HP_CHECK_N, HP_WATCH_N, HP_CHECK_USES_U, HP_SZ_*, HP_DRIVER_VERSION */
#include "hp_abi.h"      /* HP_STATUS_*, HP_METHOD_*, HP_INPUT_*, HP_WATCH_*, HP_STAT_*, hp_options_t */
/* casadi's generated functions take work arrays they do not always use. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#include "hp_rhs_gen.c"
#pragma GCC diagnostic pop
/* The generated code's sin and cos are hp_math.h's (hp_sincos: the bits the lanes give too); the loop's own
   (a sine input) are libm's. */
#include "hp_math.h" /* (its functions, for the lanes, also when the generated RHS is a unit of its own) */
#undef sin
#undef cos

#define NU1 (NU > 0 ? NU : 1)
/* HP_WITH_JAC: hp_jac(x, u, p) -> (df/dx, df/du) is compiled in (methods ROS23 and RODAS4).
   HP_STROKE_M > 0: hp_stroke(x, u, p) -> r (m) is compiled in, |r_i| >= 1 = past an end cap.
   HP_WATCH_N > 0: hp_check(x, u, p) -> w (HP_CHECK_N) and hp_watch(x, u, p) -> w (HP_WATCH_N), the
   watched quantities of hydropin/engines/watch.py (check is a prefix of watch), reduced over the output
   samples as they are written (HP_NSTAT statistics each, in the order of watch.WATCH_STATS). */
#ifndef HP_WATCH_N
#define HP_WATCH_N 0
#define HP_CHECK_N 0
#endif
#ifndef HP_CHECK_USES_U
#define HP_CHECK_USES_U 1
#endif
#define HP_WATCH1 (HP_WATCH_N > 0 ? HP_WATCH_N : 1)
/* HP_WITH_UPDATE: hp_update(x, u, p) -> x_new is compiled in: the state just after a sample instant of
   a sampled controller (its held command and integrators; hydropin/physics/system.py system_update). */
#ifndef HP_WITH_UPDATE
#define HP_WITH_UPDATE 0
#endif
/* HP_LANES > 0: hp_rhs_lanes / hp_stroke_lanes (hp_lanes_gen.c) step that many environments per vector, HP_LANE_G
   vectors at once. */
#ifndef HP_LANES
#define HP_LANES 0
#endif
#ifndef HP_LANE_G
#define HP_LANE_G 1
#endif
/* HP_POOL: hp_step_blocks steps several blocks of environments on worker threads (POSIX threads). */
#ifndef HP_POOL
#define HP_POOL 0
#endif

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

typedef struct {
  const casadi_real* arg[HP_SZ_ARG];
  casadi_real* res[HP_SZ_RES];
  casadi_int iw[HP_SZ_IW + 1];
  casadi_real w[HP_SZ_W + 1];
  const double* p;
  int in_kind;
  long in_n;
  const double* in_data;
  double u[NU1];
  long nfev;
  long njev;
  double t_stop;  /* time reached (t1 on success, the failing step's end otherwise) */
  long fail_cyl;  /* cylinder that left its stroke (HP_STATUS_STROKE), else -1 */
  long fail_comp; /* state component that failed the run (HP_STAT_FAIL_COMPONENT), else -1 */
  int irq_fd;     /* non-blocking read end of Python's signal wakeup pipe, or -1 */
  double deadline;/* CLOCK_MONOTONIC seconds after which the run stops (HP_STATUS_INTERRUPTED) */
  long tick;      /* steps since the last stop check */
  int stop;       /* set when a signal arrived or the deadline passed */
  int watch;      /* HP_WATCH_NONE no reductions, HP_WATCH_CHECK hp_check's entries, HP_WATCH_FULL hp_watch's */
  double* wsum;   /* this design's (entries, HP_NSTAT) statistics */
  long nsamp;     /* output samples reduced so far */
  double tlast;
  double wlast[HP_WATCH1];
  int pend[HP_WATCH1]; /* the sample after a new maximum is still to come */
  double xend[NX];     /* the state the last integrator call ended at (sampled controllers go on from it) */
  int hold;            /* 1: hp_input gives uh (a piecewise-constant input's value held on one segment) */
  double uh[NU1];
  double h_next;       /* the step an adaptive method proposed last (carried to the next segment or call) */
  int cont;            /* 1: this integrator call continues a segmented run (record mode: its start is recorded) */
  double* prog;        /* hp_options_t.progress, or NULL */
  int end_free;        /* 1 (hp_step): the caller takes over at t1 (a control period), so the derivative at the
                          end of the last fixed step, read only by output samples and a following step, is not
                          evaluated */
  int start_checked;   /* hp_options_t.start_checked: the start states passed the stroke check where they were reached */
} hp_ctx_t;

static double hp_now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Once per step, and every 256 steps (at most milliseconds apart) for real: has Python's signal
   handler written to the wakeup pipe (Ctrl-C, SIGTERM), or has the wall-clock budget run out?
   The byte read is not given back: Python's own handler has already recorded the signal and runs
   once the call returns. Kept out of the RHS call, which runs several times per step. */
static int hp_poll_stop(hp_ctx_t* c) {
  char buf[16];
  c->tick = 0;
  if (c->prog) *c->prog = c->t_stop; /* read by a progress bar's thread while the loop runs */
  if (c->irq_fd >= 0 && read(c->irq_fd, buf, sizeof buf) > 0) c->stop = 1;
  if (hp_now() > c->deadline) c->stop = 1;
  return c->stop;
}

/* The per-step test stays a counter increment; the syscalls run once in 256 steps. */
static inline int hp_should_stop(hp_ctx_t* c) { return (++c->tick >= 256) ? hp_poll_stop(c) : 0; }

static void hp_input(const hp_ctx_t* c, double t, double* u) {
  int i;
  if (c->hold) { for (i = 0; i < NU; ++i) u[i] = c->uh[i]; return; }
  switch (c->in_kind) {
    case HP_INPUT_SINE: { /* sine: A (NU), f (NU), phase (NU), offset (NU) */
      const double* A = c->in_data; const double* f = A + NU; const double* ph = f + NU; const double* off = ph + NU;
      for (i = 0; i < NU; ++i) u[i] = off[i] + A[i] * sin(2.0 * M_PI * f[i] * t + ph[i]);
      return; }
    case HP_INPUT_STEP: { /* step: A (NU), t0 (NU) */
      const double* A = c->in_data; const double* t0 = A + NU;
      for (i = 0; i < NU; ++i) u[i] = (t >= t0[i]) ? A[i] : 0.0;
      return; }
    case HP_INPUT_SAMPLED: case HP_INPUT_PIECEWISE_CONSTANT: { /* sampled / piecewise constant: ts (K), us (K x NU, row-major) */
      long K = c->in_n, lo = 0, hi;
      const double* ts = c->in_data; const double* us = ts + K;
      if (K <= 0) { for (i = 0; i < NU; ++i) u[i] = 0.0; return; }
      if (t <= ts[0] || K == 1) { for (i = 0; i < NU; ++i) u[i] = us[i]; return; }
      if (t >= ts[K - 1]) { for (i = 0; i < NU; ++i) u[i] = us[(K - 1) * NU + i]; return; }
      hi = K - 1; /* invariant ts[lo] <= t < ts[hi] */
      while (hi - lo > 1) { long mid = (lo + hi) / 2; if (ts[mid] <= t) lo = mid; else hi = mid; }
      if (c->in_kind == HP_INPUT_PIECEWISE_CONSTANT) { for (i = 0; i < NU; ++i) u[i] = us[lo * NU + i]; return; }
      { double s = (t - ts[lo]) / (ts[hi] - ts[lo]);
        for (i = 0; i < NU; ++i) u[i] = us[lo * NU + i] + s * (us[hi * NU + i] - us[lo * NU + i]); }
      return; }
    case HP_INPUT_MINIMUM_JERK: { /* minimum jerk (a step when T = 0), NU = 2n: r0 (n), r1 (n), t0 (n), T (n) -> r (n), dr/dt (n) */
      const int n = NU / 2;
      const double* r0 = c->in_data; const double* r1 = r0 + n; const double* t0 = r1 + n; const double* T = t0 + n;
      for (i = 0; i < n; ++i) {
        double tau, d = r1[i] - r0[i];
        if (T[i] > 0.0) {
          tau = (t - t0[i]) / T[i]; tau = tau < 0.0 ? 0.0 : (tau > 1.0 ? 1.0 : tau);
          u[n + i] = d * 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T[i];
        } else { tau = (t >= t0[i]) ? 1.0 : 0.0; u[n + i] = 0.0; }
        u[i] = r0[i] + d * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
      }
      return; }
    default: /* HP_INPUT_ZERO */
      for (i = 0; i < NU; ++i) u[i] = 0.0;
  }
}

static void hp_f(hp_ctx_t* c, double t, const double* x, double* dx) {
  hp_input(c, t, c->u);
  c->arg[0] = x; c->arg[1] = c->u; c->arg[2] = c->p;
  c->res[0] = dx;
  hp_rhs(c->arg, c->res, c->iw, c->w, 0);
  c->nfev++;
}

static int hp_finite(const double* x) {
  int i;
  for (i = 0; i < NX; ++i) if (!isfinite(x[i])) return 0;
  return 1;
}

/* 1 if every piston is strictly inside its stroke at x, else 0 with c->fail_cyl set (checked on
   accepted states only: rejected trial steps may leave the stroke harmlessly). */
static int hp_in_stroke(hp_ctx_t* c, const double* x) {
#if HP_STROKE_M > 0
  double r[HP_STROKE_M];
  int i;
  c->arg[0] = x; c->arg[1] = c->u; c->arg[2] = c->p;
  c->res[0] = r;
  hp_stroke(c->arg, c->res, c->iw, c->w, 0);
  for (i = 0; i < HP_STROKE_M; ++i) if (!(fabs(r[i]) < 1.0)) { c->fail_cyl = i; return 0; }
#else
  (void)c; (void)x;
#endif
  return 1;
}

/* Reduce the watched quantities at one output sample (t, x) into c->wsum: first, last, min, max,
   t_min, t_max, before_max, after_max, integral (trapezoid), index_max (summary.reduce_samples). */
static void hp_watch_sample(hp_ctx_t* c, double t, const double* x) {
#if HP_WATCH_N > 0
  double w[HP_WATCH_N];
  int i, n;
  if (!c->watch) return;
  n = c->watch == HP_WATCH_CHECK ? HP_CHECK_N : HP_WATCH_N;
  /* the check level reads the state only (positions, pressures, moment arms): no input to evaluate */
  if (c->watch != HP_WATCH_CHECK || HP_CHECK_USES_U) hp_input(c, t, c->u);
  c->arg[0] = x; c->arg[1] = c->u; c->arg[2] = c->p;
  c->res[0] = w;
  if (c->watch == HP_WATCH_CHECK) hp_check(c->arg, c->res, c->iw, c->w, 0);
  else hp_watch(c->arg, c->res, c->iw, c->w, 0);
  for (i = 0; i < n; ++i) {
    double* s = c->wsum + i * HP_NSTAT;
    if (c->nsamp == 0) {
      s[0] = s[1] = s[2] = s[3] = w[i]; s[4] = s[5] = t; s[6] = s[7] = NAN; s[8] = 0.0; s[9] = 0.0;
      c->pend[i] = 1;
    } else {
      s[8] += 0.5 * (t - c->tlast) * (w[i] + c->wlast[i]);
      s[1] = w[i];
      if (w[i] < s[2]) { s[2] = w[i]; s[4] = t; }
      if (w[i] > s[3]) { s[3] = w[i]; s[5] = t; s[6] = c->wlast[i]; s[7] = NAN; s[9] = (double)c->nsamp; c->pend[i] = 1; }
      else if (c->pend[i]) { s[7] = w[i]; c->pend[i] = 0; }
    }
    c->wlast[i] = w[i];
  }
  c->tlast = t;
  c->nsamp++;
#else
  (void)c; (void)t; (void)x;
#endif
}

/* Cubic Hermite interpolation on [ta, tb] from values and slopes at both ends. */
static void hp_hermite(double ta, double tb, const double* xa, const double* fa,
                       const double* xb, const double* fb, double t, double* out) {
  double h = tb - ta, s = (t - ta) / h, s2 = s * s, s3 = s2 * s;
  double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
  int i;
  for (i = 0; i < NX; ++i) out[i] = h00 * xa[i] + h10 * h * fa[i] + h01 * xb[i] + h11 * h * fb[i];
}

/* Emit outputs for t_eval in (ta, tb] (all of them up to tb, plus those at ta on the first call).
   Points within 1e-9 of a step of a grid point take the grid value exactly. */
static void hp_emit_fixed(hp_ctx_t* c, double ta, double tb, const double* xa, const double* fa,
                          const double* xb, const double* fb, long n_eval, const double* t_eval,
                          long* je, double* out, int last) {
  double tol = 1e-9 * (tb - ta);
  while (*je < n_eval && (t_eval[*je] <= tb + tol || last)) {
    double te = t_eval[*je];
    double* o = out + (*je) * NX;
    if (fabs(te - ta) <= tol) memcpy(o, xa, sizeof(double) * NX);
    else if (fabs(te - tb) <= tol) memcpy(o, xb, sizeof(double) * NX);
    else hp_hermite(ta, tb, xa, fa, xb, fb, te, o);
    hp_watch_sample(c, te, o);
    (*je)++;
  }
}

/* ------------------------------------------------------------------------ fixed step */
static void hp_rk4_step(hp_ctx_t* c, double t, double h, const double* x, const double* k1,
                        double* xn, double* k2, double* k3, double* k4, double* tmp) {
  int i;
  for (i = 0; i < NX; ++i) tmp[i] = x[i] + 0.5 * h * k1[i];
  hp_f(c, t + 0.5 * h, tmp, k2);
  for (i = 0; i < NX; ++i) tmp[i] = x[i] + 0.5 * h * k2[i];
  hp_f(c, t + 0.5 * h, tmp, k3);
  for (i = 0; i < NX; ++i) tmp[i] = x[i] + h * k3[i];
  hp_f(c, t + h, tmp, k4);
  for (i = 0; i < NX; ++i) xn[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
}

/* The component with the largest |v_i| (a scaled error: the one that forced the step down), the first
   non-finite one if any (HP_STAT_FAIL_COMPONENT). */
static long hp_worst(const double* v) {
  long i, k = 0; double best = -1.0;
  for (i = 0; i < NX; ++i) {
    if (!isfinite(v[i])) return i;
    if (fabs(v[i]) > best) { best = fabs(v[i]); k = i; }
  }
  return k;
}

/* Uniform grid t_k = t0 + k*dt, n_steps = ceil((t1 - t0)/dt - 1e-9) (the caller passes
   dt = duration/n, as the reference engine's grid). */
static int hp_fixed(hp_ctx_t* c, int abm, const double* x0, double t0, double t1, double dt,
                    long n_eval, const double* t_eval, double* out, long* nsteps_out) {
  double x[NX], xn[NX], f[NX], fn[NX], k2[NX], k3[NX], k4[NX], tmp[NX];
  double hist[4][NX]; /* f_n, f_{n-1}, f_{n-2}, f_{n-3} */
  long n_steps = (long)ceil((t1 - t0) / dt - 1e-9), k, je = 0;
  int i, status = 0;
  if (n_steps < 1) n_steps = 1;
  memcpy(x, x0, sizeof x);
  hp_f(c, t0, x, f);
  memcpy(hist[0], f, sizeof f);
  c->t_stop = t0;
  if (!c->start_checked && !hp_in_stroke(c, x)) { status = HP_STATUS_STROKE; n_steps = 0; }
  else if (!hp_finite(f)) { status = HP_STATUS_NON_FINITE; n_steps = 0; } /* the model or x0, not the step size */
  for (k = 0; k < n_steps; ++k) {
    if (hp_should_stop(c)) { status = HP_STATUS_INTERRUPTED; break; }
    double ta = t0 + k * dt;
    double tb = t0 + (k + 1) * dt;
    double h = tb - ta;
    if (!abm || k < 3) {
      hp_rk4_step(c, ta, h, x, f, xn, k2, k3, k4, tmp);
    } else {
      /* PECE: AB4 predictor, AM4 corrector, final evaluation (done below as fn) */
      for (i = 0; i < NX; ++i)
        tmp[i] = x[i] + h / 24.0 * (55.0 * hist[0][i] - 59.0 * hist[1][i] + 37.0 * hist[2][i] - 9.0 * hist[3][i]);
      hp_f(c, tb, tmp, k2);
      for (i = 0; i < NX; ++i)
        xn[i] = x[i] + h / 24.0 * (9.0 * k2[i] + 19.0 * hist[0][i] - 5.0 * hist[1][i] + hist[2][i]);
    }
    const int end = abm || k + 1 < n_steps || n_eval != 0 || !c->end_free;  /* someone reads f(tb, xn) */
    if (end) hp_f(c, tb, xn, fn);
    c->t_stop = tb;
    if (!hp_finite(xn)) { status = HP_STATUS_NON_FINITE; c->fail_comp = hp_worst(xn); memcpy(x, xn, sizeof x); *nsteps_out = k + 1; break; }
    if (!hp_in_stroke(c, xn)) { status = HP_STATUS_STROKE; *nsteps_out = k + 1; break; }
    if (end) {
      hp_emit_fixed(c, ta, tb, x, f, xn, fn, n_eval, t_eval, &je, out, k + 1 == n_steps);
      memmove(hist[1], hist[0], sizeof(double) * 3 * NX);
      memcpy(hist[0], fn, sizeof fn);
      memcpy(f, fn, sizeof f);
    }
    memcpy(x, xn, sizeof x);
    *nsteps_out = k + 1;
  }
  c->h_next = dt;
  memcpy(c->xend, x, sizeof x);
  for (; je < n_eval; ++je) for (i = 0; i < NX; ++i) out[je * NX + i] = NAN;
  return status;
}

/* ------------------------------------------------------------------------ adaptive ERK */
/* Tableaux as in scipy.integrate._ivp.rk (same digits, same order of operations where it matters). */
static const double RK45_C[6] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};
static const double RK45_A[6][5] = {
  {0, 0, 0, 0, 0},
  {1.0 / 5, 0, 0, 0, 0},
  {3.0 / 40, 9.0 / 40, 0, 0, 0},
  {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0},
  {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0},
  {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656}};
static const double RK45_B[6] = {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84};
static const double RK45_E[7] = {-71.0 / 57600, 0, 71.0 / 16695, -71.0 / 1920, 17253.0 / 339200, -22.0 / 525, 1.0 / 40};
static const double RK45_P[7][4] = {
  {1, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
  {0, 0, 0, 0},
  {0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933, 87487479700.0 / 32700410799},
  {0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
  {0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408, 701980252875.0 / 199316789632},
  {0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
  {0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423}};
static const double RK23_C[3] = {0.0, 1.0 / 2, 3.0 / 4};
static const double RK23_A[3][5] = {{0, 0, 0, 0, 0}, {1.0 / 2, 0, 0, 0, 0}, {0, 3.0 / 4, 0, 0, 0}};
static const double RK23_B[3] = {2.0 / 9, 1.0 / 3, 4.0 / 9};
static const double RK23_E[4] = {5.0 / 72, -1.0 / 12, -1.0 / 9, 1.0 / 8};
static const double RK23_P[4][4] = {{1, -4.0 / 3, 5.0 / 9, 0}, {0, 1, -2.0 / 3, 0}, {0, 4.0 / 3, -8.0 / 9, 0}, {0, -1, 1, 0}};

static double hp_rms(const double* v) {
  double s = 0.0; int i;
  for (i = 0; i < NX; ++i) s += v[i] * v[i];
  return sqrt(s) / sqrt((double)NX);
}

/* scipy.integrate._ivp.common.select_initial_step; exponent = 1 / (error-estimator order + 1) */
static double hp_initial_step(hp_ctx_t* c, double t0, double t1, const double* y, const double* f,
                              const double* atol, double rtol, double max_step, double exponent) {
  double sc[NX], tmp[NX], ynew[NX], f1[NX], d0, d1, d2, h0, h1, L = fabs(t1 - t0);
  int i;
  for (i = 0; i < NX; ++i) sc[i] = atol[i] + fabs(y[i]) * rtol;
  for (i = 0; i < NX; ++i) tmp[i] = y[i] / sc[i];
  d0 = hp_rms(tmp);
  for (i = 0; i < NX; ++i) tmp[i] = f[i] / sc[i];
  d1 = hp_rms(tmp);
  h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
  if (h0 > L) h0 = L;
  for (i = 0; i < NX; ++i) ynew[i] = y[i] + h0 * f[i];
  hp_f(c, t0 + h0, ynew, f1);
  for (i = 0; i < NX; ++i) tmp[i] = (f1[i] - f[i]) / sc[i];
  d2 = hp_rms(tmp) / h0;
  h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / fmax(d1, d2), exponent);
  return fmin(fmin(100 * h0, h1), fmin(L, max_step));
}


/* Shared by the adaptive loops (RK pairs and ROS23): the start, the checks at the head of every step,
   the bookkeeping of an accepted step and the end, written once. */

/* The first step size (given, or scipy's choice with the error exponent), then the status before the
   first step: HP_STATUS_STROKE outside the stroke, HP_STATUS_NON_FINITE a non-finite first derivative (the
   model or x0, not the step size), else HP_STATUS_OK; writes the outputs requested at t0 (record mode: the first point). */
static int hp_adaptive_start(hp_ctx_t* c, const double* y, const double* f, double t0, double t1,
                             double first_step, const double* atol, double rtol, double max_step, double exponent,
                             double* h_abs, int record, long cap, long n_eval, const double* t_eval, double* out,
                             double* t_rec, long* nrec, long* je) {
  int status = HP_STATUS_OK;
  /* A non-finite first derivative would make the first step NaN and the loop spin at t = NaN. */
  *h_abs = !hp_finite(f) ? 0.0 : first_step > 0 ? first_step
         : hp_initial_step(c, t0, t1, y, f, atol, rtol, max_step, exponent);
  c->t_stop = t0;
  if (!hp_in_stroke(c, y)) status = HP_STATUS_STROKE;
  else if (!hp_finite(f)) status = HP_STATUS_NON_FINITE;
  if (record && !c->cont) { if (cap > 0) { memcpy(out, y, sizeof(double) * NX); t_rec[0] = t0; } *nrec = 1; hp_watch_sample(c, t0, y); }
  while (status == HP_STATUS_OK && *je < n_eval && t_eval[*je] <= t0) {
    memcpy(out + *je * NX, y, sizeof(double) * NX); hp_watch_sample(c, t_eval[*je], y); (*je)++;
  }
  return status;
}

/* Head of every step: the step budget, signals / wall clock, and h clipped to [10 ulp of t, max_step].
   Returns HP_STATUS_OK to go on, else the status to stop with; *min_step is the smallest step allowed at t. */
static int hp_step_head(hp_ctx_t* c, long steps, long max_steps, double t, double max_step, double* h_abs,
                        double* min_step) {
  *min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
  if (steps >= max_steps) return HP_STATUS_MAX_STEPS;
  if (hp_should_stop(c)) return HP_STATUS_INTERRUPTED;
  if (*h_abs > max_step) *h_abs = max_step;
  else if (*h_abs < *min_step) *h_abs = *min_step;
  return HP_STATUS_OK;
}

/* An accepted step to t_new: the time reached, the stroke check (HP_STATUS_STROKE), and the record of the state. */
static int hp_step_accepted(hp_ctx_t* c, const double* ynew, double t_new, int record, long cap, double* out,
                            double* t_rec, long* nrec) {
  c->t_stop = t_new;
  if (!hp_in_stroke(c, ynew)) return HP_STATUS_STROKE;
  if (record) {
    if (*nrec < cap) { memcpy(out + *nrec * NX, ynew, sizeof(double) * NX); t_rec[*nrec] = t_new; }
    (*nrec)++;
    hp_watch_sample(c, t_new, ynew);
  }
  return HP_STATUS_OK;
}

/* After the loop: unreached outputs are NaN; record mode reports HP_STATUS_RECORD_FULL when the buffer was too small. */
static int hp_adaptive_end(int status, int record, long cap, long nrec, long* n_rec, long je, long n_eval,
                           double* out) {
  long k;
  for (; je < n_eval; ++je) for (k = 0; k < NX; ++k) out[je * NX + k] = NAN;
  if (record) { *n_rec = nrec; if (nrec > cap && status == HP_STATUS_OK) status = HP_STATUS_RECORD_FULL; }
  return status;
}

static int hp_erk(hp_ctx_t* c, int m45, const double* x0, double t0, double t1, double rtol,
                  const double* atol, double first_step, double max_step, long max_steps,
                  long n_eval, const double* t_eval, double* out, double* t_rec, long* n_rec,
                  long* nacc, long* nrej) {
  const int record = n_eval < 0;
  const long cap = record ? -n_eval : 0;
  long nrec = 0;
  const int S = m45 ? 6 : 3, ORD = m45 ? 4 : 3; /* stages; dense-output polynomial degree */
  const double (*A)[5] = m45 ? RK45_A : RK23_A;
  const double* Cc = m45 ? RK45_C : RK23_C;
  const double* B = m45 ? RK45_B : RK23_B;
  const double* E = m45 ? RK45_E : RK23_E;
  const double err_exp = m45 ? -1.0 / 5.0 : -1.0 / 3.0;
  double y[NX], ynew[NX], f[NX], K[7][NX], tmp[NX];
  double t = t0, h_abs;
  long je = 0, steps = 0;
  int i, s, j, status = 0;
  if (record) n_eval = 0;
  memcpy(y, x0, sizeof y);
  hp_f(c, t, y, f);
  status = hp_adaptive_start(c, y, f, t0, t1, first_step, atol, rtol, max_step, 1.0 / (ORD == 4 ? 5.0 : 3.0),
                             &h_abs, record, cap, n_eval, t_eval, out, t_rec, &nrec, &je);
  if (status) t = t1; /* skips the loop */
  while (t < t1) {
    double min_step, h = 0.0, t_new = t;
    int accepted = 0, rejected = 0;
    long culprit = -1;
    if ((status = hp_step_head(c, steps, max_steps, t, max_step, &h_abs, &min_step)) != 0) break;
    while (!accepted) {
      double err;
      if (h_abs < min_step) { status = HP_STATUS_STEP_UNDERFLOW; c->fail_comp = culprit; break; }
      h = h_abs; t_new = t + h;
      if (t_new > t1) t_new = t1;
      h = t_new - t; h_abs = fabs(h);
      memcpy(K[0], f, sizeof f);
      for (s = 1; s < S; ++s) {
        for (i = 0; i < NX; ++i) { double a = 0.0; for (j = 0; j < s; ++j) a += K[j][i] * A[s][j]; tmp[i] = y[i] + a * h; }
        hp_f(c, t + Cc[s] * h, tmp, K[s]);
      }
      for (i = 0; i < NX; ++i) { double a = 0.0; for (j = 0; j < S; ++j) a += K[j][i] * B[j]; ynew[i] = y[i] + h * a; }
      hp_f(c, t + h, ynew, K[S]);
      for (i = 0; i < NX; ++i) {
        double e = 0.0, scale = atol[i] + fmax(fabs(y[i]), fabs(ynew[i])) * rtol;
        for (j = 0; j <= S; ++j) e += K[j][i] * E[j];
        tmp[i] = e * h / scale;
      }
      err = hp_rms(tmp);
      culprit = hp_worst(tmp);
      if (err < 1.0) {
        double factor = (err == 0.0) ? 10.0 : fmin(10.0, 0.9 * pow(err, err_exp));
        if (rejected) factor = fmin(1.0, factor);
        h_abs *= factor;
        accepted = 1;
      } else {
        h_abs *= fmax(0.2, 0.9 * pow(err, err_exp));
        rejected = 1;
        (*nrej)++;
      }
    }
    if (!accepted) break;
    steps++;
    if ((status = hp_step_accepted(c, ynew, t_new, record, cap, out, t_rec, &nrec)) != 0) break;
    /* dense output on (t, t_new] */
    while (je < n_eval && t_eval[je] <= t_new) {
      double xx = (t_eval[je] - t) / h, pw[4], *o = out + je * NX;
      int r;
      pw[0] = xx; for (r = 1; r < ORD; ++r) pw[r] = pw[r - 1] * xx;
      for (i = 0; i < NX; ++i) {
        double acc = 0.0;
        for (r = 0; r < ORD; ++r) {
          double q = 0.0;
          for (j = 0; j <= S; ++j) q += K[j][i] * (m45 ? RK45_P[j][r] : RK23_P[j][r]);
          acc += q * pw[r];
        }
        o[i] = h * acc + y[i];
      }
      hp_watch_sample(c, t_eval[je], o);
      je++;
    }
    t = t_new;
    memcpy(y, ynew, sizeof y);
    memcpy(f, K[S], sizeof f);
  }
  *nacc = steps;
  c->h_next = h_abs;
  memcpy(c->xend, y, sizeof y);
  return hp_adaptive_end(status, record, cap, nrec, n_rec, je, n_eval, out);
}

/* ------------------------------------------------------------------------ Rosenbrock ROS23 */
#if HP_WITH_JAC
/* du/dt of the input (for the explicit time dependence f_t = f_u u'(t)). */
static void hp_input_rate(const hp_ctx_t* c, double t, double* du) {
  int i;
  for (i = 0; i < NU; ++i) du[i] = 0.0;
  if (c->in_kind == HP_INPUT_SINE) {
    const double* A = c->in_data; const double* f = A + NU; const double* ph = f + NU;
    for (i = 0; i < NU; ++i) du[i] = A[i] * 2.0 * M_PI * f[i] * cos(2.0 * M_PI * f[i] * t + ph[i]);
  } else if (c->in_kind == HP_INPUT_SAMPLED) {
    long K = c->in_n, lo = 0, hi = K - 1;
    const double* ts = c->in_data; const double* us = ts + K;
    if (K < 2 || t < ts[0] || t >= ts[K - 1]) return;
    while (hi - lo > 1) { long mid = (lo + hi) / 2; if (ts[mid] <= t) lo = mid; else hi = mid; }
    for (i = 0; i < NU; ++i) du[i] = (us[hi * NU + i] - us[lo * NU + i]) / (ts[hi] - ts[lo]);
  } else if (c->in_kind == HP_INPUT_MINIMUM_JERK) {
    const int n = NU / 2;
    const double* r0 = c->in_data; const double* r1 = r0 + n; const double* t0 = r1 + n; const double* T = t0 + n;
    for (i = 0; i < n; ++i) {
      double tau, d = r1[i] - r0[i];
      if (!(T[i] > 0.0)) continue;
      tau = (t - t0[i]) / T[i];
      if (tau <= 0.0 || tau >= 1.0) continue;
      du[i] = d * 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T[i];
      du[n + i] = d * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T[i] * T[i]);
    }
  }
}

/* J (NX x NX, column-major) = df/dx and Fu (NX x NU, column-major) = df/du at (t, x). */
static void hp_jac_eval(hp_ctx_t* c, double t, const double* x, double* J, double* Fu) {
  hp_input(c, t, c->u);
  c->arg[0] = x; c->arg[1] = c->u; c->arg[2] = c->p;
  c->res[0] = J; c->res[1] = Fu;
  hp_jac(c->arg, c->res, c->iw, c->w, 0);
  c->njev++;
}

/* Columns of J (column-major) that are not finite, replaced by central differences of f with a step
   relative to the component's tolerance scale. The exact Jacobian is infinite where a root has a zero
   argument (the exact orifice at zero pressure drop: a valve wide open against a stop drives the chamber
   to the supply pressure), and W = I - h d J then has no LU for any h: the step would collapse on a
   state the RHS handles perfectly well. A Rosenbrock step with a difference column there is still
   controlled by its error estimate. Returns the first column that stays non-finite, or -1. */
static long hp_jac_repair(hp_ctx_t* c, double t, const double* y, const double* atol, double rtol, double* J) {
  double yp[NX], fp[NX], fm[NX];
  long j, bad = -1;
  int i;
  for (j = 0; j < NX; ++j) {
    int ok = 1;
    for (i = 0; i < NX; ++i) if (!isfinite(J[i + j * NX])) { ok = 0; break; }
    if (ok) continue;
    { double scale = fmax(fabs(y[j]), atol[j] / fmax(rtol, 1e-300)), d = 1.49e-8 * (scale > 0.0 ? scale : 1.0);
      memcpy(yp, y, sizeof yp);
      yp[j] = y[j] + d; hp_f(c, t, yp, fp);
      yp[j] = y[j] - d; hp_f(c, t, yp, fm);
      for (i = 0; i < NX; ++i) J[i + j * NX] = (fp[i] - fm[i]) / (2.0 * d);
      for (i = 0; i < NX; ++i) if (!isfinite(J[i + j * NX]) && bad < 0) bad = j; }
  }
  return bad;
}

/* What every Rosenbrock step starts with (ROS23 and the RODAS family): the exact Jacobian J = df/dx,
   repaired where non-finite, and the time derivative T = f_t = (df/du) u'(t) of the held input.
   Returns the column that stays non-finite (named if the step collapses), or -1. */
static long hp_rosenbrock_head(hp_ctx_t* c, double t, const double* y, const double* atol, double rtol,
                               double* J, double* Fu, double* du, double* T) {
  long culprit;
  int i, j;
  hp_jac_eval(c, t, y, J, Fu);
  culprit = hp_jac_repair(c, t, y, atol, rtol, J);
  hp_input_rate(c, t, du);
  for (i = 0; i < NX; ++i) { double a = 0.0; for (j = 0; j < NU; ++j) a += Fu[i + j * NX] * du[j]; T[i] = a; }
  return culprit;
}

/* In-place LU with partial pivoting of a row-major NX x NX matrix; 0 if singular. */
static int hp_lu(double* A, int* piv) {
  int i, j, k;
  for (k = 0; k < NX; ++k) {
    int p = k; double best = fabs(A[k * NX + k]);
    for (i = k + 1; i < NX; ++i) if (fabs(A[i * NX + k]) > best) { best = fabs(A[i * NX + k]); p = i; }
    piv[k] = p;
    if (best == 0.0 || !isfinite(best)) return 0;
    if (p != k) for (j = 0; j < NX; ++j) { double tmp = A[k * NX + j]; A[k * NX + j] = A[p * NX + j]; A[p * NX + j] = tmp; }
    for (i = k + 1; i < NX; ++i) {
      double l = A[i * NX + k] / A[k * NX + k];
      A[i * NX + k] = l;
      for (j = k + 1; j < NX; ++j) A[i * NX + j] -= l * A[k * NX + j];
    }
  }
  return 1;
}

static void hp_lu_solve(const double* A, const int* piv, double* b) {
  int i, j;
  for (i = 0; i < NX; ++i) { int p = piv[i]; if (p != i) { double tmp = b[i]; b[i] = b[p]; b[p] = tmp; } }
  for (i = 1; i < NX; ++i) for (j = 0; j < i; ++j) b[i] -= A[i * NX + j] * b[j];
  for (i = NX - 1; i >= 0; --i) { for (j = i + 1; j < NX; ++j) b[i] -= A[i * NX + j] * b[j]; b[i] /= A[i * NX + i]; }
}

/* Shampine & Reichelt's modified Rosenbrock (2,3) pair (MATLAB ode23s): L-stable, exact Jacobian
   from the generated code, f_t from df/du u'(t); error norm as scipy (RMS of err / (atol + rtol max|y|)). */
static int hp_ros23(hp_ctx_t* c, const double* x0, double t0, double t1, double rtol,
                    const double* atol, double first_step, double max_step, long max_steps,
                    long n_eval, const double* t_eval, double* out, double* t_rec, long* n_rec,
                    long* nacc, long* nrej) {
  const int record = n_eval < 0;
  const long cap = record ? -n_eval : 0;
  const double d = 1.0 / (2.0 + sqrt(2.0)), e32 = 6.0 + sqrt(2.0);
  double y[NX], ynew[NX], F0[NX], F1[NX], F2[NX], k1[NX], k2[NX], k3[NX], T[NX], tmp[NX], du[NU1];
  double* J = (double*)malloc(sizeof(double) * NX * NX);
  double* W = (double*)malloc(sizeof(double) * NX * NX);
  double Fu[NX * NU1];
  int piv[NX];
  double t = t0, h_abs;
  long je = 0, steps = 0, nrec = 0;
  int i, j, status = 0;
  if (!J || !W) { free(J); free(W); return HP_STATUS_NO_MEMORY; }
  if (record) n_eval = 0;
  memcpy(y, x0, sizeof y);
  hp_f(c, t, y, F0);
  /* error-estimator order 2, as scipy would choose for a (2,3) pair */
  status = hp_adaptive_start(c, y, F0, t0, t1, first_step, atol, rtol, max_step, 1.0 / 3.0, &h_abs, record, cap,
                             n_eval, t_eval, out, t_rec, &nrec, &je);
  if (status) t = t1; /* skips the loop */
  while (t < t1) {
    double min_step, h = 0.0, t_new = t;
    int accepted = 0, rejected = 0;
    long culprit = -1;
    if ((status = hp_step_head(c, steps, max_steps, t, max_step, &h_abs, &min_step)) != 0) break;
    culprit = hp_rosenbrock_head(c, t, y, atol, rtol, J, Fu, du, T);
    while (!accepted) {
      double err;
      if (h_abs < min_step) { status = HP_STATUS_STEP_UNDERFLOW; c->fail_comp = culprit; break; }
      h = h_abs; t_new = t + h;
      if (t_new > t1) t_new = t1;
      h = t_new - t; h_abs = fabs(h);
      for (i = 0; i < NX; ++i) for (j = 0; j < NX; ++j) W[i * NX + j] = (i == j ? 1.0 : 0.0) - h * d * J[i + j * NX];
      if (!hp_lu(W, piv)) { h_abs *= 0.5; rejected = 1; (*nrej)++; continue; }
      for (i = 0; i < NX; ++i) k1[i] = F0[i] + h * d * T[i];
      hp_lu_solve(W, piv, k1);
      for (i = 0; i < NX; ++i) tmp[i] = y[i] + 0.5 * h * k1[i];
      hp_f(c, t + 0.5 * h, tmp, F1);
      for (i = 0; i < NX; ++i) k2[i] = F1[i] - k1[i];
      hp_lu_solve(W, piv, k2);
      for (i = 0; i < NX; ++i) { k2[i] += k1[i]; ynew[i] = y[i] + h * k2[i]; }
      hp_f(c, t_new, ynew, F2);
      for (i = 0; i < NX; ++i) k3[i] = F2[i] - e32 * (k2[i] - F1[i]) - 2.0 * (k1[i] - F0[i]) + h * d * T[i];
      hp_lu_solve(W, piv, k3);
      for (i = 0; i < NX; ++i) {
        double scale = atol[i] + fmax(fabs(y[i]), fabs(ynew[i])) * rtol;
        tmp[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i]) / scale;
      }
      err = hp_rms(tmp);
      culprit = hp_worst(tmp);
      if (err <= 1.0 && hp_finite(ynew)) {
        double factor = (err == 0.0) ? 5.0 : fmin(5.0, 0.8 * pow(err, -1.0 / 3.0));
        if (rejected) factor = fmin(1.0, factor);
        h_abs *= factor;
        accepted = 1;
      } else {
        h_abs *= (isfinite(err) ? fmax(0.2, 0.8 * pow(err, -1.0 / 3.0)) : 0.2);
        rejected = 1;
        (*nrej)++;
      }
    }
    if (!accepted) break;
    steps++;
    if ((status = hp_step_accepted(c, ynew, t_new, record, cap, out, t_rec, &nrec)) != 0) break;
    while (je < n_eval && t_eval[je] <= t_new) { /* the method's own continuous extension */
      double s_ = (t_eval[je] - t) / h, *o = out + je * NX;
      double a1 = s_ * (1.0 - s_) / (1.0 - 2.0 * d), a2 = s_ * (s_ - 2.0 * d) / (1.0 - 2.0 * d);
      for (i = 0; i < NX; ++i) o[i] = y[i] + h * (a1 * k1[i] + a2 * k2[i]);
      hp_watch_sample(c, t_eval[je], o);
      je++;
    }
    t = t_new;
    memcpy(y, ynew, sizeof y);
    memcpy(F0, F2, sizeof F0);
  }
  free(J); free(W);
  *nacc = steps;
  c->h_next = h_abs;
  memcpy(c->xend, y, sizeof y);
  return hp_adaptive_end(status, record, cap, nrec, n_rec, je, n_eval, out);
}

/* ------------------------------------------------------------------------ Rosenbrock RODAS4, RODAS4P2 */
/* Six-stage, stiffly accurate, L-stable Rosenbrock methods of order 4 with gamma = 1/4, in the
   transformed form of Hairer's rodas.f: stage i solves
     (I - h gamma J) k_i = h gamma (f(t + c_i h, y + sum_j a_ij k_j) + sum_j C_ij / h k_j + h d_i f_t),
   W scaled as in hp_ros23. The last two stages are evaluated at t + h; the argument of the sixth is the
   embedded order-3 solution and its increment k_6 is the error estimate (y1 = that argument + k_6).
   Continuous extension of order 3: y(t + s h) = (1 - s) y0 + s (y1 + (1 - s) (D2 + s D3)),
   D2 = sum_j H_2j k_j, D3 = sum_j H_3j k_j.
   RODAS4: Hairer & Wanner, Solving ODEs II, section VI.4 (rodas.f, ROCOE with METH = 1; the digits of
   OrdinaryDiffEq.jl's Rodas4Tableau). RODAS4P2: Steinebach, "Improvement of Rosenbrock-Wanner method
   RODASP", Progress in Differential-Algebraic Equations II (2020) (OrdinaryDiffEq.jl's RODAS4P2A/C/c/d/H):
   its stages also satisfy the conditions of the Prothero-Robinson problem, so it keeps its order where a
   stiff mode is driven by the input (the oil columns under a sine valve command), where RODAS4 drops to
   order 2 (tests/unit/engines/test_rodas.py). */
typedef struct {
  double c[6], d[6], a[6][5], cc[6][5], hd[2][5];
} hp_rodas_tableau_t;
static const hp_rodas_tableau_t RODAS4_TAB = {
  {0.0, 0.386, 0.21, 0.63, 1.0, 1.0},
  {0.25, -0.1043, 0.1035, -0.03620000000000023, 0.0, 0.0},
  {{0, 0, 0, 0, 0},
   {1.544, 0, 0, 0, 0},
   {0.9466785280815826, 0.2557011698983284, 0, 0, 0},
   {3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0},
   {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 0},
   {1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950, 1.0}},
  {{0, 0, 0, 0, 0},
   {-5.6688, 0, 0, 0, 0},
   {-2.430093356833875, -0.2063599157091915, 0, 0, 0},
   {-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0},
   {7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160, 0},
   {8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054}},
  {{10.12623508344586, -7.487995877610167, -34.80091861555747, -7.992771707568823, 1.025137723295662},
   {-0.6762803392801253, 6.087714651680015, 16.43084320892478, 24.76722511418386, -6.594389125716872}}};
static const hp_rodas_tableau_t RODAS4P2_TAB = {
  {0.0, 0.75, 0.321448134013046, 0.519745732277726, 1.0, 1.0},
  {0.25, -0.5, -0.189532918363016, 0.085612108792769, 0.0, 0.0},
  {{0, 0, 0, 0, 0},
   {3.0, 0, 0, 0, 0},
   {0.906377755268814, -0.189707390391685, 0, 0, 0},
   {3.758617027739064, 1.161741776019525, -0.849258085312803, 0, 0},
   {7.089566927282776, 4.573591406461604, -8.423496976860259, -0.959280113459775, 0},
   {7.089566927282776, 4.573591406461604, -8.423496976860259, -0.959280113459775, 1.0}},
  {{0, 0, 0, 0, 0},
   {-12.0, 0, 0, 0, 0},
   {-6.354581592719008, 0.338972550544623, 0, 0, 0},
   {-8.575016317114033, -7.606483992117508, 12.224997650124820, 0, 0},
   {-5.888975457523102, -8.157396617841821, 24.805546872612922, 12.790401512796979, 0},
   {-4.408651676063871, -6.692003137674639, 24.625568527593117, 16.627521966636085, -5.714285714285718}},
  {{-5.323528268423303, -10.042123754867493, 17.175254928256965, -5.079931171878093, -0.016185991706112},
   {6.984505741529879, 6.914061169603662, -0.849178943070653, 18.104410789349338, -3.516963011559032}}};
#ifndef HP_RODAS_TAB
#define HP_RODAS_TAB RODAS4P2_TAB
#endif

static int hp_rodas(hp_ctx_t* c, const hp_rodas_tableau_t* tb, const double* x0, double t0, double t1, double rtol,
                     const double* atol, double first_step, double max_step, long max_steps,
                     long n_eval, const double* t_eval, double* out, double* t_rec, long* n_rec,
                     long* nacc, long* nrej) {
  const int record = n_eval < 0;
  const long cap = record ? -n_eval : 0;
  const double g = 0.25; /* gamma of both tableaus */
  double y[NX], ynew[NX], F0[NX], Fs[NX], K[6][NX], T[NX], tmp[NX], du[NU1], D2[NX], D3[NX];
  double* J = (double*)malloc(sizeof(double) * NX * NX);
  double* W = (double*)malloc(sizeof(double) * NX * NX);
  double Fu[NX * NU1];
  int piv[NX];
  double t = t0, h_abs, err_old = 1e-4, h_old = 0.0;
  long je = 0, steps = 0, nrec = 0;
  int i, j, s, status = 0, have_old = 0;
  if (!J || !W) { free(J); free(W); return HP_STATUS_NO_MEMORY; }
  if (record) n_eval = 0;
  memcpy(y, x0, sizeof y);
  hp_f(c, t, y, F0);
  /* error-estimator order 3 */
  status = hp_adaptive_start(c, y, F0, t0, t1, first_step, atol, rtol, max_step, 1.0 / 4.0, &h_abs, record, cap,
                             n_eval, t_eval, out, t_rec, &nrec, &je);
  if (status) t = t1; /* skips the loop */
  while (t < t1) {
    double min_step, h = 0.0, t_new = t;
    int accepted = 0, rejected = 0;
    long culprit = -1;
    if ((status = hp_step_head(c, steps, max_steps, t, max_step, &h_abs, &min_step)) != 0) break;
    culprit = hp_rosenbrock_head(c, t, y, atol, rtol, J, Fu, du, T);
    while (!accepted) {
      double err, hg;
      int ok = 1;
      if (h_abs < min_step) { status = HP_STATUS_STEP_UNDERFLOW; c->fail_comp = culprit; break; }
      h = h_abs; t_new = t + h;
      if (t_new > t1) t_new = t1;
      h = t_new - t; h_abs = fabs(h); hg = h * g;
      for (i = 0; i < NX; ++i) for (j = 0; j < NX; ++j) W[i * NX + j] = (i == j ? 1.0 : 0.0) - hg * J[i + j * NX];
      if (!hp_lu(W, piv)) { h_abs *= 0.5; rejected = 1; (*nrej)++; continue; }
      for (s = 0; s < 6; ++s) {
        const double* Fst = F0;
        if (s > 0) {
          for (i = 0; i < NX; ++i) { double a = y[i]; for (j = 0; j < s; ++j) a += tb->a[s][j] * K[j][i]; tmp[i] = a; }
          hp_f(c, t + tb->c[s] * h, tmp, Fs);
          if (!hp_finite(Fs)) { ok = 0; break; }
          Fst = Fs;
        }
        for (i = 0; i < NX; ++i) {
          double a = Fst[i] + h * tb->d[s] * T[i];
          for (j = 0; j < s; ++j) a += tb->cc[s][j] / h * K[j][i];
          K[s][i] = hg * a;
        }
        hp_lu_solve(W, piv, K[s]);
      }
      if (ok) {
        for (i = 0; i < NX; ++i) ynew[i] = tmp[i] + K[5][i];  /* tmp: the stage-6 argument, the embedded solution */
        for (i = 0; i < NX; ++i) {
          double scale = atol[i] + fmax(fabs(y[i]), fabs(ynew[i])) * rtol;
          tmp[i] = K[5][i] / scale;
        }
        err = hp_rms(tmp);
        culprit = hp_worst(tmp);
      } else err = INFINITY;
      if (err <= 1.0 && hp_finite(ynew)) {
        /* Gustafsson's predictive controller (as rodas.f): fewer rejections where the error grows */
        double factor = (err == 0.0) ? 6.0 : fmin(6.0, 0.9 * pow(err, -0.25));
        if (have_old && err > 0.0) {
          double fp = 0.9 * (h / h_old) * pow(err * err / err_old, -0.25);
          factor = fmin(factor, fmin(6.0, fp));
        }
        factor = fmax(factor, 0.2);
        if (rejected) factor = fmin(1.0, factor);
        h_old = h; err_old = fmax(1e-2, err); have_old = 1;
        h_abs *= factor;
        accepted = 1;
      } else {
        h_abs *= (isfinite(err) ? fmax(0.2, 0.9 * pow(err, -0.25)) : 0.2);
        rejected = 1;
        (*nrej)++;
      }
    }
    if (!accepted) break;
    steps++;
    if ((status = hp_step_accepted(c, ynew, t_new, record, cap, out, t_rec, &nrec)) != 0) break;
    if (je < n_eval && t_eval[je] <= t_new) {
      for (i = 0; i < NX; ++i) {
        double a2 = 0.0, a3 = 0.0;
        for (j = 0; j < 5; ++j) { a2 += tb->hd[0][j] * K[j][i]; a3 += tb->hd[1][j] * K[j][i]; }
        D2[i] = a2; D3[i] = a3;
      }
      while (je < n_eval && t_eval[je] <= t_new) { /* the method's own continuous extension */
        double s_ = (t_eval[je] - t) / h, *o = out + je * NX;
        for (i = 0; i < NX; ++i) o[i] = (1.0 - s_) * y[i] + s_ * (ynew[i] + (1.0 - s_) * (D2[i] + s_ * D3[i]));
        hp_watch_sample(c, t_eval[je], o);
        je++;
      }
    }
    t = t_new;
    memcpy(y, ynew, sizeof y);
    if (t < t1) hp_f(c, t, y, F0);   /* not stiffly "first same as last": y1 is no stage argument */
  }
  free(J); free(W);
  *nacc = steps;
  c->h_next = h_abs;
  memcpy(c->xend, y, sizeof y);
  return hp_adaptive_end(status, record, cap, nrec, n_rec, je, n_eval, out);
}
#endif

/* ------------------------------------------------------------------------ one design */
static int hp_method(hp_ctx_t* c, int method, const double* x0, double t0, double t1, double dt, double rtol,
                     const double* atol, double first_step, double max_step, long max_steps, long n_eval,
                     const double* t_eval, double* out, double* t_rec, long* nrec, long* nacc, long* nrej) {
  if (method == HP_METHOD_RK4 || method == HP_METHOD_ABM4)
    return hp_fixed(c, method == HP_METHOD_ABM4, x0, t0, t1, dt, n_eval, t_eval, out, nacc);
  if (method == HP_METHOD_ROS23) {
#if HP_WITH_JAC
    return hp_ros23(c, x0, t0, t1, rtol, atol, first_step, max_step, max_steps, n_eval, t_eval, out, t_rec, nrec,
                    nacc, nrej);
#else
    return HP_STATUS_NOT_COMPILED;
#endif
  }
  if (method == HP_METHOD_RODAS4 || method == HP_METHOD_RODAS4P2) {
#if HP_WITH_JAC
    return hp_rodas(c, method == HP_METHOD_RODAS4 ? &RODAS4_TAB : &RODAS4P2_TAB, x0, t0, t1, rtol, atol, first_step,
                    max_step, max_steps, n_eval, t_eval, out, t_rec, nrec, nacc, nrej);
#else
    return HP_STATUS_NOT_COMPILED;
#endif
  }
  if (method != HP_METHOD_RK45 && method != HP_METHOD_RK23) return HP_STATUS_NOT_COMPILED;
  return hp_erk(c, method == HP_METHOD_RK45, x0, t0, t1, rtol, atol, first_step, max_step, max_steps, n_eval, t_eval, out, t_rec,
                nrec, nacc, nrej);
}

/* A sampled controller: at t_k = t0 + k T_s the state jumps to hp_update(x, u(t_k), p) (its held command
   and integrators), then the method integrates to t_{k+1}. Outputs at t_k show the state after the jump;
   a fixed-step method takes the largest step <= dt that divides the sample period. */
static int hp_sampled(hp_ctx_t* c, int method, const double* x0, double t0, double t1, double dt, double rtol,
                      const double* atol, double first_step, double max_step, long max_steps, long n_eval,
                      const double* t_eval, double* out, double period, long* nacc, long* nrej) {
#if HP_WITH_UPDATE
  double x[NX];
  long K = (long)ceil((t1 - t0) / period - 1e-9), k, je0 = 0, i;
  int st = HP_STATUS_OK;
  if (K < 1) K = 1;
  memcpy(x, x0, sizeof x);
  for (k = 0; k < K && st == HP_STATUS_OK; ++k) {
    const double ta = t0 + k * period, tb = (k + 1 == K) ? t1 : t0 + (k + 1) * period;
    long je1 = je0, a = 0, r = 0, nr = 0;
    double h = dt;
    hp_input(c, ta, c->u);
    c->arg[0] = x; c->arg[1] = c->u; c->arg[2] = c->p; c->res[0] = x;
    hp_update(c->arg, c->res, c->iw, c->w, 0);
    while (je1 < n_eval && (k + 1 == K || t_eval[je1] < tb)) je1++;
    if (method == HP_METHOD_RK4 || method == HP_METHOD_ABM4) { long n = (long)ceil((tb - ta) / dt - 1e-9); h = (tb - ta) / (double)(n < 1 ? 1 : n); }
    st = hp_method(c, method, x, ta, tb, h, rtol, atol, first_step, max_step, max_steps - *nacc, je1 - je0,
                   t_eval + je0, out + je0 * NX, NULL, &nr, &a, &r);
    *nacc += a; *nrej += r;
    memcpy(x, c->xend, sizeof x);
    je0 = je1;
  }
  for (; je0 < n_eval; ++je0) for (i = 0; i < NX; ++i) out[je0 * NX + i] = NAN;
  return st;
#else
  (void)c; (void)method; (void)x0; (void)t0; (void)t1; (void)dt; (void)rtol; (void)atol; (void)first_step;
  (void)max_step; (void)max_steps; (void)n_eval; (void)t_eval; (void)out; (void)period; (void)nacc; (void)nrej;
  return HP_STATUS_NOT_COMPILED;
#endif
}

/* A piecewise-constant input (a zero-order hold): the method integrates from knot to knot, the knot's value
   held on the closed segment (a discontinuity is never stepped over, and every stage of a step sees the value
   the segment began with), the state and an adaptive method's step size carried from one segment to the next.
   A step of hp.Simulator.step is one such segment, so N steps equal one run of the same knots bit for bit.
   Outputs at a knot are the state there (written once, by the segment it starts). */
static int hp_held(hp_ctx_t* c, int method, const double* x0, double t0, double t1, double dt, double rtol,
                   const double* atol, double first_step, double max_step, long max_steps, long n_eval,
                   const double* t_eval, double* out, double* t_rec, long* nrec, long* nacc, long* nrej) {
  const int record = n_eval < 0;
  const long cap = record ? -n_eval : 0, n_out = record ? 0 : n_eval;
  const long K = c->in_n;
  const double* ts = c->in_data;
  double x[NX], ta = t0, h0 = first_step, spare_x[NX], spare_t[1];
  long k = 0, je0 = 0, rec = 0, i;
  int st = HP_STATUS_OK;
  while (k < K && ts[k] <= t0) k++;   /* the first knot after t0 */
  memcpy(x, x0, sizeof x);
  for (;;) {
    const int last = !(k < K && ts[k] < t1);
    const double tb = last ? t1 : ts[k];
    long je1 = je0, a = 0, r = 0, nr = 0;
    double h = dt;
    c->hold = 0;
    hp_input(c, ta, c->uh);   /* the value on [ta, tb] */
    c->hold = 1;
    while (je1 < n_out && (last || t_eval[je1] < tb)) je1++;
    if (method == HP_METHOD_RK4 || method == HP_METHOD_ABM4) { long n = (long)ceil((tb - ta) / dt - 1e-9); h = (tb - ta) / (double)(n < 1 ? 1 : n); }
    /* record mode with the buffer full: the steps are still counted (into a spare slot) */
    st = hp_method(c, method, x, ta, tb, h, rtol, atol, h0, max_step, max_steps - *nacc,
                   record ? -(cap > rec ? cap - rec : 1) : je1 - je0, t_eval + je0,
                   record ? (rec < cap ? out + rec * NX : spare_x) : out + je0 * NX,
                   record ? (rec < cap ? t_rec + rec : spare_t) : NULL, &nr, &a, &r);
    *nacc += a; *nrej += r; rec += nr;
    if (record && st == HP_STATUS_RECORD_FULL) st = HP_STATUS_OK;   /* counted over the whole run below */
    memcpy(x, c->xend, sizeof x);
    h0 = c->h_next;
    je0 = je1;
    c->cont = 1;
    if (st != HP_STATUS_OK || last) break;
    ta = tb; k++;
  }
  c->hold = 0; c->cont = 0;
  memcpy(c->xend, x, sizeof x);
  for (i = je0 * NX; i < n_out * NX; ++i) out[i] = NAN;
  if (record) { *nrec = rec; if (rec > cap && st == HP_STATUS_OK) st = HP_STATUS_RECORD_FULL; }
  return st;
}

/* ------------------------------------------------------------------------ environments in vector lanes */
#if HP_LANES > 0
/* HP_LANES > 0 (kernels for hp.Simulator with many environments): HP_W environments of a control period
   stepped together, one per lane of GCC vector types, through hp_rhs_lanes / hp_stroke_lanes (hp_lanes_gen.c,
   generated by hydropin/engines/compiled/lanes.py from the same casadi functions). Each lane performs the
   operations of the scalar path (hp_held -> hp_fixed with RK4 and no output samples) in the same order, so an
   environment ends bit for bit where it ends stepped alone: same state, statistics and failure. */
#define HP_W HP_LANES
typedef double hpv __attribute__((vector_size(8 * HP_W)));
typedef long long hpm __attribute__((vector_size(8 * HP_W)));
#define HPV_ZERO ((hpv){0})
/* The unit is compiled for the CPU's vector instructions (toolchain.lane_target: AVX-512 or AVX2 where it has
   them), never with FMA, which would round differently from the scalar path. Every vector helper is inlined
   into its caller (gcc keeps a helper out of line under a function of another optimisation level). */
#define HPV_INLINE static inline __attribute__((always_inline))
HPV_INLINE hpv hpv_ld(const double* a) { hpv v; memcpy(&v, a, sizeof v); return v; }
HPV_INLINE void hpv_st(double* a, hpv v) { memcpy(a, &v, sizeof v); }
HPV_INLINE hpv hpv_splat(double a) { hpv v; int l; for (l = 0; l < HP_W; ++l) v[l] = a; return v; }
/* m ? a : b by bits (m: all ones or all zeros per lane, as a vector comparison gives) */
HPV_INLINE hpv hpv_sel(hpm m, hpv a, hpv b) { return (hpv)(((hpm)a & m) | ((hpm)b & ~m)); }
HPV_INLINE hpv hpv_b(hpm m) { return hpv_sel(m, hpv_splat(1.0), HPV_ZERO); }   /* C's 1 / 0 of a comparison */
HPV_INLINE hpv hpv_fabs(hpv a) { return (hpv)((hpm)a & ~(hpm)hpv_splat(-0.0)); }
/* whether every / some lane of a mask (all ones or all zeros per lane) is set: one instruction for the lanes' sign
   bits where the unit is built for AVX or AVX-512 (toolchain.lane_target), else lane by lane */
#if defined(__AVX__) && HP_W == 4
HPV_INLINE int hpv_all(hpm m) { return _mm256_movemask_pd((__m256d)m) == 0xF; }
HPV_INLINE int hpv_any(hpm m) { return _mm256_movemask_pd((__m256d)m) != 0; }
#elif defined(__AVX512DQ__) && HP_W == 8
HPV_INLINE int hpv_all(hpm m) { return _mm512_movepi64_mask((__m512i)m) == 0xFF; }
HPV_INLINE int hpv_any(hpm m) { return _mm512_movepi64_mask((__m512i)m) != 0; }
#else
HPV_INLINE int hpv_all(hpm m) { int l; for (l = 0; l < HP_W; ++l) if (!m[l]) return 0; return 1; }
HPV_INLINE int hpv_any(hpm m) { int l; for (l = 0; l < HP_W; ++l) if (m[l]) return 1; return 0; }
#endif
/* casadi_sign: x < 0 ? -1 : x > 0 ? 1 : x (zero and NaN give themselves) */
HPV_INLINE hpv hpv_sign(hpv a) { return hpv_sel(a < 0.0, hpv_splat(-1.0), hpv_sel(a > 0.0, hpv_splat(1.0), a)); }
/* hp_sincos of hp_math.h on lanes, with its operations: the same reduction rounds (a lane that needs no
   further round keeps its values, by selection), the same kernels, the same quadrant choice. */
HP_SC_KERNELS(HPV_INLINE, hpv_sc_kernels, hpv)
HPV_INLINE void hpv_sincos(hpv x, hpv* s, hpv* c) {
  hpv t, fn, r, w, y0, y1, ks, kc, sa, ca;
  hpm n, ex, ey, m2;
  if (!hpv_all(hpv_fabs(x) < HP_SC_LIMIT)) { /* a large, infinite or NaN lane: lane by lane */
    int l;
    for (l = 0; l < HP_W; ++l) hp_sincos(x[l], &(*s)[l], &(*c)[l]);
    return;
  }
  t = x * HP_INVPIO2 + HP_SC_TOINT;
  fn = t - HP_SC_TOINT;
  n = (hpm)t & 3;
  r = x - fn * HP_PIO2_1;
  w = fn * HP_PIO2_1T;
  y0 = r - w;
  ex = ((hpm)x >> 52) & 0x7ff;
  ey = ((hpm)y0 >> 52) & 0x7ff;
  m2 = (ex - ey) > 16;
  if (hpv_any(m2)) {
    hpv tt = r, w2 = fn * HP_PIO2_2, r2 = tt - w2, y2;
    hpm m3;
    w2 = fn * HP_PIO2_2T - ((tt - r2) - w2);
    y2 = r2 - w2;
    m3 = m2 & ((ex - (((hpm)y2 >> 52) & 0x7ff)) > 49);
    if (hpv_any(m3)) {
      hpv t3 = r2, w3 = fn * HP_PIO2_3, r3 = t3 - w3;
      w3 = fn * HP_PIO2_3T - ((t3 - r3) - w3);
      r2 = hpv_sel(m3, r3, r2);
      w2 = hpv_sel(m3, w3, w2);
      y2 = hpv_sel(m3, r3 - w3, y2);
    }
    r = hpv_sel(m2, r2, r);
    w = hpv_sel(m2, w2, w);
    y0 = hpv_sel(m2, y2, y0);
  }
  y1 = (r - y0) - w;
  hpv_sc_kernels(y0, y1, &ks, &kc);
  sa = hpv_sel((n & 1) != 0, kc, ks);
  ca = hpv_sel((n & 1) != 0, ks, kc);
  *s = hpv_sel((n & 2) != 0, -sa, sa);
  *c = hpv_sel(((n + 1) & 2) != 0, -ca, ca);
}
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#include "hp_lanes_gen.c"
#pragma GCC diagnostic pop

/* The environments one lane call advances: HP_G vectors of HP_W. An array of n entries per environment is an
   (HP_G, n, HP_W) block: entry i of slot s (vector s / HP_W, lane s % HP_W) at [(s / HP_W * n + i) * HP_W + s % HP_W]. */
#define HP_G HP_LANE_G
#define HP_GW (HP_G * HP_W)
static void hp_lane_get(const double* a, int n, int s, double* v) {
  int i; a += (s / HP_W) * n * HP_W + s % HP_W;
  for (i = 0; i < n; ++i) v[i] = a[i * HP_W];
}
static void hp_lane_put(double* a, int n, int s, const double* v) {
  int i; a += (s / HP_W) * n * HP_W + s % HP_W;
  for (i = 0; i < n; ++i) a[i * HP_W] = v[i];
}

/* x (HP_G, NX, HP_W), u (HP_G, NU, HP_W), p (HP_G, NP, HP_W) -> dx (HP_G, NX, HP_W) */
static void hp_f_lanes(const double* x, const double* u, const double* p, double* dx) {
  const double* arg[3] = {x, u, p};
  double* res[1] = {dx};
  hp_rhs_lanes(arg, res);
}

/* fin[s]: every entry of slot s of the (HP_G, NX, HP_W) block a is finite (x - x is 0 for finite x only). */
HPV_INLINE void hpv_finite_slots(const double* a, int* fin) {
  int g, i, l;
  for (g = 0; g < HP_G; ++g) {
    hpm m = HPV_ZERO == 0.0;   /* all ones */
    for (i = 0; i < NX; ++i) { hpv v = hpv_ld(a + (g * NX + i) * HP_W); m &= (v - v) == 0.0; }
    for (l = 0; l < HP_W; ++l) fin[g * HP_W + l] = m[l] != 0;
  }
}

/* Every slot's stroke check (hp_in_stroke, slot by slot): ok[s] = 0 and cyl[s] the first cylinder past an end
   cap where slot s left its stroke. */
static void hp_stroke_check_lanes(const double* x, const double* u, const double* p, int* ok, long* cyl) {
  int s;
  for (s = 0; s < HP_GW; ++s) { ok[s] = 1; cyl[s] = -1; }
#if HP_STROKE_M > 0
  {
    double r[HP_STROKE_M * HP_GW];
    const double* arg[3] = {x, u, p};
    double* res[1] = {r};
    int i;
    hp_stroke_lanes(arg, res);
    for (s = 0; s < HP_GW; ++s)
      for (i = 0; i < HP_STROKE_M; ++i)
        if (!(fabs(r[((s / HP_W) * HP_STROKE_M + i) * HP_W + s % HP_W]) < 1.0)) { ok[s] = 0; cyl[s] = i; break; }
  }
#else
  (void)x; (void)u; (void)p;
#endif
}

/* The environments idx[0..HP_GW) of a held RK4 period with no output samples (the conditions hp_run checks),
   advanced together; writes their rows of x_end, h_carry, stats and t_stop as hp_run does. An environment may
   fill several slots (the last, incomplete call): its slots compute the same bits and write the same rows. */
static void hp_rk4_lanes(hp_ctx_t* c, const hp_options_t* o, const double* x0, const long* idx, long* stats,
                         double* t_stop) {
  enum { N = NX * HP_GW };
  double x[N], f[N], fn[N], xn[N], k2[N], k3[N], k4[N], tmp[N], U[NU1 * HP_GW], P[(NP > 0 ? NP : 1) * HP_GW],
      ts[HP_GW];
  long nfev[HP_GW], nsteps[HP_GW], fcyl[HP_GW], fcomp[HP_GW], cyl[HP_GW], k, n_steps;
  int status[HP_GW], live[HP_GW], ok[HP_GW], fin[HP_GW], s, g, i, any;
  const double t0 = o->t0, t1 = o->t1;
  double h, v[NX];
  /* hp_held's step for RK4 (the segment is the whole period), then hp_fixed's grid on it */
  n_steps = (long)ceil((t1 - t0) / o->dt - 1e-9);
  h = (t1 - t0) / (double)(n_steps < 1 ? 1 : n_steps);
  n_steps = (long)ceil((t1 - t0) / h - 1e-9);
  if (n_steps < 1) n_steps = 1;
  /* the parameters in lanes: the caller's layout for consecutive designs from a multiple of HP_W (no copy), else
     copied here */
  const double* Pl = (o->p_lanes && idx[0] % HP_W == 0 && idx[HP_GW - 1] == idx[0] + HP_GW - 1)
                         ? o->p_lanes + (idx[0] / HP_W) * NP * HP_W : P;
  for (s = 0; s < HP_GW; ++s) {
    const double* data = o->in_data + (o->in_stride > 0 ? idx[s] * o->in_stride : 0);
    hp_lane_put(x, NX, s, x0 + idx[s] * NX);
    hp_lane_put(U, NU, s, data + 1);   /* the knot's value: one knot at or before t0 (hp_run checked) */
    if (Pl == P) hp_lane_put(P, NP, s, o->p + idx[s] * NP);
    nfev[s] = 1; nsteps[s] = 0; fcyl[s] = -1; fcomp[s] = -1; ts[s] = t0; status[s] = HP_STATUS_OK; live[s] = 1;
  }
  hp_f_lanes(x, U, Pl, f);
  if (c->start_checked) { for (s = 0; s < HP_GW; ++s) ok[s] = 1; } /* as the scalar path: checked where reached */
  else hp_stroke_check_lanes(x, U, Pl, ok, cyl);
  hpv_finite_slots(f, fin);
  for (s = 0; s < HP_GW; ++s) {
    if (!ok[s]) { status[s] = HP_STATUS_STROKE; fcyl[s] = cyl[s]; live[s] = 0; }
    else if (!fin[s]) { status[s] = HP_STATUS_NON_FINITE; live[s] = 0; }
  }
  for (k = 0; k < n_steps; ++k) {
    const double ta = t0 + k * h, tb = t0 + (k + 1) * h, hh = tb - ta;
    const int end = k + 1 < n_steps || !c->end_free;
    hpm keep[HP_G];
    int all = 1;
    for (any = 0, s = 0; s < HP_GW; ++s) any |= live[s];
    if (!any) break;
    if (hp_should_stop(c)) {
      for (s = 0; s < HP_GW; ++s) if (live[s]) { status[s] = HP_STATUS_INTERRUPTED; live[s] = 0; }
      break;
    }
    /* hp_rk4_step on whole vectors (the same expressions, lane by lane) */
    for (i = 0; i < N; i += HP_W) hpv_st(tmp + i, hpv_ld(x + i) + 0.5 * hh * hpv_ld(f + i));
    hp_f_lanes(tmp, U, Pl, k2);
    for (i = 0; i < N; i += HP_W) hpv_st(tmp + i, hpv_ld(x + i) + 0.5 * hh * hpv_ld(k2 + i));
    hp_f_lanes(tmp, U, Pl, k3);
    for (i = 0; i < N; i += HP_W) hpv_st(tmp + i, hpv_ld(x + i) + hh * hpv_ld(k3 + i));
    hp_f_lanes(tmp, U, Pl, k4);
    for (i = 0; i < N; i += HP_W)
      hpv_st(xn + i, hpv_ld(x + i) + hh / 6.0 * (hpv_ld(f + i) + 2.0 * hpv_ld(k2 + i) + 2.0 * hpv_ld(k3 + i)
                                                + hpv_ld(k4 + i)));
    if (end) hp_f_lanes(xn, U, Pl, fn);
    hp_stroke_check_lanes(xn, U, Pl, ok, cyl);
    /* each slot's outcome; a slot finite and inside its stroke takes xn (and fn) by one selection per state
       entry, a slot that fails keeps what it failed at (a non-finite state itself, as the scalar path) */
    hpv_finite_slots(xn, fin);
    for (g = 0; g < HP_G; ++g) keep[g] = HPV_ZERO != 0.0;   /* all zeros */
    for (s = 0; s < HP_GW; ++s) {
      if (!live[s]) { all = 0; continue; }
      nfev[s] += end ? 4 : 3;
      ts[s] = tb;
      nsteps[s] = k + 1;
      if (!fin[s]) {
        hp_lane_get(xn, NX, s, v);
        status[s] = HP_STATUS_NON_FINITE; fcomp[s] = hp_worst(v); hp_lane_put(x, NX, s, v); live[s] = 0; all = 0;
      } else if (!ok[s]) {
        status[s] = HP_STATUS_STROKE; fcyl[s] = cyl[s]; live[s] = 0; all = 0;
      } else {
        keep[s / HP_W][s % HP_W] = -1;
      }
    }
    if (all) { /* (the common case: plain copies) */
      if (end) memcpy(f, fn, sizeof f);
      memcpy(x, xn, sizeof x);
    } else {
      for (g = 0; g < HP_G; ++g)
        for (i = g * NX * HP_W; i < (g + 1) * NX * HP_W; i += HP_W) {
          if (end) hpv_st(f + i, hpv_sel(keep[g], hpv_ld(fn + i), hpv_ld(f + i)));
          hpv_st(x + i, hpv_sel(keep[g], hpv_ld(xn + i), hpv_ld(x + i)));
        }
    }
  }
  for (s = 0; s < HP_GW; ++s) {
    long* row = stats + HP_NSTATS * idx[s];
    if (o->x_end) hp_lane_get(x, NX, s, o->x_end + idx[s] * NX);
    if (o->h_carry) o->h_carry[idx[s]] = h;
    row[HP_STAT_RHS_COUNT] = nfev[s]; row[HP_STAT_STEPS] = nsteps[s]; row[HP_STAT_REJECTED_STEPS] = 0;
    row[HP_STAT_STATUS] = status[s]; row[HP_STAT_OUTPUTS] = 0; row[HP_STAT_JACOBIAN_COUNT] = 0;
    row[HP_STAT_FAIL_CYLINDER] = fcyl[s]; row[HP_STAT_FAIL_COMPONENT] = fcomp[s]; row[HP_STAT_CAUSES] = -1;
    t_stop[idx[s]] = ts[s];
  }
}

/* 1 if environment b of this call may be stepped in lanes: a held RK4 period of one knot at or before t0, no
   output samples, no sampled controller, no watch (the call's part is checked once by hp_run). */
static int hp_lane_ok(const hp_options_t* o, long b) { return o->in_data[b * o->in_stride] <= o->t0; }

/* One lane call of the n environments idx[0..n) (n <= HP_GW; the last fills the slots left): the worst status. */
static int hp_lane_call(hp_ctx_t* c, const hp_options_t* o, const double* x0, long* idx, long n, long* stats,
                        double* t_stop) {
  long l;
  int worst = HP_STATUS_OK;
  for (l = n; l < HP_GW; ++l) idx[l] = idx[n - 1];
  hp_rk4_lanes(c, o, x0, idx, stats, t_stop);
  for (l = 0; l < n; ++l)
    if (stats[HP_NSTATS * idx[l] + HP_STAT_STATUS] < worst) worst = (int)stats[HP_NSTATS * idx[l] + HP_STAT_STATUS];
  return worst;
}
#endif

/* ------------------------------------------------------------------------ entry points */
int hp_nx(void) { return NX; }
int hp_nu(void) { return NU; }
int hp_np(void) { return NP; }
int hp_driver_version(void) { return HP_DRIVER_VERSION; }
long hp_ctx_size(void) { return (long)sizeof(hp_ctx_t); }
int hp_watch_n(int level) { return level == HP_WATCH_CHECK ? HP_CHECK_N : level == HP_WATCH_FULL ? HP_WATCH_N : 0; }
unsigned int hp_abi_hash(void) { return HP_ABI_HASH; }
long hp_options_layout(long* offsets) { HP_OPTIONS_OFFSETS(offsets); return (long)sizeof(hp_options_t); }

/* Environments per vector of the lane path (0: every environment is stepped alone), and vectors per lane call. */
int hp_lanes(void) { return HP_LANES; }
int hp_lane_groups(void) { return HP_LANE_G; }

#if HP_LANES > 0
/* One RHS evaluation on lanes (tests): x (HP_G, NX, HP_W), u (HP_G, NU, HP_W), p (HP_G, NP, HP_W) -> xdot
   (HP_G, NX, HP_W). */
int hp_eval_rhs_lanes(const double* x, const double* u, const double* p, double* xdot) {
  hp_f_lanes(x, u, p, xdot);
  return HP_STATUS_OK;
}
#endif

/* One RHS evaluation (tests): xdot = f(x, u, p) with u given. */
int hp_eval_rhs(const double* x, const double* u, const double* p, double* xdot) {
  hp_ctx_t* c = (hp_ctx_t*)calloc(1, sizeof(hp_ctx_t));
  if (!c) return HP_STATUS_NO_MEMORY;
  c->arg[0] = x; c->arg[1] = u; c->arg[2] = p; c->res[0] = xdot;
  hp_rhs(c->arg, c->res, c->iw, c->w, 0);
  free(c);
  return HP_STATUS_OK;
}

/* Simulate the options' nbatch designs (rows of x0 and options->p) with one shared input; the arguments are
   documented in hp_abi.h (generated from hydropin/engines/abi.py). out is (nbatch, |n_eval|, NX); atol is
   (NX,) shared (atol_stride 0) or (nbatch, NX) (atol_stride NX).
   n_eval < 0 (adaptive methods only): record every accepted step instead, capacity -n_eval per
   design, times into t_rec (nbatch, -n_eval).
   stats is (nbatch, HP_NSTATS), columns HP_STAT_*: RHS evaluations, accepted steps, rejected steps, status
   (HP_STATUS_*), outputs, Jacobian evaluations, cylinder that left its stroke (-1: none), state component
   that failed the run (the largest scaled error of a collapsed step, the first non-finite one; -1: none); t_stop (nbatch,) is
   the time reached. Returns the worst status.
   irq_fd: a non-blocking fd that becomes readable on Ctrl-C/SIGTERM (Python's signal wakeup pipe), or -1;
   wall_budget: seconds of wall clock for the whole call (inf: none). Both stop the run within a
   few milliseconds with HP_STATUS_INTERRUPTED.
   watch: HP_WATCH_NONE, or HP_WATCH_CHECK / HP_WATCH_FULL: hp_check / hp_watch reduced over the output
   samples into summary (nbatch, hp_watch_n(watch), HP_NSTAT), NaN for a design without samples.
   share_out: with t_eval given, every design writes its samples into the same (|n_eval|, NX) buffer
   (the caller keeps only the summary: memory independent of the batch size).
   sample_period > 0 (needs t_eval and hp_update): a sampled controller's period [s] (hp_sampled). */
/* The causes a design's summary table shows against the thresholds `check` (layout: HP_CHECK_* of hp_abi.h),
   bit k for cause code k: exactly the tests of hydropin.results.validity.summary_causes, on the same numbers. */
long hp_causes(const double* check, const double* table) {
  const long rows = (long)check[HP_CHECK_ROWS], p0 = (long)check[HP_CHECK_P0], s0 = (long)check[HP_CHECK_S0];
  const long g0 = (long)check[HP_CHECK_G0], m = (long)check[HP_CHECK_M], nv = (long)check[HP_CHECK_NV];
  const double factor = check[HP_CHECK_OVERPRESSURE_FACTOR];
  const double* lim = check + HP_CHECK_HEAD;
  long found = 0, r, i, j;
  for (r = 0; r < rows; ++r) {
    const double* row = table + r * HP_NSTAT; /* first, last, min, max, ... */
    if (row[2] < lim[4 * r]) found |= 1L << (long)lim[4 * r + 2];
    if (row[3] > lim[4 * r + 1]) found |= 1L << (long)lim[4 * r + 3];
  }
  if (factor > 0.0 && s0 > p0) { /* no relief valve: against the factor times the largest supply sample */
    double top = table[p0 * HP_NSTAT + 3];
    for (r = p0 + 1; r < s0; ++r)
      if (table[r * HP_NSTAT + 3] > top) top = table[r * HP_NSTAT + 3];
    if (top > factor * table[s0 * HP_NSTAT + 3]) found |= 1L << (long)check[HP_CHECK_OVERPRESSURE_CAUSE];
  }
  for (i = 0; nv > 0 && i < m; ++i) { /* the dominant arm: the first largest |G[i, j]| of the first sample */
    const double* g = table + (g0 + i) * HP_NSTAT;
    for (j = i + m; j < m * nv; j += m)
      if (fabs(table[(g0 + j) * HP_NSTAT]) > fabs(g[0])) g = table + (g0 + j) * HP_NSTAT;
    if (g[0] == 0.0 || (g[0] > 0.0 && g[2] < 0.0) || (g[0] < 0.0 && g[3] > 0.0)) {
      found |= 1L << (long)check[HP_CHECK_DEAD_POINT_CAUSE];
      break;
    }
  }
  return found;
}

/* One design b of hp_run (skipped ones excepted): its integration and its rows of the results. */
static int hp_design(hp_ctx_t* c, const hp_options_t* o, long b, const double* x0, long n_eval, double* out,
                     double* t_rec, long* stats, double* t_stop, double* summary) {
  const double t0 = o->t0;
  const long nout = n_eval < 0 ? -n_eval : n_eval;
  const long ostride = o->share_out ? 0 : nout * NX; /* share_out: one design-sized buffer for all (summary only) */
  const long nw = hp_watch_n(o->watch);
  long nacc = 0, nrej = 0, nrec = 0, k;
  long* row = stats + HP_NSTATS * b;
  const double* atol = o->atol + b * o->atol_stride;
  double first_step;
  int st;
  if (c->prog) *c->prog = t0;
  if (c->watch) {
    c->wsum = summary + b * nw * HP_NSTAT;
    for (k = 0; k < nw * HP_NSTAT; ++k) c->wsum[k] = NAN;
    c->nsamp = 0;
  }
  c->p = o->p + b * NP;
  c->nfev = 0;
  c->njev = 0;
  c->t_stop = t0;
  c->fail_cyl = -1;
  c->fail_comp = -1;
  if (c->stop) { /* interrupted before this design started: nothing of it is computed */
    for (k = 0; k < nout * NX; ++k) out[b * ostride + k] = NAN;
    row[HP_STAT_RHS_COUNT] = 0; row[HP_STAT_STEPS] = 0; row[HP_STAT_REJECTED_STEPS] = 0;
    row[HP_STAT_STATUS] = HP_STATUS_INTERRUPTED; row[HP_STAT_OUTPUTS] = (n_eval < 0) ? 0 : nout;
    row[HP_STAT_JACOBIAN_COUNT] = 0; row[HP_STAT_FAIL_CYLINDER] = -1; row[HP_STAT_FAIL_COMPONENT] = -1;
    row[HP_STAT_CAUSES] = -1;
    t_stop[b] = t0;
    if (o->x_end && o->x_end != x0) memcpy(o->x_end + b * NX, x0 + b * NX, sizeof(double) * NX);
    return HP_STATUS_INTERRUPTED;
  }
  if (o->in_stride > 0) c->in_data = o->in_data + b * o->in_stride;
  first_step = (o->h_carry && o->h_carry[b] > 0.0) ? o->h_carry[b] : o->first_step;
  if (o->sample_period > 0.0 && n_eval >= 0) {
    st = hp_sampled(c, o->method, x0 + b * NX, t0, o->t1, o->dt, o->rtol, atol, first_step, o->max_step,
                    o->max_steps, n_eval, o->t_eval, out + b * ostride, o->sample_period, &nacc, &nrej);
  } else if (o->in_kind == HP_INPUT_PIECEWISE_CONSTANT && o->in_n > 0) {
    st = hp_held(c, o->method, x0 + b * NX, t0, o->t1, o->dt, o->rtol, atol, first_step, o->max_step,
                 o->max_steps, n_eval, o->t_eval, out + b * ostride, t_rec + (n_eval < 0 ? b * nout : 0), &nrec,
                 &nacc, &nrej);
  } else {
    st = hp_method(c, o->method, x0 + b * NX, t0, o->t1, o->dt, o->rtol, atol, first_step, o->max_step,
                   o->max_steps, n_eval, o->t_eval, out + b * ostride, t_rec + (n_eval < 0 ? b * nout : 0), &nrec,
                   &nacc, &nrej);
  }
  if (o->x_end) memcpy(o->x_end + b * NX, c->xend, sizeof(double) * NX);
  if (o->h_carry) o->h_carry[b] = c->h_next;
  row[HP_STAT_RHS_COUNT] = c->nfev; row[HP_STAT_STEPS] = nacc; row[HP_STAT_REJECTED_STEPS] = nrej;
  row[HP_STAT_STATUS] = st; row[HP_STAT_OUTPUTS] = (n_eval < 0) ? nrec : nout;
  row[HP_STAT_JACOBIAN_COUNT] = c->njev; row[HP_STAT_FAIL_CYLINDER] = c->fail_cyl;
  row[HP_STAT_FAIL_COMPONENT] = c->fail_comp;
  row[HP_STAT_CAUSES] = (c->watch && o->check) ? hp_causes(o->check, c->wsum) : -1;
  t_stop[b] = c->t_stop;
  return st;
}

static int hp_run(const hp_options_t* options, const double* x0, long n_eval, double* out, double* t_rec, long* stats,
                  double* t_stop, double* summary, int irq_fd, double wall_budget, int end_free) {
  const hp_options_t* o = options;
  const long nbatch = o->nbatch;
  const double t0 = o->t0;
  long b;
  int worst = HP_STATUS_OK;
  hp_ctx_t* c;
#if HP_LANES > 0
  long idx[HP_GW], n_idx = 0;
  int lanes;
#endif
  /* The caller's work memory (kept from step to step: no allocation per call), else one per call. The
     casadi work arrays need no clearing (written before read); the loop's own fields start at zero. */
  c = o->ctx ? (hp_ctx_t*)o->ctx : (hp_ctx_t*)calloc(1, sizeof(hp_ctx_t));
  if (c && o->ctx) memset(&c->p, 0, sizeof(hp_ctx_t) - offsetof(hp_ctx_t, p));
  if (!c) {
    for (b = 0; b < nbatch; ++b) {
      long k;
      for (k = 0; k < HP_NSTATS; ++k) stats[HP_NSTATS * b + k] = 0;
      stats[HP_NSTATS * b + HP_STAT_STATUS] = HP_STATUS_NO_MEMORY; stats[HP_NSTATS * b + HP_STAT_FAIL_CYLINDER] = -1;
      stats[HP_NSTATS * b + HP_STAT_FAIL_COMPONENT] = -1; stats[HP_NSTATS * b + HP_STAT_CAUSES] = -1;
      t_stop[b] = t0;
    }
    return HP_STATUS_NO_MEMORY;
  }
  c->in_kind = o->in_kind; c->in_n = o->in_n; c->in_data = o->in_data;
  c->irq_fd = irq_fd;
  c->deadline = hp_now() + wall_budget;
  c->watch = hp_watch_n(o->watch) > 0 ? o->watch : HP_WATCH_NONE;
  c->prog = o->progress;
  c->end_free = end_free;
  c->start_checked = o->start_checked;
#if HP_LANES > 0
  /* a control period of held RK4 without output samples: environments in lanes, HP_W at a time */
  lanes = o->method == HP_METHOD_RK4 && o->sample_period <= 0.0 && o->in_kind == HP_INPUT_PIECEWISE_CONSTANT
          && o->in_n == 1 && n_eval == 0 && c->watch == HP_WATCH_NONE && 2 * nbatch >= HP_GW;
#endif
  for (b = 0; b < nbatch; ++b) {
    int st;
    if (o->skip && o->skip[b]) continue; /* a failed environment waits for its reset */
#if HP_LANES > 0
    if (lanes && !c->stop && hp_lane_ok(o, b)) {
      idx[n_idx++] = b;
      if (n_idx < HP_GW) continue;
      n_idx = 0;
      st = hp_lane_call(c, o, x0, idx, HP_GW, stats, t_stop);
      if (st < worst) worst = st;
      continue;
    }
#endif
    st = hp_design(c, o, b, x0, n_eval, out, t_rec, stats, t_stop, summary);
    if (st < worst) worst = st;
  }
#if HP_LANES > 0
  if (2 * n_idx >= HP_GW) { /* the last, incomplete call, at least half full */
    int st = hp_lane_call(c, o, x0, idx, n_idx, stats, t_stop);
    if (st < worst) worst = st;
    n_idx = 0;
  }
  for (b = 0; b < n_idx; ++b) { /* fewer than half a call: one by one */
    int st = hp_design(c, o, idx[b], x0, n_eval, out, t_rec, stats, t_stop, summary);
    if (st < worst) worst = st;
  }
#endif
  if (!o->ctx) free(c);
  return worst;
}

int hp_simulate(const hp_options_t* options, const double* x0, long n_eval, double* out, double* t_rec, long* stats,
                double* t_stop, double* summary, int irq_fd, double wall_budget) {
  return hp_run(options, x0, n_eval, out, t_rec, stats, t_stop, summary, irq_fd, wall_budget, 0);
}

/* Whether every held command of the environments not skipped is finite (the door of a step). */
static int hp_held_finite(const hp_options_t* o) {
  long b, k;
  double acc = 0.0; /* x - x is 0 for a finite x, NaN otherwise: one sum, no branch per value */
  for (b = 0; b < o->nbatch; ++b) {
    const double* d = o->in_data + b * o->in_stride;
    double row = 0.0;
    for (k = 0; k < o->in_stride; ++k) row += d[k] - d[k];
    if (!(o->skip && o->skip[b])) acc += row;
  }
  return acc == 0.0;
}

/* One period of a block whose held commands were checked (by hp_step's door, or hp_step_blocks'): from k T to
   (k + 1) T, each knot one product (as the equivalent run's, not a sum of T's). */
static int hp_step_checked(hp_options_t* o) {
  double spare[1] = {0.0};
  long b;
  int st;
  o->t0 = (double)o->k * o->period;
  o->t1 = (double)(o->k + 1) * o->period;
  st = hp_run(o, o->x_end, 0, spare, spare, o->stats, o->t_stop, spare, -1, o->wall_budget, 1);
  /* every state the next period starts from was checked against the stroke where this one reached it (a design
     that failed waits for its reset, which clears this) */
  o->start_checked = 1;
  o->k += 1;
  if (st == HP_STATUS_OK && o->slow_steps > 0) /* told once by the caller, which then sets slow_steps to 0 */
    for (b = 0; b < o->nbatch; ++b)
      if (!(o->skip && o->skip[b]) && o->stats[b * HP_NSTATS + HP_STAT_STEPS] > o->slow_steps) return HP_STEP_SLOW;
  return st;
}

/* The command to hold: one for the whole block (rows 0) or one row per design (rows 1), written into the
   stepper's own (writable) input rows, which the loop then reads as any input's data. */
static void hp_hold(hp_options_t* o, const double* u, int rows) {
  double* data = (double*)(size_t)o->in_data;
  long b;
  for (b = 0; b < o->nbatch; ++b)
    if (NU > 0) memcpy(data + b * o->in_stride + 1, u + (rows ? b * NU : 0), sizeof(double) * NU);
}

int hp_step(hp_options_t* options, const double* u, int rows) {
  hp_options_t* o = options;
  if (u) hp_hold(o, u, rows);
  if (!hp_held_finite(o)) return HP_STATUS_BAD_INPUT; /* every held command finite, or nothing runs */
  return hp_step_checked(o);
}

/* ------------------------------------------------------------------------ blocks on worker threads */
#if HP_POOL
/* HP_POOL (kernels built for this process; not the FMU's sources): hp_step_blocks runs several blocks of
   environments (hp.Simulator's threads) at once, on the calling thread and on worker threads of this library,
   never more threads than the process may run on CPUs at once (more would wait for each other's spinning).
   The blocks are a queue each thread takes the next block from. A worker spins for a little while after a call
   (a control loop calls again within microseconds), then sleeps on a condition variable. Workers block every
   signal (Python's handlers run on its main thread) and belong to the process that started them: a forked
   child starts its own. */
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#define HP_POOL_MAX 64
#define HP_POOL_SPIN 2e-4 /* seconds a worker waits awake for the next call */
static struct {
  pthread_mutex_t call; /* one caller at a time; another caller runs its blocks one after the other */
  pthread_mutex_t mu;
  pthread_cond_t wake;
  pid_t pid;
  int n_threads, n_cpus, sleeping;
  long gen;
  /* the queue in one word, so that a block is taken with the call it belongs to: (call << 32) | (blocks << 24) |
     next block; blocks 0 between calls */
  unsigned long long queue;
  long done; /* blocks finished in this call */
  hp_options_t* job[HP_POOL_MAX];
  int result[HP_POOL_MAX];
} hp_pool;
static pthread_mutex_t hp_pool_init = PTHREAD_MUTEX_INITIALIZER;

static inline void hp_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}

/* Take and step blocks until the queue is empty. A block is taken by one thread only (one atomic add on the
   queue's word, which also says how many blocks the call has); a thread late for a call finds it closed, or
   takes blocks of the call that is open (their jobs were written before it opened, and it stays open until
   they are done). */
static void hp_pool_drain(void) {
  for (;;) {
    unsigned long long w = __atomic_fetch_add(&hp_pool.queue, 1ULL, __ATOMIC_ACQ_REL);
    long i = (long)(w & 0xffffffULL);
    if (i >= (long)((w >> 24) & 0xffULL)) return;
    hp_pool.result[i] = hp_step_checked(hp_pool.job[i]);
    __atomic_add_fetch(&hp_pool.done, 1, __ATOMIC_RELEASE);
  }
}

static void* hp_worker(void* arg) {
  long seen = -1; /* no generation: a call opened before this thread ran is served at once (gen >= 0) */
  (void)arg;
  for (;;) {
    double until = hp_now() + HP_POOL_SPIN;
    long k = 0;
    while (__atomic_load_n(&hp_pool.gen, __ATOMIC_ACQUIRE) == seen) {
      hp_relax();
      if ((++k & 255) == 0) {
        if (hp_now() > until) {
          pthread_mutex_lock(&hp_pool.mu);
          hp_pool.sleeping++;
          while (__atomic_load_n(&hp_pool.gen, __ATOMIC_ACQUIRE) == seen) pthread_cond_wait(&hp_pool.wake, &hp_pool.mu);
          hp_pool.sleeping--;
          pthread_mutex_unlock(&hp_pool.mu);
        } else {
          sched_yield(); /* a thread of this or another process may be waiting for the CPU */
        }
      }
    }
    seen = __atomic_load_n(&hp_pool.gen, __ATOMIC_ACQUIRE);
    hp_pool_drain();
  }
  return NULL;
}

/* CPUs this process may run on (its affinity mask where the system has one), at least 1. */
static int hp_pool_cpus(void) {
#if defined(__linux__) && defined(CPU_COUNT)
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof set, &set) == 0 && CPU_COUNT(&set) > 0) return CPU_COUNT(&set);
#endif
  {
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n > 0 ? (int)n : 1;
  }
}

/* Workers running in this process for n blocks (started on first use, or again in a forked child); returns
   how many threads, the caller's included, step blocks at once (1: none could be started). */
static int hp_pool_ready(int n) {
  int ok, want;
  pthread_mutex_lock(&hp_pool_init);
  if (hp_pool.pid != getpid()) { /* first use, or a child: the parent's workers and locks are not ours */
    memset(&hp_pool, 0, sizeof hp_pool);
    pthread_mutex_init(&hp_pool.call, NULL);
    pthread_mutex_init(&hp_pool.mu, NULL);
    pthread_cond_init(&hp_pool.wake, NULL);
    hp_pool.pid = getpid();
    hp_pool.n_threads = 1; /* the caller */
    hp_pool.n_cpus = hp_pool_cpus();
  }
  want = n < hp_pool.n_cpus ? n : hp_pool.n_cpus;
  while (hp_pool.n_threads < want && hp_pool.n_threads < HP_POOL_MAX) {
    pthread_t th;
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_SETMASK, &all, &old);
    ok = pthread_create(&th, NULL, hp_worker, NULL) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (!ok) break;
    pthread_detach(th);
    hp_pool.n_threads++;
  }
  ok = hp_pool.n_threads < want ? hp_pool.n_threads : want;
  pthread_mutex_unlock(&hp_pool_init);
  return ok;
}

/* Blocks' statuses folded into one: a failure first, else HP_STEP_SLOW when some block returned it, else OK. */
static void hp_fold(int st, int* worst, int* slow) {
  if (st < *worst) *worst = st;
  if (st == HP_STEP_SLOW) *slow = 1;
}
static int hp_folded(int worst, int slow) { return worst < 0 ? worst : (slow ? HP_STEP_SLOW : HP_STATUS_OK); }

/* Step n blocks (options structs of hp_step) by one period, on the calling thread and the workers, with u
   (unless NULL: the commands already in their rows) held as hp_step holds it (rows 1: one row per design, the
   blocks' designs in order); returns HP_STATUS_BAD_INPUT (nothing run) when a command to hold is not finite, else
   the worst status (a failure first, else HP_STEP_SLOW when some block returned it), as the blocks stepped one
   after the other would. */
int hp_step_blocks(hp_options_t** blocks, int n, const double* u, int rows) {
  int i, threads, worst = HP_STATUS_OK, slow = 0;
  unsigned long long call;
  if (u) { /* as hp_step's, block by block: a block's rows of u follow the previous blocks' */
    long first = 0;
    for (i = 0; i < n; ++i) {
      hp_hold(blocks[i], u + (rows ? first * NU : 0), rows);
      first += blocks[i]->nbatch;
    }
  }
  for (i = 0; i < n; ++i) /* every block's commands before any block runs: a refused step moves no clock */
    if (!hp_held_finite(blocks[i])) return HP_STATUS_BAD_INPUT;
  threads = n > 1 ? hp_pool_ready(n) : 1;
  if (threads < 2 || n > HP_POOL_MAX || pthread_mutex_trylock(&hp_pool.call) != 0) {
    /* no workers, or another caller has them: one after the other here */
    for (i = 0; i < n; ++i) hp_fold(hp_step_checked(blocks[i]), &worst, &slow);
    return hp_folded(worst, slow);
  }
  /* the queue is closed (0 blocks) between calls: write the jobs, then open it */
  for (i = 0; i < n; ++i) hp_pool.job[i] = blocks[i];
  __atomic_store_n(&hp_pool.done, 0L, __ATOMIC_RELAXED);
  call = (unsigned long long)(hp_pool.gen + 1) << 32;
  __atomic_store_n(&hp_pool.queue, call | ((unsigned long long)n << 24), __ATOMIC_RELEASE);
  pthread_mutex_lock(&hp_pool.mu);
  __atomic_add_fetch(&hp_pool.gen, 1, __ATOMIC_RELEASE);
  if (hp_pool.sleeping) pthread_cond_broadcast(&hp_pool.wake);
  pthread_mutex_unlock(&hp_pool.mu);
  hp_pool_drain();
  {
    long k = 0;
    while (__atomic_load_n(&hp_pool.done, __ATOMIC_ACQUIRE) < n)
      if ((++k & 1023) == 0) sched_yield(); else hp_relax();
  }
  __atomic_store_n(&hp_pool.queue, call, __ATOMIC_RELEASE);
  for (i = 0; i < n; ++i) hp_fold(hp_pool.result[i], &worst, &slow);
  pthread_mutex_unlock(&hp_pool.call);
  return hp_folded(worst, slow);
}
#endif
