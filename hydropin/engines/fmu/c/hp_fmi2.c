/* hydropin FMI 2.0 co-simulation wrapper around the compiled time loop (hp_driver.c).

   Written by hydropin/engines/fmu: hp_config.h (NX, NU, NP: the loop's sizes), hp_abi.h (the loop's
   options struct and hp_simulate, generated from hydropin/engines/abi.py) and hp_fmu_config.h (the
   setting of the export: integrator, tolerances, start values, value references, the output function's
   sizes, the status messages) sit beside this file.

   One doStep is one hp_simulate call from the kept state with the inputs held (a piecewise-constant input
   with one knot at the step's start; with first derivatives set for the step, a sampled input ramping over
   it), n_eval = 0, reading back the state reached (x_end) and the step an
   adaptive method proposed last (h_carry), so N communication steps give the state of one hydropin run of
   the same held input. The outputs are evaluated on demand by hp_fmu_out(x, u, p) (generated C of the same
   physics). No memory of the importer's is used (canNotUseMemoryManagementFunctions). With HP_FORCE_INPUT the
   end-effector force is three inputs (value references HP_VR_F..+2) that write the parameter vector's force
   entries, held over a step as the valve commands are. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "hp_config.h"
#include "hp_abi.h"
#include "hp_fmu_config.h"

#define NU1 (NU > 0 ? NU : 1)
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif

/* The generated output function (hp_fmu_out_gen.c, a translation unit of its own). */
int hp_fmu_out(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);

enum { MODE_INSTANTIATED = 0, MODE_INIT = 1, MODE_STEP = 2, MODE_TERMINATED = 3, MODE_ERROR = 4 };

/* Everything an FMU state holds (fmi2GetFMUstate copies it, serialization writes it as it is). */
typedef struct {
  double t;        /* time of the kept state [s] */
  double h;        /* the step an adaptive method carries to the next doStep [s] (0: choose) */
  double x[NX];    /* the kept state */
  double x0[NX];   /* the start state (fixed parameters) */
  double u[NU1];   /* the inputs, held over a communication step */
  double du[NU1];  /* their first time derivatives for the coming step (fmi2SetRealInputDerivatives), else 0 */
  double p[NP];    /* the runtime parameter vector (tunable parameters) */
  int mode;
} hp_fmu_data_t;

typedef struct {
  hp_fmu_data_t d;
  double y[HP_FMU_NO1];
  int y_valid;
  double start_time;
  char* name;
  fmi2CallbackLogger logger;
  fmi2ComponentEnvironment env;
  int logging;
  casadi_int iw[HP_OUT_SZ_IW + 1];
  casadi_real w[HP_OUT_SZ_W + 1];
  void* ctx;        /* the loop's work memory (hp_ctx_size() bytes), kept from step to step: no allocation per step */
} hp_fmu_t;

static const double HP_X0[NX] = HP_FMU_X0;
static const double HP_P0[NP] = HP_FMU_P0;
static const double HP_ATOL[NX] = HP_FMU_ATOL;
static const char* const HP_CYLINDERS[] = HP_FMU_CYLINDERS;

#define HP_SERIAL_MAGIC 0x48504d55u /* "HPMU" */

static void hp_log(hp_fmu_t* c, fmi2Status status, const char* category, const char* fmt, ...) {
  char buf[1024];
  va_list ap;
  if (!c || !c->logger) return;
  if (status == fmi2OK && !c->logging) return;
  va_start(ap, fmt);
  vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  c->logger(c->env, c->name ? c->name : "", status, category, "%s", buf);
}

static fmi2Status hp_fail(hp_fmu_t* c, const char* fn, const char* fmt, ...) {
  char buf[900];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(buf, sizeof buf, fmt, ap);
  va_end(ap);
  hp_log(c, fmi2Error, "logStatusError", "%s: %s", fn, buf);
  return fmi2Error;
}

static const char* hp_status_text(int status) {
  switch (status) {
#define HP_TEXT(code, text) case code: return text;
    HP_FMU_STATUS_TEXTS(HP_TEXT)
#undef HP_TEXT
    default: return "unknown status";
  }
}

static void hp_start(hp_fmu_data_t* d) {
  d->t = 0.0; d->h = 0.0;
  memcpy(d->x0, HP_X0, sizeof d->x0);
  memcpy(d->x, HP_X0, sizeof d->x);
  memcpy(d->p, HP_P0, sizeof d->p);
  memset(d->u, 0, sizeof d->u);
  memset(d->du, 0, sizeof d->du);
  d->mode = MODE_INSTANTIATED;
}

/* ---------------------------------------------------------------------------------------- common */
const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  (void)nCategories; (void)categories;
  if (!c) return fmi2Error;
  c->logging = loggingOn ? 1 : 0;
  return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
  hp_fmu_t* c;
  (void)fmuResourceLocation; (void)visible;
  if (!functions || !functions->logger) return NULL;
  if (fmuType != fmi2CoSimulation) {
    functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error, "logStatusError",
                      "fmi2Instantiate: this FMU is for co-simulation only (fmuType must be fmi2CoSimulation).");
    return NULL;
  }
  if (!fmuGUID || strcmp(fmuGUID, HP_FMU_GUID) != 0) {
    functions->logger(functions->componentEnvironment, instanceName ? instanceName : "", fmi2Error, "logStatusError",
                      "fmi2Instantiate: GUID %s does not match this FMU's %s (a modelDescription.xml of another "
                      "export?).", fmuGUID ? fmuGUID : "(null)", HP_FMU_GUID);
    return NULL;
  }
  c = (hp_fmu_t*)calloc(1, sizeof(hp_fmu_t));
  if (!c) return NULL;
  c->name = (char*)malloc(strlen(instanceName ? instanceName : "") + 1);
  c->ctx = calloc(1, (size_t)hp_ctx_size());   /* zeroed, as the Stepper's is: the first step sees what a per-call calloc gave */
  if (!c->name || !c->ctx) { free(c->name); free(c->ctx); free(c); return NULL; }
  strcpy(c->name, instanceName ? instanceName : "");
  c->logger = functions->logger;
  c->env = functions->componentEnvironment;
  c->logging = loggingOn ? 1 : 0;
  hp_start(&c->d);
  return c;
}

void fmi2FreeInstance(fmi2Component comp) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c) return;
  free(c->name);
  free(c->ctx);
  free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
  if (!c) return fmi2Error;
  if (c->d.mode != MODE_INSTANTIATED) return hp_fail(c, "fmi2SetupExperiment", "only allowed after fmi2Instantiate.");
  c->start_time = startTime;
  return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c) return fmi2Error;
  if (c->d.mode != MODE_INSTANTIATED) return hp_fail(c, "fmi2EnterInitializationMode", "only allowed once, after "
                                                     "fmi2Instantiate or fmi2Reset.");
  c->d.mode = MODE_INIT;
  return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  int i;
  if (!c) return fmi2Error;
  if (c->d.mode != MODE_INIT) return hp_fail(c, "fmi2ExitInitializationMode", "not in initialization mode.");
  for (i = 0; i < NX; ++i)
    if (!isfinite(c->d.x0[i])) return hp_fail(c, "fmi2ExitInitializationMode", "start value %d is not finite.", i);
  for (i = 0; i < NP; ++i)
    if (!isfinite(c->d.p[i])) return hp_fail(c, "fmi2ExitInitializationMode", "parameter %d is not finite.", i);
  memcpy(c->d.x, c->d.x0, sizeof c->d.x);
  c->d.t = c->start_time;
  c->d.h = 0.0;
  c->d.mode = MODE_STEP;
  c->y_valid = 0;
  return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c) return fmi2Error;
  if (c->d.mode != MODE_STEP && c->d.mode != MODE_ERROR)
    return hp_fail(c, "fmi2Terminate", "only allowed after fmi2ExitInitializationMode.");
  c->d.mode = MODE_TERMINATED;
  return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c) return fmi2Error;
  hp_start(&c->d);
  c->start_time = 0.0;
  c->y_valid = 0;
  return fmi2OK;
}

/* ---------------------------------------------------------------------------------------- values */
static int hp_outputs(hp_fmu_t* c) {
  const casadi_real* arg[HP_OUT_SZ_ARG > 3 ? HP_OUT_SZ_ARG : 3];
  casadi_real* res[HP_OUT_SZ_RES > 1 ? HP_OUT_SZ_RES : 1];
  const double* x = c->d.mode >= MODE_STEP ? c->d.x : c->d.x0;
  int i;
  if (c->y_valid) return 0;
  arg[0] = x; arg[1] = c->d.u; arg[2] = c->d.p;
  res[0] = c->y;
  hp_fmu_out(arg, res, c->iw, c->w, 0);
  for (i = 0; i < HP_FMU_NO; ++i) if (!isfinite(c->y[i])) break;
  c->y_valid = 1;
  return i < HP_FMU_NO ? i + 1 : 0;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  size_t k;
  int bad;
  if (!c) return fmi2Error;
  if (nvr > 0 && (!vr || !value)) return hp_fail(c, "fmi2GetReal", "NULL value references or values.");
  for (k = 0; k < nvr; ++k) {
    const fmi2ValueReference r = vr[k];
    if (r < HP_VR_OUT) value[k] = c->d.u[r - HP_VR_U];
    else if (r < HP_VR_OUT + HP_FMU_NO) {
      if (!c->y_valid && (bad = hp_outputs(c)) != 0)
        hp_log(c, fmi2Warning, "logStatusWarning", "fmi2GetReal: output %d is not finite at t = %.9g s.", bad - 1,
               c->d.t);
      value[k] = c->y[r - HP_VR_OUT];
    }
    else if (r >= HP_VR_P && r < HP_VR_P + NP) value[k] = c->d.p[r - HP_VR_P];
    else if (r >= HP_VR_X0 && r < HP_VR_X0 + NX) value[k] = c->d.x0[r - HP_VR_X0];
    else if (HP_FORCE_INPUT && r >= HP_VR_F && r < HP_VR_F + 3) value[k] = c->d.p[HP_FORCE_OFFSET + (r - HP_VR_F)];
    else return hp_fail(c, "fmi2GetReal", "no Real variable has value reference %u.", (unsigned)r);
  }
  return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  size_t k;
  if (!c) return fmi2Error;
  if (nvr > 0 && (!vr || !value)) return hp_fail(c, "fmi2SetReal", "NULL value references or values.");
  if (c->d.mode == MODE_TERMINATED || c->d.mode == MODE_ERROR)
    return hp_fail(c, "fmi2SetReal", "not allowed after fmi2Terminate or an error (call fmi2Reset).");
  for (k = 0; k < nvr; ++k) {
    const fmi2ValueReference r = vr[k];
    const double v = value[k];
    if (!isfinite(v)) return hp_fail(c, "fmi2SetReal", "value reference %u: %g is not finite.", (unsigned)r, v);
    if (r < HP_VR_OUT) c->d.u[r - HP_VR_U] = v;
    else if (r < HP_VR_OUT + HP_FMU_NO)
      return hp_fail(c, "fmi2SetReal", "value reference %u is an output; outputs cannot be set.", (unsigned)r);
    else if (r >= HP_VR_P && r < HP_VR_P + NP) c->d.p[r - HP_VR_P] = v;
    else if (r >= HP_VR_X0 && r < HP_VR_X0 + NX) {
      if (c->d.mode >= MODE_STEP)
        return hp_fail(c, "fmi2SetReal", "start value (value reference %u) is a fixed parameter: set it before "
                       "fmi2ExitInitializationMode.", (unsigned)r);
      c->d.x0[r - HP_VR_X0] = v;
    } else if (HP_FORCE_INPUT && r >= HP_VR_F && r < HP_VR_F + 3) c->d.p[HP_FORCE_OFFSET + (r - HP_VR_F)] = v;
    else return hp_fail(c, "fmi2SetReal", "no Real variable has value reference %u.", (unsigned)r);
  }
  c->y_valid = 0;
  return fmi2OK;
}

#define HP_NO_VARIABLES(kind, type)                                                                              \
  fmi2Status fmi2Get##kind(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, type value[]) {       \
    (void)vr; (void)value;                                                                                       \
    if (nvr == 0) return fmi2OK;                                                                                 \
    return hp_fail((hp_fmu_t*)comp, "fmi2Get" #kind, "this FMU has no " #kind " variables.");                 \
  }                                                                                                              \
  fmi2Status fmi2Set##kind(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const type value[]) { \
    (void)vr; (void)value;                                                                                       \
    if (nvr == 0) return fmi2OK;                                                                                 \
    return hp_fail((hp_fmu_t*)comp, "fmi2Set" #kind, "this FMU has no " #kind " variables.");                 \
  }
HP_NO_VARIABLES(Integer, fmi2Integer)
HP_NO_VARIABLES(Boolean, fmi2Boolean)
HP_NO_VARIABLES(String, fmi2String)

/* ---------------------------------------------------------------------------------------- FMU state */
fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate* state) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  hp_fmu_data_t* s;
  if (!c || !state) return fmi2Error;
  s = (hp_fmu_data_t*)(*state ? *state : malloc(sizeof(hp_fmu_data_t)));
  if (!s) return hp_fail(c, "fmi2GetFMUstate", "out of memory.");
  memcpy(s, &c->d, sizeof *s);
  *state = s;
  return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c) return fmi2Error;
  if (!state) return hp_fail(c, "fmi2SetFMUstate", "NULL state.");
  memcpy(&c->d, state, sizeof c->d);
  c->y_valid = 0;
  return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate* state) {
  (void)comp;
  if (state && *state) { free(*state); *state = NULL; }
  return fmi2OK;
}

/* A serialized state: magic, NX, NP, NU, then the state struct as it is (the same build reads it back). */
#define HP_SERIAL_HEAD (4 * sizeof(unsigned int))

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t* size) {
  (void)comp; (void)state;
  if (!size) return fmi2Error;
  *size = HP_SERIAL_HEAD + sizeof(hp_fmu_data_t);
  return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte serializedState[], size_t size) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  unsigned int head[4] = {HP_SERIAL_MAGIC, NX, NP, NU};
  if (!c) return fmi2Error;
  if (!state || !serializedState) return hp_fail(c, "fmi2SerializeFMUstate", "NULL state or buffer.");
  if (size < HP_SERIAL_HEAD + sizeof(hp_fmu_data_t))
    return hp_fail(c, "fmi2SerializeFMUstate", "buffer of %lu bytes, %lu needed (fmi2SerializedFMUstateSize).",
                   (unsigned long)size, (unsigned long)(HP_SERIAL_HEAD + sizeof(hp_fmu_data_t)));
  memcpy(serializedState, head, HP_SERIAL_HEAD);
  memcpy(serializedState + HP_SERIAL_HEAD, state, sizeof(hp_fmu_data_t));
  return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* state) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  unsigned int head[4] = {HP_SERIAL_MAGIC, NX, NP, NU}, got[4];
  hp_fmu_data_t* s;
  if (!c) return fmi2Error;
  if (!serializedState || !state) return hp_fail(c, "fmi2DeSerializeFMUstate", "NULL buffer or state.");
  if (size != HP_SERIAL_HEAD + sizeof(hp_fmu_data_t))
    return hp_fail(c, "fmi2DeSerializeFMUstate", "%lu bytes, expected %lu: not a state of this FMU.",
                   (unsigned long)size, (unsigned long)(HP_SERIAL_HEAD + sizeof(hp_fmu_data_t)));
  memcpy(got, serializedState, HP_SERIAL_HEAD);
  if (memcmp(got, head, HP_SERIAL_HEAD) != 0)
    return hp_fail(c, "fmi2DeSerializeFMUstate", "the bytes are not a state of this FMU (sizes or magic differ).");
  s = (hp_fmu_data_t*)(*state ? *state : malloc(sizeof(hp_fmu_data_t)));
  if (!s) return hp_fail(c, "fmi2DeSerializeFMUstate", "out of memory.");
  memcpy(s, serializedState + HP_SERIAL_HEAD, sizeof *s);
  *state = s;
  return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
  (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
  return hp_fail((hp_fmu_t*)comp, "fmi2GetDirectionalDerivative", "not provided (providesDirectionalDerivative="
                 "false).");
}

/* ---------------------------------------------------------------------------------------- co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  size_t k;
  if (!c) return fmi2Error;
  if (nvr > 0 && (!vr || !order || !value))
    return hp_fail(c, "fmi2SetRealInputDerivatives", "NULL value references, orders or values.");
  for (k = 0; k < nvr; ++k) {
    if (vr[k] >= HP_VR_OUT)
      return hp_fail(c, "fmi2SetRealInputDerivatives", "value reference %u is not a valve or target input.",
                     (unsigned)vr[k]);
    if (order[k] != 1)
      return hp_fail(c, "fmi2SetRealInputDerivatives", "order %d: only first derivatives are used (the input "
                     "is interpolated linearly over the step).", (int)order[k]);
    if (!isfinite(value[k]))
      return hp_fail(c, "fmi2SetRealInputDerivatives", "value reference %u: %g is not finite.", (unsigned)vr[k],
                     value[k]);
  }
  for (k = 0; k < nvr; ++k) c->d.du[vr[k] - HP_VR_U] = value[k];
  return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
  (void)vr; (void)order; (void)value;
  if (nvr == 0) return fmi2OK;
  return hp_fail((hp_fmu_t*)comp, "fmi2GetRealOutputDerivatives", "not provided (maxOutputDerivativeOrder=0).");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  hp_options_t o;
  double in_data[2 + 2 * NU1], x_end[NX], h_carry, t_stop = 0.0, spare[1] = {0.0};
  long stats[HP_NSTATS];
  int st, i, ramp;
  (void)noSetFMUStatePriorToCurrentPoint;
  if (!c) return fmi2Error;
  if (c->d.mode != MODE_STEP) return hp_fail(c, "fmi2DoStep", c->d.mode == MODE_ERROR ?
      "the FMU is in its error state after a failed step: call fmi2Reset (or restore a state with fmi2SetFMUstate)." :
      "only allowed after fmi2ExitInitializationMode and before fmi2Terminate.");
  if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize))
    return hp_fail(c, "fmi2DoStep", "communicationStepSize must be a positive number, got %g.", communicationStepSize);
  if (fabs(currentCommunicationPoint - c->d.t) > 1e-9 * fmax(1.0, fabs(c->d.t)))
    return hp_fail(c, "fmi2DoStep", "currentCommunicationPoint %.17g is not the time of the FMU's state %.17g.",
                   currentCommunicationPoint, c->d.t);
  memset(&o, 0, sizeof o);
  o.method = HP_FMU_METHOD;
  o.nbatch = 1;
  o.p = c->d.p;
  o.t0 = currentCommunicationPoint;
  o.t1 = currentCommunicationPoint + communicationStepSize;
  o.dt = HP_FMU_DT;
  o.rtol = HP_FMU_RTOL;
  o.atol = HP_ATOL;
  o.atol_stride = 0;
  o.first_step = HP_FMU_FIRST_STEP;
  o.max_step = HP_FMU_MAX_STEP;
  o.max_steps = HP_FMU_MAX_STEPS;
  for (i = 0, ramp = 0; i < NU; ++i) ramp |= (c->d.du[i] != 0.0);
  if (ramp) {   /* first derivatives given: u + du (t - t0) on the step, a sampled input with two knots */
    long n = (long)ceil(communicationStepSize / HP_FMU_DT - 1e-9);
    o.in_kind = HP_INPUT_SAMPLED;
    o.in_n = 2;
    in_data[0] = o.t0; in_data[1] = o.t1;
    for (i = 0; i < NU; ++i) {
      in_data[2 + i] = c->d.u[i];
      in_data[2 + NU + i] = c->d.u[i] + c->d.du[i] * communicationStepSize;
    }
    o.dt = communicationStepSize / (double)(n < 1 ? 1 : n);   /* equal fixed steps, as a held step takes */
  } else {
    o.in_kind = HP_INPUT_PIECEWISE_CONSTANT;
    o.in_n = 1;
    in_data[0] = o.t0;
    for (i = 0; i < NU; ++i) in_data[1 + i] = c->d.u[i];
  }
  o.in_data = in_data;
  o.t_eval = spare;
  o.watch = HP_WATCH_NONE;
  o.x_end = x_end;
  h_carry = c->d.h;
  o.h_carry = &h_carry;
  o.ctx = c->ctx;
  st = hp_simulate(&o, c->d.x, 0, spare, spare, stats, &t_stop, spare, -1, INFINITY);
  if (st != HP_STATUS_OK) {
    const long cyl = stats[HP_STAT_FAIL_CYLINDER], comp_ = stats[HP_STAT_FAIL_COMPONENT];
    c->d.mode = MODE_ERROR;
    if (st == HP_STATUS_STROKE && cyl >= 0 && cyl < HP_FMU_M)
      return hp_fail(c, "fmi2DoStep", "step [%.9g, %.9g] s failed at t = %.9g s: %s (cylinder '%s'); "
                     "command less, or give the cylinder end stops.", o.t0, o.t1, t_stop, hp_status_text(st),
                     HP_CYLINDERS[cyl]);
    return hp_fail(c, "fmi2DoStep", "step [%.9g, %.9g] s failed at t = %.9g s: %s (status %d, state component %ld)%s",
                   o.t0, o.t1, t_stop, hp_status_text(st), st, comp_,
                   st == HP_STATUS_MAX_STEPS ? "; the model is stiff here: export with a Rosenbrock method "
                                               "(--method RODAS4)." : ".");
  }
  memcpy(c->d.x, x_end, sizeof c->d.x);
  memset(c->d.du, 0, sizeof c->d.du);   /* the derivatives were the step's: the next step holds unless given anew */
  c->d.h = h_carry;
  c->d.t = o.t1;
  c->y_valid = 0;   /* the outputs are evaluated by the first fmi2GetReal that reads one */
  return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
  return hp_fail((hp_fmu_t*)comp, "fmi2CancelStep", "doStep runs synchronously: there is no step to cancel.");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status* value) {
  (void)s; (void)value;
  return hp_fail((hp_fmu_t*)comp, "fmi2GetStatus", "doStep runs synchronously (no pending status).");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real* value) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c || !value) return fmi2Error;
  if (s == fmi2LastSuccessfulTime) { *value = c->d.t; return fmi2OK; }
  return hp_fail(c, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is provided.");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer* value) {
  (void)s; (void)value;
  return hp_fail((hp_fmu_t*)comp, "fmi2GetIntegerStatus", "no integer status is provided.");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean* value) {
  hp_fmu_t* c = (hp_fmu_t*)comp;
  if (!c || !value) return fmi2Error;
  if (s == fmi2Terminated) { *value = fmi2False; return fmi2OK; }
  return hp_fail(c, "fmi2GetBooleanStatus", "only fmi2Terminated is provided.");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String* value) {
  (void)s; (void)value;
  return hp_fail((hp_fmu_t*)comp, "fmi2GetStringStatus", "no string status is provided.");
}
