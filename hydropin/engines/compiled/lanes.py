"""Generated C that evaluates a casadi SX function for several environments at once, one per vector lane.

Step of the data flow: *engines / compiled*. casadi's own C generator writes one scalar statement per
instruction of an SX function; :func:`lane_source` writes the same instructions on GCC vector types
(``hpv``, :func:`lane_width` doubles), so a block of environments stepped together (:class:`hydropin.Simulator`
with ``n_envs`` > 1) evaluates its right-hand side in SIMD lanes. Every lane performs the very operations
of casadi's scalar code, in the same order: the arithmetic (``+ - * /``) is IEEE-exact in both, the
comparisons and selections are bit masks, ``sin`` and ``cos`` are ``hp_math.h``'s (the generated scalar
code's too, written once for both), and every other library call (``sqrt``, ``fmax`` ...) is the same libm
call lane by lane. So an environment stepped in a block ends bit for bit where it ends alone
(tested). The arrays are ``(groups, n, W)`` blocks (W lanes per vector): entry ``i`` of lane ``l`` of group ``g``
at ``[(g * n + i) * W + l]``. With two groups each instruction is written for both, one after the other: the
two vectors' chains of divisions and square roots then overlap in the CPU (a group alone waits on them).
"""

from __future__ import annotations

import math

__all__ = ["LANES", "MIN_ENVS", "LANE_GROUPS", "GROUPED_MAX", "lane_width", "lane_groups", "lane_source", "lane_ops"]

#: Doubles per vector where the lanes' unit has no AVX-512 (256 bits: AVX2, or two SSE2 halves).
LANES = 4
#: Environments from which a Simulator of RK4 periods builds a lanes kernel (one call's worth of every width).
MIN_ENVS = 8
#: Vectors of environments one lane function advances at once, written interleaved (see the module docstring),
#: with 256-bit vectors.
LANE_GROUPS = 2
#: Instructions of an RHS above which its lanes are one group (its own chains overlap; twice the text would
#: lengthen the build for little).
GROUPED_MAX = 4000


def lane_width(isa: str) -> int:
    """Doubles per vector for the lanes' instruction set (``toolchain.lane_isa()``): 8 with AVX-512 (x86-64-v4:
    one 512-bit instruction does what two 256-bit ones do, so the RHS's instructions, not its arithmetic, halve),
    else :data:`LANES`."""
    return 8 if isa == "x86-64-v4" else LANES


def lane_groups(fn, width: int) -> int:
    """Vectors of ``width`` environments the lane code of the RHS ``fn`` (a casadi Function) advances at once: two
    interleaved for 256-bit vectors and an RHS of at most :data:`GROUPED_MAX` instructions, else one (512-bit
    vectors gained nothing measurable from a second)."""
    return LANE_GROUPS if width < 8 and fn.n_instructions() <= GROUPED_MAX else 1


# operator name -> C on the vector operands x, y (None: by lane through a libm function of that name)
_BINARY = {"OP_ADD": "{x} + {y}", "OP_SUB": "{x} - {y}", "OP_MUL": "{x} * {y}", "OP_DIV": "{x} / {y}",
           "OP_LT": "hpv_b({x} < {y})", "OP_LE": "hpv_b({x} <= {y})", "OP_EQ": "hpv_b({x} == {y})",
           "OP_NE": "hpv_b({x} != {y})", "OP_AND": "hpv_b(({x} != 0.0) & ({y} != 0.0))",
           "OP_OR": "hpv_b(({x} != 0.0) | ({y} != 0.0))", "OP_IF_ELSE_ZERO": "hpv_sel({x} != 0.0, {y}, HPV_ZERO)"}
_UNARY = {"OP_ASSIGN": "{x}", "OP_NEG": "-{x}", "OP_TWICE": "2.0 * {x}", "OP_INV": "1.0 / {x}",
          "OP_SQ": "{x} * {x}", "OP_FABS": "hpv_fabs({x})", "OP_NOT": "hpv_b({x} == 0.0)",
          "OP_SIGN": "hpv_sign({x})"}
# casadi's scalar code calls these libm functions (casadi_fmin/casadi_fmax are fmin/fmax in C99)
_LIBM1 = {"OP_SQRT": "sqrt", "OP_SIN": "sin", "OP_COS": "cos", "OP_TAN": "tan", "OP_ASIN": "asin",
          "OP_ACOS": "acos", "OP_ATAN": "atan", "OP_EXP": "exp", "OP_LOG": "log", "OP_SINH": "sinh",
          "OP_COSH": "cosh", "OP_TANH": "tanh", "OP_ASINH": "asinh", "OP_ACOSH": "acosh", "OP_ATANH": "atanh",
          "OP_FLOOR": "floor", "OP_CEIL": "ceil", "OP_ERF": "erf", "OP_LOG1P": "log1p", "OP_EXPM1": "expm1"}
_LIBM2 = {"OP_POW": "pow", "OP_CONSTPOW": "pow", "OP_ATAN2": "atan2", "OP_FMOD": "fmod", "OP_HYPOT": "hypot",
          "OP_COPYSIGN": "copysign"}
# fmin / fmax by masks where the operands are ordered and unequal, or the same bits (any fmax returns the larger
# one there), by libm lane by lane for a NaN or zeros of both signs (where libm implementations differ)
_BINARY.update({"OP_FMIN": "hpv_fmin({x}, {y})", "OP_FMAX": "hpv_fmax({x}, {y})"})


def lane_ops(ca) -> dict[int, str]:
    """casadi's operator codes -> their names (``OP_*``) for the operators :func:`lane_source` writes."""
    known = {**_BINARY, **_UNARY, **_LIBM1, **_LIBM2, "OP_CONST": "", "OP_INPUT": "", "OP_OUTPUT": ""}
    return {getattr(ca, name): name for name in known if hasattr(ca, name)}


def _literal(value: float) -> str:
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return repr(float(value))   # the shortest text that reads back as this double


def lane_source(ca, fn, name: str, groups: int = 1) -> str | None:
    """C of ``static void name(const double* const* arg, double* const* res)``: ``fn`` on lanes, every input and
    output a ``(groups, n, W)`` block (W = ``HP_W`` of the C that includes it).

    Parameters
    ----------
    ca : module
        casadi.
    fn : casadi.Function
        An SX function with dense column-vector inputs; each output is written in full (its structural
        zeros as 0).
    name : str
        The C function's name.
    groups : int
        Vectors of environments evaluated together, each instruction written for one after the other.

    Returns
    -------
    str or None
        The C text (it uses the ``hpv`` helpers of ``hp_driver.c``), or None when ``fn`` holds an operator
        written here by no rule (then the loop steps every environment alone).
    """
    if not fn.is_a("SXFunction"):
        return None
    ops = lane_ops(ca)
    for i in range(fn.n_in()):
        if not fn.sparsity_in(i).is_dense() or fn.size2_in(i) > 1:
            return None
    lines = [f"static void {name}(const double* const* arg, double* const* res) {{"]
    gs = range(groups)
    n_in = [fn.nnz_in(i) for i in range(fn.n_in())]
    n_out = [fn.sparsity_out(i).size1() for i in range(fn.n_out())]
    n_w = fn.sz_w()
    if n_w:
        lines.append("  hpv " + ", ".join(f"w{k}_{g}" for k in range(n_w) for g in gs) + ";")
    for i in range(fn.n_out()):   # structural zeros of an output: written as 0 once, before the instructions
        sp = fn.sparsity_out(i)
        if sp.size2() > 1:
            return None
        rows = set(sp.row())
        for r in range(sp.size1()):
            if r not in rows:
                lines += [f"  hpv_st(res[{i}] + {g * n_out[i] + r} * HP_W, HPV_ZERO);" for g in gs]
    rows_out = [fn.sparsity_out(i).row() for i in range(fn.n_out())]
    pairs = _sincos_pairs(ca, fn)
    if pairs:
        lines.append("  hpv " + ", ".join(f"c{k}_{g}" for k in pairs for g in gs) + ";")
    paired = {cos_k: sin_k for sin_k, cos_k in pairs.items()}
    consts: dict[int, float] = {}   # work register -> the constant it holds (written by OP_CONST, not since)
    for k in range(fn.n_instructions()):
        op = ops.get(fn.instruction_id(k))
        if op is None:
            return None
        a, o = fn.instruction_input(k), fn.instruction_output(k)
        bound = _bound_rule(op, a, consts) if op in ("OP_FMAX", "OP_FMIN") else None
        if op != "OP_OUTPUT":    # every other instruction writes its output register
            consts.pop(o[0], None)
        if op == "OP_CONST":
            consts[o[0]] = fn.instruction_constant(k)
        if bound is not None:
            lines += [f"  w{o[0]}_{g} = {bound.format(g=g)};" for g in gs]
            continue
        if k in pairs:   # sin(x) and cos(x) by one sincos (hp_math.h's: the bits of its sin and its cos)
            both = ("&w{o}_{g}", "&c{k}_{g}") if op == "OP_SIN" else ("&c{k}_{g}", "&w{o}_{g}")
            text = f"  hpv_sincos(w{{a}}_{{g}}, {both[0]}, {both[1]});"
            lines += [text.format(a=a[0], o=o[0], k=k, g=g) for g in gs]
            continue
        if k in paired:
            lines += [f"  w{o[0]}_{g} = c{paired[k]}_{g};" for g in gs]
            continue
        if op == "OP_INPUT":
            i, nz = a
            lines += [f"  w{o[0]}_{g} = hpv_ld(arg[{i}] + {g * n_in[i] + nz} * HP_W);" for g in gs]
            continue
        if op == "OP_OUTPUT":
            row = rows_out[o[0]][o[1]]
            lines += [f"  hpv_st(res[{o[0]}] + {g * n_out[o[0]] + row} * HP_W, w{a[0]}_{g});" for g in gs]
            continue
        if op == "OP_CONST":
            lines += [f"  w{o[0]}_{g} = hpv_splat({_literal(fn.instruction_constant(k))});" for g in gs]
            continue
        if op in _BINARY:
            rule = _BINARY[op]
        elif op in _UNARY:
            rule = _UNARY[op]
        elif op in _LIBM1:
            rule = f"hpv_{_LIBM1[op]}({{x}})"
        else:
            rule = f"hpv_{_LIBM2[op]}({{x}}, {{y}})"
        for g in gs:
            x = f"w{a[0]}_{g}"
            y = f"w{a[1]}_{g}" if len(a) > 1 else ""
            lines.append(f"  w{o[0]}_{g} = {rule.format(x=x, y=y)};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _bound_rule(op: str, a, consts: dict[int, float]) -> str | None:
    """C (with ``{g}`` for the group) of ``fmax``/``fmin`` where one operand is a constant that is not a NaN (a bound,
    as ``fmax(p, 0)``), or None. libm's result there is a comparison and a selection (C99 F.10.9.2: a quiet NaN
    operand gives the constant; no signalling NaN reaches the loop, whose states, commands and parameters are
    checked finite), except for the zero of the other sign against a zero constant, which goes to libm."""
    x, y = a[0], a[1]
    k, v, k_first = (y, x, 0) if y in consts else (x, y, 1) if x in consts else (None, None, 0)
    if k is None or math.isnan(consts[k]):
        return None
    fn = "fmax" if op == "OP_FMAX" else "fmin"
    if consts[k] != 0.0:
        return f"hpv_{fn}k(w{v}_{{g}}, w{k}_{{g}})"
    return f"hpv_{fn}z(w{v}_{{g}}, w{k}_{{g}}, {k_first})"


def _sincos_pairs(ca, fn) -> dict[int, int]:
    """Instruction of a sin (or cos) -> the later cos (or sin) of the same value, its work register not written
    in between."""
    pairs, first = {}, {}   # register -> the sin or cos instruction reading it, while that register holds its value
    other = {ca.OP_SIN: ca.OP_COS, ca.OP_COS: ca.OP_SIN}
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        a = fn.instruction_input(k)
        if op in other:
            j = first.get(a[0])
            if j is not None and fn.instruction_id(j) == other[op]:
                pairs[first.pop(a[0])] = k
            elif j is None:
                first[a[0]] = k
        if op != ca.OP_OUTPUT:   # an output instruction writes no work register
            first.pop(fn.instruction_output(k)[0], None)
    return pairs


def lane_helpers() -> str:
    """The by-lane libm wrappers :func:`lane_source`'s code calls (``hpv_sin`` ...), as C text."""
    out = []
    for fn in sorted(set(_LIBM1.values()) - {"sin", "cos"}):
        out.append(f"HPV_INLINE hpv hpv_{fn}(hpv a) {{ hpv r; int l; for (l = 0; l < HP_W; ++l) r[l] = {fn}(a[l]); "
                   "return r; }")
    # sin and cos are hp_math.h's, the generated scalar code's too: on lanes by hpv_sincos (hp_driver.c)
    out.append("HPV_INLINE hpv hpv_sin(hpv a) { hpv s, c; hpv_sincos(a, &s, &c); return s; }")
    out.append("HPV_INLINE hpv hpv_cos(hpv a) { hpv s, c; hpv_sincos(a, &s, &c); return c; }")
    for fn in sorted(set(_LIBM2.values())):
        out.append(f"HPV_INLINE hpv hpv_{fn}(hpv a, hpv b) {{ hpv r; int l; for (l = 0; l < HP_W; ++l) "
                   f"r[l] = {fn}(a[l], b[l]); return r; }}")
    for fn, gt in (("fmax", ">"), ("fmin", "<")):
        # against a constant k that is not a NaN (_bound_rule); a zero k: a lane of the other zero goes to libm
        out.append(f"HPV_INLINE hpv hpv_{fn}k(hpv v, hpv k) {{ return hpv_sel(v {gt} k, v, k); }}")
        out.append(f"HPV_INLINE hpv hpv_{fn}z(hpv v, hpv k, int k_first) {{\n"
                   f"  hpv r = hpv_sel(v {gt} k, v, k); hpm z = (hpm)v == ((hpm)k ^ (hpm)hpv_splat(-0.0)); int l;\n"
                   "  if (!hpv_any(z)) return r;\n"
                   f"  for (l = 0; l < HP_W; ++l) if (z[l]) r[l] = k_first ? {fn}(k[l], v[l]) : {fn}(v[l], k[l]);\n"
                   "  return r;\n}")
        out.append(f"HPV_INLINE hpv hpv_{fn}(hpv a, hpv b) {{\n"
                   f"  hpm m = a {gt} b, n = (a == a) & (b == b) & ((a != b) | ((hpm)a == (hpm)b));\n"
                   "  hpv r = hpv_sel(m, a, b); int l;\n"
                   f"  if (hpv_all(n)) return r;\n"
                   f"  for (l = 0; l < HP_W; ++l) if (!n[l]) r[l] = {fn}(a[l], b[l]);\n"
                   "  return r;\n}")
    return "\n".join(out) + "\n"
