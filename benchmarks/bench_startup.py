"""Start-up: what a fresh interpreter pays for ``import hydropin``, the core API and the command line.

Every case runs in a new ``python`` process, the cases interleaved round by round so that load on the machine
hits them alike: the wall time of the whole process (min and median over the rounds), its CPU time (user +
system, median: what a loaded machine disturbs least) and the median over the rounds of its difference to
``import pinocchio`` timed in the same round.

Cases: an empty interpreter; ``import pinocchio``; ``import hydropin``; the core API (``import hydropin as
hp`` and ``hp.load_robot``, ``hp.simulate`` resolved: everything that loading a robot and running it
imports, before any work); ``hydropin --version`` (the installed console script, run with this
interpreter) and ``python -m hydropin --version``; with ``--simulate``, the whole command
``hydropin simulate paper_2dof --duration 1 --engine compiled -q`` (kernel from the cache).

Two bytecode settings, both printed:

- ``cached``: every module's bytecode cached, as an installed package runs (``PYTHONPYCACHEPREFIX`` in a
  temporary folder, filled by a warm-up run of every case);
- ``source``: ``PYTHONDONTWRITEBYTECODE=1`` with no bytecode for the checkout, as a development checkout
  runs under that setting: hydropin's modules are compiled from source at every start (third-party
  packages still read their installed bytecode).

Targets (issue 25): ``import hydropin`` and the core API ≤ ``import pinocchio`` + 0.15 s; ``hydropin --version``
≤ 0.2 s. ``--baseline DIR`` adds another checkout (e.g. the commit before, from ``git archive``), run in the
same rounds.

Run from the repository root::

    python benchmarks/bench_startup.py                    # 20 rounds, both bytecode settings
    python benchmarks/bench_startup.py --rounds 40 --simulate --baseline /tmp/before
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

HEAVY = ("pinocchio", "numpy", "casadi", "scipy", "matplotlib", "pandas", "pymoo", "dask", "meshcat", "lxml")
CORE = "import hydropin as hp; hp.load_robot; hp.simulate"


def cases(simulate: bool) -> dict[str, list[str]]:
    """Case name -> the argument list after the interpreter."""
    script = Path(sysconfig.get_path("scripts")) / "hydropin"
    out = {
        "python (empty)": ["-c", "pass"],
        "import pinocchio": ["-c", "import pinocchio"],
        "import hydropin": ["-c", "import hydropin"],
        "core API": ["-c", CORE],
        "python -m hydropin --version": ["-m", "hydropin", "--version"],
    }
    if script.is_file():   # the console script pip wrote (its shebang is an interpreter like this one)
        out["hydropin --version"] = [str(script), "--version"]
    if simulate:
        out["hydropin simulate (cached kernel)"] = ["-m", "hydropin", "simulate", "paper_2dof", "--duration", "1",
                                                    "--engine", "compiled", "-q"]
    return out


def environment(root: Path, bytecode: str, prefix: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPYCACHEPREFIX", "PYTHONDONTWRITEBYTECODE")}
    env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    if bytecode == "cached":
        env["PYTHONPYCACHEPREFIX"] = prefix
    else:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


#: The working folder of every case: not a checkout, whose hydropin/ would shadow PYTHONPATH's (``-c`` and ``-m``
#: put the working folder first on sys.path).
CWD = tempfile.gettempdir()


def run_once(args: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds: user + system) of one fresh process."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, *args], env=env, cwd=CWD, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    took = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({proc.returncode}):\n{err.decode()[-2000:]}")
    return took, usage.ru_utime + usage.ru_stime


def loaded_modules(code: str, env: dict[str, str]) -> list[str]:
    probe = f"{code}; import sys; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], env=env, cwd=CWD, capture_output=True, text=True,
                         check=True).stdout
    return out.split()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=20, help="fresh interpreters per case")
    parser.add_argument("--bytecode", choices=("cached", "source", "both"), default="both")
    parser.add_argument("--simulate", action="store_true", help="also time `hydropin simulate` (cached kernel)")
    parser.add_argument("--baseline", type=Path, help="another checkout to time in the same rounds")
    args = parser.parse_args(argv)

    roots = {"this checkout": ROOT}
    if args.baseline is not None:
        roots["baseline"] = args.baseline.resolve()
    if any((root / "hydropin" / "__pycache__").is_dir() for root in roots.values()) and args.bytecode != "cached":
        print("note: a hydropin/__pycache__ exists, so the `source` setting reads bytecode for it too.")
    settings = ("cached", "source") if args.bytecode == "both" else (args.bytecode,)
    todo = cases(args.simulate)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="hp-pyc-") as prefix:
        envs = {(r, b): environment(root, b, os.path.join(prefix, r.replace(" ", "_")))
                for r, root in roots.items() for b in settings}
        for (name, _), env in envs.items():   # each setting imports its own checkout's hydropin
            where = subprocess.run([sys.executable, "-c", "import hydropin; print(hydropin.__file__)"], env=env,
                                   cwd=CWD, capture_output=True, text=True, check=True).stdout.strip()
            if not Path(where).is_relative_to(roots[name]):
                raise SystemExit(f"{name}: `import hydropin` found {where}, not the one in {roots[name]}")
        for env in envs.values():   # warm-up: bytecode written (cached setting), the kernel built, disk caches hot
            for case in todo.values():
                run_once(case, env)
        wall: dict[tuple, list[float]] = {(k, c): [] for k in envs for c in todo}
        cpu: dict[tuple, list[float]] = {(k, c): [] for k in envs for c in todo}
        for i in range(args.rounds):
            order = list(envs.items())
            order = order[i % len(order):] + order[:i % len(order)]   # rotate: no setting always goes first
            for key, env in order:
                for name, case in todo.items():
                    w, c = run_once(case, env)
                    wall[key, name].append(w)
                    cpu[key, name].append(c)

        med = statistics.median
        print(f"Python {sys.version.split()[0]} ({sys.executable}), {os.cpu_count()} logical CPUs, "
              f"{args.rounds} rounds, interleaved; load average before {load_before:.1f}, now "
              f"{os.getloadavg()[0]:.1f}. Per fresh process [ms]: wall time min and median, CPU time (user + "
              "system) median. \"paired\": the median over the rounds of the difference to `import pinocchio` "
              "timed in the same round.\n")
        for key, env in envs.items():
            root, bytecode = key
            print(f"### {root} ({roots[root]}), bytecode {bytecode}\n")
            print("| case | wall min | wall median | CPU median | paired wall − pinocchio |")
            print("|---|---:|---:|---:|---:|")
            pin = wall[key, "import pinocchio"]
            for name in todo:
                t = wall[key, name]
                paired = med([a - b for a, b in zip(t, pin)])
                print(f"| {name} | {1e3 * min(t):.0f} | {1e3 * med(t):.0f} | {1e3 * med(cpu[key, name]):.0f} | "
                      f"{1e3 * paired:+.0f} |")
            print()
            for label in ("import hydropin", "core API"):
                t = wall[key, label]
                paired = med([a - b for a, b in zip(t, pin)])
                print(f"- {label} − import pinocchio: {1e3 * (min(t) - min(pin)):+.0f} ms (min), "
                      f"{1e3 * (med(t) - med(pin)):+.0f} ms (median), {1e3 * paired:+.0f} ms (paired), CPU "
                      f"{1e3 * (med(cpu[key, label]) - med(cpu[key, 'import pinocchio'])):+.0f} ms: "
                      f"{'meets' if paired <= 0.15 else 'misses'} ≤ +150 ms")
            name = "hydropin --version" if (key, "hydropin --version") in wall else "python -m hydropin --version"
            t, empty = wall[key, name], wall[key, "python (empty)"]
            print(f"- {name}: {1e3 * min(t):.0f} ms (min), {1e3 * med(t):.0f} ms (median), CPU "
                  f"{1e3 * med(cpu[key, name]):.0f} ms; the empty interpreter {1e3 * min(empty):.0f} / "
                  f"{1e3 * med(empty):.0f} ms: {'meets' if med(t) <= 0.2 else 'misses'} ≤ 200 ms (median)")
            bare, full = (" ".join(loaded_modules(code, env)) or "none" for code in ("import hydropin", CORE))
            print(f"- of {', '.join(HEAVY)}: `import hydropin` loads {bare}; the core API loads {full}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
