/* hydropin's sine and cosine for the generated C (every unit casadi's generator writes includes this file first).

   Why not libm's: a block of environments stepped in vector lanes must end bit for bit where each ends alone,
   so a lane must compute sin and cos with the very operations of the scalar code. libm has no vector sin
   with the bits of its scalar one; this file gives one algorithm written once (HP_SC_KERNELS, expanded for
   double here and for the lanes' vector type in hp_driver.c), so the scalar and the vector results agree
   bit for bit. The algorithm is musl's (fdlibm's): Cody-Waite reduction by pi/2 in up to three rounds
   (__rem_pio2's medium case, exact to 151 bits), then __sin (with the reduction's tail) and __cos on
   [-pi/4, pi/4]; both kernels are always evaluated, so one call gives sin and cos (a sin and a cos of one
   value cost one reduction). Error below one ulp (tested against long double). Arguments beyond
   HP_SC_LIMIT, infinities and NaN go to libm (its large-argument reduction).
   Only IEEE additions, subtractions and multiplications, in the order written: no fused multiply-add may be
   formed (the engine compiles without contraction), so every compiler and target gives the same bits. */
#ifndef HP_MATH_H
#define HP_MATH_H
#include <math.h>
#include <stdint.h>
#include <string.h>

/* |x| below this: the medium reduction (musl: 2^20 pi/2), exact for every double there. */
#define HP_SC_LIMIT 1647099.0
#define HP_SC_TOINT 6755399441055744.0 /* 1.5 * 2^52: x * 2/pi + this rounds to an integer, held in the low bits */
#define HP_INVPIO2 6.36619772367581382433e-01
#define HP_PIO2_1 1.57079632673412561417e+00  /* first 33 bits of pi/2 */
#define HP_PIO2_1T 6.07710050650619224932e-11 /* pi/2 - HP_PIO2_1 */
#define HP_PIO2_2 6.07710050630396597660e-11  /* second 33 bits */
#define HP_PIO2_2T 2.02226624879595063154e-21
#define HP_PIO2_3 2.02226624871116645580e-21  /* third 33 bits */
#define HP_PIO2_3T 8.47842766036889956997e-32
#define HP_S1 -1.66666666666666324348e-01
#define HP_S2 8.33333333332248946124e-03
#define HP_S3 -1.98412698298579493134e-04
#define HP_S4 2.75573137070700676789e-06
#define HP_S5 -2.50507602534068634195e-08
#define HP_S6 1.58969099521155010221e-10
#define HP_C1 4.16666666666666019037e-02
#define HP_C2 -1.38888888888741095749e-03
#define HP_C3 2.48015872894767294178e-05
#define HP_C4 -2.75573143513906633035e-07
#define HP_C5 2.08757232129817482790e-09
#define HP_C6 -1.13596475577881948265e-11

/* sin and cos of y0 + y1 (|y0 + y1| <= pi/4, y1 the tail of the reduction) for operands of type T (double, or a
   GCC vector of doubles: a constant operand is then every lane's): musl's __sin (its form with a tail) and
   __cos, one expression each. QUAL: the function's storage and inlining. */
#define HP_SC_KERNELS(QUAL, NAME, T)                                                                        \
  QUAL void NAME(T y0, T y1, T* ks, T* kc) {                                                                 \
    const T z = y0 * y0, w = z * z, v = z * y0;                                                              \
    const T rs = HP_S2 + z * (HP_S3 + z * HP_S4) + z * w * (HP_S5 + z * HP_S6);                            \
    const T rc = z * (HP_C1 + z * (HP_C2 + z * HP_C3)) + w * w * (HP_C4 + z * (HP_C5 + z * HP_C6));         \
    const T hz = 0.5 * z, cw = 1.0 - hz;                                                                     \
    *ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * HP_S1);                                               \
    *kc = cw + (((1.0 - cw) - hz) + (z * rc - y0 * y1));                                                   \
  }

/* HP_SC_COLD (defined by toolchain.COLD_FLAGS for the units compiled at -Og, the Jacobian's): hp_sincos is one
   function of the unit compiled at -O2 (at -Og its code was slow enough to slow the Rosenbrock loops down, and
   inlined at every sine it made the large Jacobians build for seconds longer); elsewhere it is inlined. The
   same operations either way, so the same bits. */
#if defined(HP_SC_COLD) && defined(__GNUC__) && !defined(__clang__)
#define HP_SC_INLINE static inline __attribute__((always_inline, optimize("O2")))
#define HP_SC_ENTRY static __attribute__((noinline, optimize("O2")))
#else
#define HP_SC_INLINE static inline __attribute__((always_inline))
#define HP_SC_ENTRY static inline
#endif
HP_SC_KERNELS(HP_SC_INLINE, hp_sc_kernels, double)

HP_SC_INLINE int64_t hp_bits(double x) { int64_t i; memcpy(&i, &x, sizeof i); return i; }

/* sin(x) into *s and cos(x) into *c. The second and third reduction rounds are computed always and chosen by
   selection (the lanes compute them when a lane needs them, and choose the same way): no branch but libm's, so
   gcc schedules a sine's reduction and kernels as one straight piece (a sin and a cos of one value in a row cost
   about what libm's sincos costs, a sin alone less than libm's sin). */
HP_SC_ENTRY void hp_sincos(double x, double* s, double* c) {
  double t, fn, r, w, y0, y1, ks, kc, sa, ca, r2, w2, y2, r3, w3, y3;
  int64_t n, ex, ey, ey2;
  int m2, m3;
  if (__builtin_expect(!(fabs(x) < HP_SC_LIMIT), 0)) { /* large, infinite or NaN */
    *s = sin(x);
    *c = cos(x);
    return;
  }
  t = x * HP_INVPIO2 + HP_SC_TOINT;
  fn = t - HP_SC_TOINT; /* x * 2/pi rounded to an integer */
  n = hp_bits(t) & 3;   /* its quadrant */
  r = x - fn * HP_PIO2_1;
  w = fn * HP_PIO2_1T;
  y0 = r - w;
  ex = (hp_bits(x) >> 52) & 0x7ff;
  ey = (hp_bits(y0) >> 52) & 0x7ff;
  /* cancellation: the second round (118 bits) where ex - ey > 16, the third (151 bits: every double) where,
     after the second, ex - ey > 49 */
  w2 = fn * HP_PIO2_2;
  r2 = r - w2;
  w2 = fn * HP_PIO2_2T - ((r - r2) - w2);
  y2 = r2 - w2;
  ey2 = (hp_bits(y2) >> 52) & 0x7ff;
  w3 = fn * HP_PIO2_3;
  r3 = r2 - w3;
  w3 = fn * HP_PIO2_3T - ((r2 - r3) - w3);
  y3 = r3 - w3;
  m2 = ex - ey > 16;
  m3 = m2 && ex - ey2 > 49;
  r = m3 ? r3 : m2 ? r2 : r;
  w = m3 ? w3 : m2 ? w2 : w;
  y0 = m3 ? y3 : m2 ? y2 : y0;
  y1 = (r - y0) - w;
  hp_sc_kernels(y0, y1, &ks, &kc);
  sa = (n & 1) ? kc : ks;
  ca = (n & 1) ? ks : kc;
  *s = (n & 2) ? -sa : sa;
  *c = ((n + 1) & 2) ? -ca : ca;
}

HP_SC_INLINE double hp_sin(double x) { double s, c; hp_sincos(x, &s, &c); return s; }
HP_SC_INLINE double hp_cos(double x) { double s, c; hp_sincos(x, &s, &c); return c; }

#endif /* HP_MATH_H */

/* The generated code's sin and cos are these (outside the include guard: hp_driver.c undefines them for its own
   code after the generated file it includes, and a later generated file defines them again). */
#define sin(x) hp_sin(x)
#define cos(x) hp_cos(x)
