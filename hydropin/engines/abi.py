"""The one table of the Python <-> C interface of the compiled loop, and the run statuses of every engine.

Run statuses (each with its message), integrator codes, input kinds, watch levels, the columns of the
loop's statistics rows, the loop's options (a C struct passed by pointer) and the prototypes of the
library's entry points are written here once. :func:`header` renders them as the C header
``hp_abi.h``, generated into the build folder beside the kernel sources (:mod:`.compiled.driver`),
which ``c/hp_driver.c`` and ``c/hp_eval.c`` include; the ctypes side (:mod:`.compiled.codegen`)
builds its structure and argument types from the same tables. A library reports the hash of the
header it was compiled with and the layout of its options struct, and both are checked when it is
loaded, so the two sides cannot drift. This file is part of the kernel cache key (every file under
``engines/`` is hashed: :func:`hydropin.engines.compiled.codegen.generator_files`).

The reference engine reports the same :class:`Status` codes.
"""

from __future__ import annotations

import ctypes
import enum
import hashlib
from typing import NamedTuple

from hydropin.engines.watch import WATCH_LEVELS, WATCH_STATS

__all__ = ["Status", "STATUS_TEXT", "STEP_SLOW", "Method", "METHOD_CODES", "InputKind", "INPUT_CODES", "WATCH_CODES",
           "STATS_COLUMNS", "CHECK_HEAD", "Field", "OPTION_FIELDS", "SIMULATE_ARGS", "EVAL_ARGS", "Options", "CTYPES",
           "argtypes", "header", "ABI_HASH", "HEADER_NAME"]

HEADER_NAME = "hp_abi.h"


class _Coded(enum.IntEnum):
    """An integer code of the C interface with its text (``Member = code, text``)."""

    def __new__(cls, code: int, text: str):
        obj = int.__new__(cls, code)
        obj._value_ = code
        obj.text = text
        return obj


class Status(_Coded):
    """Status of one design's run (:attr:`hydropin.engines.base.Stats.status`), with its message.

    The C loop returns every status but :attr:`INVALID_DESIGN` (set by ``simulate_batch`` for a
    design it does not run); the reference engine reports the same codes.
    """

    OK = 0, "finished"
    MAX_STEPS = -1, "the maximum number of steps (max_steps) was reached"
    STEP_UNDERFLOW = -2, "the step size fell below the minimum"
    NON_FINITE = -3, "the state became non-finite"
    RECORD_FULL = -4, "the output buffer was too small"
    NOT_COMPILED = -5, ("the method or the sampled controller is not compiled into this kernel (ROS23 and RODAS4(P2) "
                        "need a kernel built with the Jacobian, a sampled controller one built with its update)")
    STROKE = -6, "a piston left its stroke"
    INTERRUPTED = -7, "interrupted (Ctrl-C, SIGTERM or the wall-clock budget)"
    INVALID_DESIGN = -8, "the design is invalid (not run)"
    NO_MEMORY = -9, "out of memory (run fewer designs at a time, or fewer output samples)"
    BAD_INPUT = -10, "a held command is not finite (nothing was run)"


#: Status code -> message (plain integers as keys).
STATUS_TEXT = {int(s): s.text for s in Status}


class Method(_Coded):
    """Integrators of the C loop (``method`` of the options)."""

    RK4 = 0, "classical fixed-step Runge-Kutta (4 RHS per step)"
    ABM4 = 1, "Adams-Bashforth-Moulton 4 in PECE mode, started with three RK4 steps (2 RHS per step)"
    RK45 = 2, "Dormand-Prince 5(4) with error control and quartic dense output, as scipy's RK45"
    RK23 = 3, "Bogacki-Shampine 3(2), as scipy's RK23"
    ROS23 = 4, "Shampine-Reichelt modified Rosenbrock (2,3) (MATLAB's ode23s) with the exact Jacobian"
    RODAS4 = 5, "Hairer-Wanner RODAS 4(3): L-stable, stiffly accurate Rosenbrock with the exact Jacobian"
    RODAS4P2 = 6, ("Steinebach's RODAS4P2 4(3): RODAS4 improved for stiff modes driven by the input (no order "
                   "reduction on the Prothero-Robinson problem), exact Jacobian")


#: Method name -> code of the C loop.
METHOD_CODES = {m.name: int(m) for m in Method}


class InputKind(_Coded):
    """Input kinds of the C loop's ``hp_input`` (``in_kind``), with the layout of their data (m cylinders).

    The name, lower-cased, is the ``kind`` of the :mod:`hydropin.physics.inputs` class that encodes it.
    """

    ZERO = 0, "no data"
    SINE = 1, "amplitude (m), frequency (m) [Hz], phase (m) [rad], offset (m)"
    STEP = 2, "amplitude (m), t0 (m) [s]"
    SAMPLED = 3, "t (K) [s], u (K, m) row-major; linear interpolation, end values held outside"
    PIECEWISE_CONSTANT = 4, "t (K) [s], u (K, m) row-major; zero-order hold"
    MINIMUM_JERK = 5, ("m = 2n: r0 (n), r1 (n), t0 (n) [s], T (n) [s] -> the targets r (n) and their rates (n); "
                       "a step when T = 0")

    @property
    def kind(self) -> str:
        return self.name.lower()


#: Input kind (``Input.kind``) -> code of the C loop.
INPUT_CODES = {k.kind: int(k) for k in InputKind}

#: Watch level (None, :data:`hydropin.engines.watch.WATCH_LEVELS`) -> code of the C loop.
WATCH_CODES = {None: 0, **{level: 1 + i for i, level in enumerate(WATCH_LEVELS)}}

#: Columns of one row of the loop's ``stats`` (C ``long``), in order.
STATS_COLUMNS = ("rhs_count", "steps", "rejected_steps", "status", "outputs", "jacobian_count", "fail_cylinder",
                 "fail_component", "causes")


#: The head of the thresholds ``hp_options_t.check`` (doubles, in order), then ``rows`` rows of (lo, hi,
#: cause_lo, cause_hi): a summary row's minimum below ``lo`` shows cause ``cause_lo``, its maximum above ``hi``
#: cause ``cause_hi``. Rows ``p0 .. s0 - 1`` are the chamber pressures and ``s0`` the supply pressure (with
#: ``overpressure_factor`` > 0, a pressure's maximum above that factor times the supply's maximum shows
#: ``overpressure_cause``); the ``m nv`` rows from ``g0`` are the moment arms, column-major, and a cylinder whose
#: largest first-sample arm is zero or changes sign shows ``dead_point_cause`` (hydropin.results.validity).
CHECK_HEAD = ("rows", "p0", "s0", "g0", "m", "nv", "overpressure_factor", "overpressure_cause", "dead_point_cause")


class Field(NamedTuple):
    """One member of a C struct or one argument of a C function."""

    name: str
    ctype: str
    doc: str


#: C type -> ctypes type. Pointers are passed as raw addresses.
CTYPES = {"int": ctypes.c_int, "long": ctypes.c_long, "double": ctypes.c_double, "unsigned int": ctypes.c_uint}
_POINTER = ctypes.c_void_p

#: The loop's options (C ``hp_options_t``): fixed for one setting, converted once and passed by pointer.
OPTION_FIELDS = (
    Field("method", "int", "integrator: HP_METHOD_*"),
    Field("nbatch", "long", "designs B (rows of x0 and p)"),
    Field("p", "const double*", "(B, NP) design parameters"),
    Field("t0", "double", "start time [s]"),
    Field("t1", "double", "end time [s]"),
    Field("dt", "double", "step of the fixed-step methods [s] (duration / n)"),
    Field("rtol", "double", "relative tolerance of the adaptive methods"),
    Field("atol", "const double*", "(NX,) shared or (B, NX) per design absolute tolerances"),
    Field("atol_stride", "long", "0 (shared atol) or NX (per design)"),
    Field("first_step", "double", "first step [s]; 0: chosen as scipy does"),
    Field("max_step", "double", "largest step [s]"),
    Field("max_steps", "long", "step budget per design"),
    Field("in_kind", "int", "input: HP_INPUT_*"),
    Field("in_n", "long", "samples K of a sampled or piecewise-constant input"),
    Field("in_data", "const double*", "the input's data (layout: HP_INPUT_*)"),
    Field("t_eval", "const double*", "(N,) output times [s] (unused when recording every step)"),
    Field("watch", "int", "reductions over the output samples: HP_WATCH_*"),
    Field("share_out", "int", "1: every design writes its samples into one (N, NX) buffer (summary only)"),
    Field("sample_period", "double", "> 0: a sampled controller's period [s] (needs t_eval and hp_update)"),
    Field("in_stride", "long", "0: one input for every design; > 0: design b reads its own at in_data + b in_stride"),
    Field("x_end", "double*", "(B, NX) the state each design reached, written unless NULL"),
    Field("h_carry", "double*", "(B,) in: the first step [s] (<= 0: first_step), out: the step an adaptive method "
          "proposed last; unused if NULL"),
    Field("skip", "const int*", "(B,) 1: design b is not run (its state, step and statistics row are left as "
          "they are); unused if NULL"),
    Field("stats", "long*", "hp_step: (B, HP_NSTATS) statistics rows"),
    Field("t_stop", "double*", "hp_step: (B,) time reached [s]"),
    Field("wall_budget", "double", "hp_step: wall-clock seconds for the whole call (inf: none)"),
    Field("progress", "double*", "(1,) the time the running design has reached [s], written at every stop check "
          "(each 256 steps); unused if NULL"),
    Field("ctx", "void*", "hp_ctx_size() bytes of work memory kept by the caller from call to call, or NULL (allocated "
          "per call)"),
    Field("period", "double", "hp_step: the control period T [s]"),
    Field("k", "long", "hp_step: periods stepped so far (a step runs from k T to (k + 1) T, then adds 1 to k)"),
    Field("slow_steps", "long", "hp_step: > 0: a step that finished everywhere returns HP_STEP_SLOW when an "
          "environment took more integrator steps than this"),
    Field("check", "const double*", "NULL, or the thresholds hp_causes compares every design's summary with (watch > "
          "0; the layout: hydropin.results.validity.check_vector); the verdict goes into HP_STAT_CAUSES, else -1"),
    Field("p_lanes", "const double*", "NULL, or p laid out for the lanes (HP_LANES > 0): group g of HP_LANES designs "
          "from g HP_LANES at p_lanes + g NP HP_LANES, entry i of lane l at [i HP_LANES + l]; read by a group of "
          "consecutive designs from a multiple of HP_LANES"),
    Field("start_checked", "int", "1: every design starts where a call of hp_step ended it, its state checked against "
          "the stroke there (RK4 and ABM4 then skip that check at the start); hp_step sets it after a period, the "
          "caller clears it when it sets a state"),
)

#: What ``hp_step`` returns for a step that finished everywhere but took more than ``slow_steps`` integrator steps
#: in some environment (a stiff phase for an explicit method).
STEP_SLOW = 1

#: ``int hp_simulate(...)``: the options and what changes from one run to the next (the initial states, the
#: buffers the loop writes, the record capacity, the interruption fd and the wall-clock budget).
SIMULATE_ARGS = (
    Field("options", "const hp_options_t*", "the setting"),
    Field("x0", "const double*", "(B, NX) initial states"),
    Field("n_eval", "long", "N output times (t_eval), or -capacity: record every accepted step (adaptive only)"),
    Field("out", "double*", "(B, |n_eval|, NX) states, or (|n_eval|, NX) with share_out"),
    Field("t_rec", "double*", "(B, capacity) recorded step times (n_eval < 0)"),
    Field("stats", "long*", "(B, HP_NSTATS) statistics rows (HP_STAT_* columns)"),
    Field("t_stop", "double*", "(B,) time reached [s]"),
    Field("summary", "double*", "(B, hp_watch_n(watch), HP_NSTAT) reductions (watch > 0)"),
    Field("irq_fd", "int", "non-blocking fd readable on Ctrl-C/SIGTERM (Python's signal wakeup pipe), or -1"),
    Field("wall_budget", "double", "wall-clock seconds for the whole call (inf: none)"),
)

#: ``int hp_eval_many(...)`` of the many-sample evaluator (``c/hp_eval.c``).
EVAL_ARGS = (
    Field("n", "long", "samples"),
    Field("X", "const double*", "(n, NX) states"),
    Field("U", "const double*", "(n, NU) inputs"),
    Field("P", "const double*", "parameters: (NP,) shared or (n, NP)"),
    Field("p_stride", "long", "0 (shared P) or NP"),
    Field("out", "double*", "(n, NO) outputs"),
)


def _ctype(ctype: str):
    return _POINTER if ctype.endswith("*") else CTYPES[ctype]


def argtypes(fields: tuple[Field, ...]) -> list:
    """ctypes argument types of a prototype (pointers as ``c_void_p``: raw addresses)."""
    return [_ctype(f.ctype) for f in fields]


class Options(ctypes.Structure):
    """ctypes twin of the C ``hp_options_t`` (:data:`OPTION_FIELDS`); pointers are raw addresses."""

    _fields_ = [(f.name, _ctype(f.ctype)) for f in OPTION_FIELDS]


def _c_name(name: str) -> str:
    return name.upper()


def _define(name: str, value: int, doc: str) -> str:
    return f"#define {name} {value if value >= 0 else f'({value})'}  /* {doc} */"


def _prototype(ret: str, name: str, fields: tuple[Field, ...]) -> str:
    args = ",\n    ".join(f"{f.ctype} {f.name}" for f in fields)
    return f"{ret} {name}(\n    {args});"


def _body() -> list[str]:
    lines = ["/* Run statuses (stats column HP_STAT_STATUS; hp_simulate returns the worst). */"]
    lines += [_define(f"HP_STATUS_{s.name}", int(s), s.text) for s in Status]
    lines += ["", "/* Integrators (hp_options_t.method). */"]
    lines += [_define(f"HP_METHOD_{m.name}", int(m), m.text) for m in Method]
    lines += ["", "/* Input kinds (hp_options_t.in_kind) and the layout of their data. */"]
    lines += [_define(f"HP_INPUT_{k.name}", int(k), k.text) for k in InputKind]
    lines += ["", "/* Reductions over the output samples (hp_options_t.watch). */"]
    lines += [_define(f"HP_WATCH_{_c_name(level or 'none')}", code, f"level {level!r}")
              for level, code in WATCH_CODES.items()]
    lines += [_define("HP_NSTAT", len(WATCH_STATS), "statistics per watched entry: " + ", ".join(WATCH_STATS))]
    lines += ["", "/* Columns of a statistics row (long). */"]
    lines += [_define(f"HP_STAT_{_c_name(c)}", i, c) for i, c in enumerate(STATS_COLUMNS)]
    lines += [_define("HP_NSTATS", len(STATS_COLUMNS), "columns of a statistics row")]
    lines += ["", "/* The head of hp_options_t.check (doubles), then its rows of (lo, hi, cause_lo, cause_hi). */"]
    lines += [_define(f"HP_CHECK_{_c_name(c)}", i, c) for i, c in enumerate(CHECK_HEAD)]
    lines += [_define("HP_CHECK_HEAD", len(CHECK_HEAD), "doubles before the rows")]
    lines += ["", "/* The loop's options, passed by pointer (ctypes: hydropin.engines.abi.Options). */",
              "typedef struct {"]
    lines += [f"  {f.ctype} {f.name};  /* {f.doc} */" for f in OPTION_FIELDS]
    lines += ["} hp_options_t;", "",
              "/* offsetof every member, in order (checked against ctypes when a library is loaded). */",
              "#define HP_OPTIONS_OFFSETS(o) do { \\"]
    lines += [f"    (o)[{i}] = (long)offsetof(hp_options_t, {f.name}); \\" for i, f in enumerate(OPTION_FIELDS)]
    lines += ["  } while (0)", f"#define HP_OPTIONS_N {len(OPTION_FIELDS)}", "",
              "/* Arguments: " + "; ".join(f"{f.name}: {f.doc}" for f in SIMULATE_ARGS) + ". */",
              _prototype("int", "hp_simulate", SIMULATE_ARGS), "",
              "/* One control period of step-by-step runs, from k period to (k + 1) period: u (unless NULL) is"
              " copied into the held commands first (rows 0: one (NU,) command for every design, 1: (B, NU), one"
              " per design); then HP_STATUS_BAD_INPUT (nothing run, k kept) unless every held command of a design"
              " not skipped is finite, else hp_simulate from the states x_end holds (written over by the states"
              " reached), no output samples, the options' stats, t_stop and wall_budget, no interruption fd;"
              " k + 1 after. */",
              "int hp_step(hp_options_t* options, const double* u, int rows);",
              _define("HP_STEP_SLOW", STEP_SLOW, "hp_step: finished everywhere, more than slow_steps steps somewhere"),
              "",
              "/* Arguments: " + "; ".join(f"{f.name}: {f.doc}" for f in EVAL_ARGS) + ". */",
              _prototype("int", "hp_eval_many", EVAL_ARGS), "",
              "/* The causes a summary table (hp_watch_n rows, HP_NSTAT columns) shows against the thresholds `check`"
              " (hp_options_t.check): bit k set for cause code k. */",
              "long hp_causes(const double* check, const double* table);", "",
              "/* HP_ABI_HASH, and sizeof(hp_options_t) with HP_OPTIONS_OFFSETS written into offsets. */",
              "unsigned int hp_abi_hash(void);", "long hp_options_layout(long* offsets);",
              "/* Bytes of the work memory hp_options_t.ctx points to. */", "long hp_ctx_size(void);"]
    return lines


def _hash(body: str) -> int:
    return int(hashlib.sha256(body.encode()).hexdigest()[:8], 16)


_BODY = "\n".join(_body()) + "\n"
#: Hash of the header's declarations, compiled into every library (``hp_abi_hash()``).
ABI_HASH = _hash(_BODY)


def header() -> str:
    """Text of ``hp_abi.h``: every code, the options struct and the prototypes of :data:`SIMULATE_ARGS` and
    :data:`EVAL_ARGS`, rendered from this module's tables."""
    return ("/* Generated by hydropin/engines/abi.py from its tables: do not edit. */\n"
            "#ifndef HP_ABI_H\n#define HP_ABI_H\n#include <stddef.h>\n\n"
            f"#define HP_ABI_HASH 0x{ABI_HASH:08x}u\n\n{_BODY}\n#endif\n")
