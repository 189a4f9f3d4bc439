/* hydropin compiled evaluation of one casadi Function at many samples (derived trajectory quantities).

   Built like hp_driver.c: hp_config.h gives NX, NU, NP, NO (outputs), HP_FNAME (the generated
   function) and the work sizes HP_SZ_*; hp_abi.h the statuses and the prototype of hp_eval_many;
   hp_rhs_gen.c holds the generated function. */
#include <stdlib.h>
#include "hp_config.h"
#include "hp_abi.h"
/* casadi's generated functions take work arrays they do not always use. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#include "hp_rhs_gen.c"
#pragma GCC diagnostic pop
int hp_nx(void) { return NX; }
int hp_nu(void) { return NU; }
int hp_np(void) { return NP; }
int hp_nout(void) { return NO; }
unsigned int hp_abi_hash(void) { return HP_ABI_HASH; }
/* out[k] = f(X[k], U[k], P[k * p_stride]) for k < n; out is (n, NO). */
int hp_eval_many(long n, const double* X, const double* U, const double* P, long p_stride, double* out) {
  const casadi_real* arg[HP_SZ_ARG];
  casadi_real* res[HP_SZ_RES];
  casadi_int* iw = (casadi_int*)calloc(HP_SZ_IW + 1, sizeof(casadi_int));
  casadi_real* w = (casadi_real*)calloc(HP_SZ_W + 1, sizeof(casadi_real));
  long k;
  if (!iw || !w) { free(iw); free(w); return HP_STATUS_NO_MEMORY; }
  for (k = 0; k < n; ++k) {
    arg[0] = X + k * NX; arg[1] = U + k * NU; arg[2] = P + k * p_stride;
    res[0] = out + k * NO;
    HP_FNAME(arg, res, iw, w, 0);
  }
  free(iw); free(w);
  return HP_STATUS_OK;
}
