"""The Python <-> C interface of the compiled loop is one table (hydropin/engines/abi.py): the C sources name
every code through the generated header, the header and the ctypes side follow the table, a library reports
the interface it was compiled with, and every status a run can end with has its message."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines import abi
from hydropin.engines.abi import Status
from hydropin.engines.base import STATUS_TEXT, Stats, failure_message
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.engines.watch import WATCH_STATS
from hydropin.errors import SimulationError, SimulationInterrupted
from hydropin.physics import inputs as inputs_module

C_DIR = Path(abi.__file__).resolve().parent / "compiled" / "c"
C_SOURCES = {p.name: p.read_text(encoding="utf-8") for p in sorted(C_DIR.glob("*.c"))}


def _code(text: str) -> str:
    """C text without its comments (a comment may mention a number)."""
    return re.sub(r"/\*.*?\*/", "", text, flags=re.S)


# --------------------------------------------------------------------------- the C sources against the table
def test_every_status_the_c_can_return_is_in_the_table_with_a_message():
    used = set()
    for text in C_SOURCES.values():
        used |= set(re.findall(r"\bHP_STATUS_([A-Z_]+)\b", _code(text)))
    assert used, "the C sources name no status"
    unknown = used - set(Status.__members__)
    assert not unknown, f"the C sources return statuses the table lacks: {sorted(unknown)}"
    # every status but the batch's (a design that is not run) is one the C loop can return
    assert used == set(Status.__members__) - {"INVALID_DESIGN"}
    for status in Status:
        assert status.text.strip() and STATUS_TEXT[int(status)] == status.text


@pytest.mark.parametrize("name", sorted(C_SOURCES))
def test_the_c_sources_hold_no_magic_codes(name):
    code = _code(C_SOURCES[name])
    patterns = {
        "a status literal": r"\b(return|status\s*=|st\s*=|worst\s*=)\s*\(?-[0-9]",
        "a status compared to a literal": r"\b(status|st)\s*[!=]=\s*-?[0-9]",
        "a method code": r"\bmethod\s*(==|!=|<=|>=|<|>)\s*[0-9]",
        "an input kind": r"\b(in_kind\s*(==|!=)\s*[0-9]|case\s+[0-9]+\s*:)",
        "a watch level": r"\b(watch|level)\s*(==|!=)\s*[0-9]",
        "a statistics column": r"\bstats\s*\[\s*[0-9]",
        "a hand-counted statistic width": r"#define\s+HP_NSTATS?\b",
    }
    found = {what: [m.group(0).strip() for m in re.finditer(rf"^.*{pat}.*$", code, re.M)]
             for what, pat in patterns.items()}
    assert not {k: v for k, v in found.items() if v}, found


def test_the_driver_includes_the_generated_header_and_defines_no_prototype_of_its_own():
    for name, text in C_SOURCES.items():
        assert f'#include "{abi.HEADER_NAME}"' in text, name
    driver = _code(C_SOURCES["hp_driver.c"])
    assert re.search(r"int hp_simulate\(const hp_options_t\* options,", driver)


# --------------------------------------------------------------------------- the generated header
def _defines(text: str) -> dict[str, int]:
    return {m[0]: int(m[1]) for m in re.findall(r"#define (HP_[A-Z0-9_]+) \(?(-?[0-9]+)\)?  /\*", text)}


def test_the_generated_header_follows_the_table():
    text = abi.header()
    defines = _defines(text)
    for prefix, table in (("HP_STATUS_", Status), ("HP_METHOD_", abi.Method), ("HP_INPUT_", abi.InputKind)):
        got = {k[len(prefix):]: v for k, v in defines.items() if k.startswith(prefix)}
        assert got == {m.name: int(m) for m in table}, prefix
    for status in Status:   # the message beside its code
        assert f"HP_STATUS_{status.name} " in text and status.text in text
    assert {k: v for k, v in defines.items() if k.startswith("HP_WATCH_")} == {
        f"HP_WATCH_{(level or 'none').upper()}": code for level, code in abi.WATCH_CODES.items()}
    assert defines["HP_NSTAT"] == len(WATCH_STATS)
    assert defines["HP_NSTATS"] == len(abi.STATS_COLUMNS) == len(Stats.ROW) - 1
    assert [k for k in defines if k.startswith("HP_STAT_")] == [f"HP_STAT_{c.upper()}" for c in abi.STATS_COLUMNS]
    assert [defines[f"HP_STAT_{c.upper()}"] for c in abi.STATS_COLUMNS] == list(range(len(abi.STATS_COLUMNS)))
    struct = re.search(r"typedef struct \{\n(.*?)\} hp_options_t;", text, re.S).group(1)
    members = re.findall(r"^  (.+?) (\w+);  /\*", struct, re.M)
    assert members == [(f.ctype, f.name) for f in abi.OPTION_FIELDS]
    for fn, fields in (("hp_simulate", abi.SIMULATE_ARGS), ("hp_eval_many", abi.EVAL_ARGS)):
        args = re.search(rf"int {fn}\(\n(.*?)\);", text, re.S).group(1)
        assert [a.strip() for a in args.split(",")] == [f"{f.ctype} {f.name}" for f in fields]
    offsets = re.findall(r"\(o\)\[(\d+)\] = \(long\)offsetof\(hp_options_t, (\w+)\)", text)
    assert offsets == [(str(i), f.name) for i, f in enumerate(abi.OPTION_FIELDS)]
    assert f"#define HP_ABI_HASH 0x{abi.ABI_HASH:08x}u" in text


def test_the_ctypes_side_reads_the_same_table():
    assert [name for name, _ in abi.Options._fields_] == [f.name for f in abi.OPTION_FIELDS]
    for (name, ctype), field in zip(abi.Options._fields_, abi.OPTION_FIELDS):
        assert ctype is (ctypes.c_void_p if field.ctype.endswith("*") else abi.CTYPES[field.ctype]), name
    assert len(abi.argtypes(abi.SIMULATE_ARGS)) == len(abi.SIMULATE_ARGS) == 10
    assert Stats.ROW[:-1] == abi.STATS_COLUMNS and Stats.ROW[-1] == "t_stop"
    assert [f.name for f in Stats.__dataclass_fields__.values()][:len(Stats.ROW)] == list(Stats.ROW)
    from hydropin.engines.compiled.engine import COMPILED_METHODS, INPUT_KINDS
    assert COMPILED_METHODS == tuple(m.name for m in abi.Method)
    assert INPUT_KINDS == {k.kind: (int(k), k.text) for k in abi.InputKind}


def test_the_header_and_its_table_are_in_the_kernel_cache_key():
    from hydropin.engines.compiled import codegen, driver

    assert Path(abi.__file__).resolve() in [p.resolve() for p in codegen.generator_files()]
    sizes = dict(nx=8, nu=2, np_=40, nq=2, sz_arg=3, sz_res=1, sz_iw=0, sz_w=10)
    assert driver.render_driver(**sizes)[abi.HEADER_NAME] == abi.header()
    assert driver.render_eval(nx=8, nu=2, np_=40, nout=3, fname="f", sz_arg=3, sz_res=1, sz_iw=0,
                              sz_w=1)[abi.HEADER_NAME] == abi.header()


def test_every_input_class_encodes_the_table_s_kind():
    classes = {cls.kind: cls for cls in vars(inputs_module).values()
               if isinstance(cls, type) and issubclass(cls, inputs_module.Input) and getattr(cls, "code", None)
               is not None}
    u = [[0.0, 0.0], [1e-3, -1e-3]]
    made = [inputs_module.Zero(2), hp.inputs.sine(1e-3, 1.0), hp.inputs.step(1e-3), hp.inputs.sampled([0.0, 1.0], u),
            hp.inputs.piecewise_constant([0.0, 1.0], u), inputs_module.MinimumJerk([0.0], [1.0], [0.0], [0.5])]
    kinds = {inp.kind for inp in made}
    assert kinds == set(abi.INPUT_CODES), "an input kind of the table has no input class, or the reverse"
    assert set(classes) <= kinds
    from hydropin.engines.compiled.engine import encode_input
    for inp in made:
        m = 2
        code, _, data = encode_input(inp.check(m), m)
        assert code == abi.INPUT_CODES[inp.kind] == inp.encoded(m)[0], inp.kind
        assert data.dtype == np.float64


# --------------------------------------------------------------------------- a compiled library's interface
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


@needs_cc
def test_a_library_reports_the_interface_it_was_compiled_with(paper):
    from hydropin.engines.compiled import codegen
    from hydropin.engines.compiled.engine import get_kernel

    lib = get_kernel(paper, "pressure").impl._lib
    lib.hp_abi_hash.restype = ctypes.c_uint
    assert lib.hp_abi_hash() == abi.ABI_HASH
    offsets = (ctypes.c_long * len(abi.OPTION_FIELDS))()
    lib.hp_options_layout.restype = ctypes.c_long
    assert lib.hp_options_layout(ctypes.byref(offsets)) == ctypes.sizeof(abi.Options)
    assert list(offsets) == [getattr(abi.Options, f.name).offset for f in abi.OPTION_FIELDS]
    codegen.check_abi(lib, Path("kernel.so"))


@needs_cc
def test_a_library_of_another_interface_is_refused(paper, monkeypatch):
    from hydropin.engines.compiled import codegen
    from hydropin.engines.compiled.engine import get_kernel
    from hydropin.engines.compiled.kernel_cache import KernelLoadError

    lib = get_kernel(paper, "pressure").impl._lib
    monkeypatch.setattr(codegen, "ABI_HASH", abi.ABI_HASH ^ 1)
    with pytest.raises(KernelLoadError, match=r"compiled against another interface .*delete the file"):
        codegen.check_abi(lib, Path("kernel.so"))


# --------------------------------------------------------------------------- every failure status has its message
#: What the message of each status says (the statuses with a message of their own name the culprit; the
#: others give the table's text).
SAYS = {s: re.escape(s.text) for s in Status if s != Status.OK}
SAYS.update({
    Status.NON_FINITE: r"(is not finite at t = 0|produced non-finite values at t = )",
    Status.STROKE: r"cylinder '\w+' (left its stroke|crushed a chamber through its end stop) at t = ",
    Status.INTERRUPTED: r"was interrupted at t = .*`max_wall_time`",
})


@pytest.mark.parametrize("t_stop", [0.0, 0.25])
def test_every_failure_status_has_a_message(paper_no_stops, t_stop):
    for status, says in SAYS.items():
        msg = failure_message(paper_no_stops, "RK45", "compiled", Stats(status=int(status), t_stop=t_stop,
                                                                       fail_cylinder=0))
        assert re.search(says, msg), (status, msg)
        assert "'paper_2dof'" in msg
    unknown = failure_message(paper_no_stops, "RK45", "compiled", Stats(status=-42, t_stop=0.1))
    assert "unknown status -42" in unknown


def test_the_fallback_s_messages_give_the_table_s_text(paper):
    # the casadi fallback's CVODES does not say where it stopped (t_stop NaN): the message gives the text
    for status in Status:
        if status != Status.OK:
            msg = failure_message(paper, "RK45", "compiled", Stats(status=int(status), t_stop=np.nan))
            assert status.text in msg, msg


def _run_raises(robot, status: Status, **kw):
    kw = {"duration": 0.0371, "engine": "compiled", **kw}
    cls = SimulationInterrupted if status == Status.INTERRUPTED else SimulationError
    with pytest.raises(cls) as info:
        hp.simulate(robot, robot.rest_state(), **kw)
    msg = str(info.value)
    assert re.search(SAYS[status], msg), msg
    return msg


@needs_cc
@pytest.mark.parametrize("method", ["RK45", "ROS23"])
def test_a_run_out_of_steps_raises_its_message(paper, method):
    _run_raises(paper, Status.MAX_STEPS, inputs=hp.inputs.sine(1e-3, 5.0), method=method, max_steps=3)


@needs_cc
def test_a_non_finite_run_raises_its_message(paper):
    _run_raises(paper, Status.NON_FINITE, inputs=None, external_force=(1e308, 0.0, 1e308))


@needs_cc
def test_a_piston_leaving_its_stroke_raises_its_message(paper_no_stops):
    msg = _run_raises(paper_no_stops, Status.STROKE, inputs=hp.inputs.step(1.0), duration=0.5)
    assert "cylinder 'cyl1'" in msg


@needs_cc
def test_an_interrupted_run_raises_its_message(paper):
    _run_raises(paper, Status.INTERRUPTED, inputs=hp.inputs.sine(1e-4, 5.0), duration=2.0, method="RK4", dt=1e-6,
                t_eval=[0.0, 2.0], max_wall_time=0.01)


@needs_cc
def test_a_method_not_compiled_in_raises_its_message(paper, monkeypatch):
    from hydropin.engines.compiled import engine as ce

    plain = ce.get_kernel(paper, "pressure")   # without the Jacobian: no ROS23 in its loop
    monkeypatch.setattr(ce.CompiledEngine, "kernel", lambda self, robot, rep, options: plain)
    _run_raises(paper, Status.NOT_COMPILED, inputs=hp.inputs.sine(1e-3, 5.0), method="ROS23", duration=0.0123)


@needs_cc
def test_a_full_record_buffer_is_a_status_the_loop_retries(paper):
    from hydropin.engines.compiled.engine import BoundKernel, get_kernel
    from hydropin.physics.schema import pack_params
    from hydropin.simulation.simulate import initial_vector

    kernel = get_kernel(paper, "pressure")
    X0 = np.atleast_2d(initial_vector(paper, paper.rest_state(), "pressure"))
    P = np.atleast_2d(pack_params(paper))
    inp = hp.inputs.sine(1e-3, 5.0).check(paper.m)
    bound = BoundKernel(kernel, "RK45", P, duration=0.05, dt=None, rtol=1e-8, atol=np.full(paper.nx, 1e-6),
                        t_eval=None, inputs=inp)
    t, X, stats, summary = bound._call(X0, capacity=3)
    assert stats[0, abi.STATS_COLUMNS.index("status")] == Status.RECORD_FULL
    needed = int(stats[0, abi.STATS_COLUMNS.index("outputs")])
    t, X, stats, _, _ = bound(X0)       # the loop runs again with the room it asked for
    assert stats[0].status == Status.OK and len(t[0]) == needed
    message = failure_message(paper, "RK45", "compiled", Stats(status=int(Status.RECORD_FULL), t_stop=0.05))
    assert Status.RECORD_FULL.text in message


@needs_cc
def test_a_bound_setting_keeps_the_room_its_runs_needed(paper, monkeypatch):
    """A setting whose runs record more steps than the first buffer holds runs its loop twice on its first
    call only, and its loop time counts both runs."""
    from hydropin.engines.compiled import engine as compiled_engine
    from hydropin.physics.schema import pack_params
    from hydropin.simulation.simulate import initial_vector

    monkeypatch.setattr(compiled_engine, "RECORD_CAPACITY", 3)
    kernel = compiled_engine.get_kernel(paper, "pressure")
    X0 = np.atleast_2d(initial_vector(paper, paper.rest_state(), "pressure"))
    bound = compiled_engine.BoundKernel(kernel, "RK45", np.atleast_2d(pack_params(paper)), duration=0.05, dt=None,
                                        rtol=1e-8, atol=np.full(paper.nx, 1e-6), t_eval=None,
                                        inputs=hp.inputs.sine(1e-3, 5.0).check(paper.m))
    runs = []

    class Counted:      # the setting's C call, counting the loop's runs and their statuses
        B = bound._call.B

        def __call__(self, *args, _loop=bound._call, **kwargs):
            out = _loop(*args, **kwargs)
            runs.append(out[2][0, abi.STATS_COLUMNS.index("status")])
            return out

    bound._call = Counted()
    t1, X1, st1, wall1, _ = bound(X0)
    assert runs == [Status.RECORD_FULL, Status.OK] and len(t1[0]) > 3
    runs.clear()
    t2, X2, st2, _, _ = bound(X0)
    assert runs == [Status.OK] and st2[0].status == Status.OK    # once: with the room the first call needed
    np.testing.assert_array_equal(t2[0], t1[0])
    np.testing.assert_array_equal(X2[0], X1[0])
