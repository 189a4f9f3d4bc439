"""The paper's own numbers beside hydropin's, and load-robust timing of the three representations.

:data:`PAPER` is the one place the paper's figures live (Tables II–III, §V.D), with the citation of
each; the report's comparison reads them from there and hydropin's columns from the runs it made.
:func:`time_cases` times every case in every representation on both engines with a warm-up run and
the median of repeats: wall times on a shared machine move with the load, so the report leads with
RHS evaluations and step counts (which do not) and gives the times with their spread.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

import numpy as np

import hydropin as hp
from hydropin.engines import resolve_engine

__all__ = ["PAPER", "PAPER_SOURCE", "CaseTiming", "time_cases", "timing_section", "comparison_section",
           "verdict_speed", "short_verdict", "ALIKE_TOLERANCE"]

#: The paper, as the project has it (``shared/seed``), and where each number below is printed.
PAPER_SOURCE = ("“Casimir based fast computation for hydraulic robot optimizations” (the seed paper of "
                "this project; docs/physics.md lists its errata)")

#: The paper's reported numbers, copied once from the paper. Times in seconds on "the standard computer
#: (CPU 2.0 GHz, Adams–Bashforth–Moulton method)" (§V.C); the paper states no tolerance, step count or
#: number of RHS evaluations, and its Tables II–III captions drop the 0.001 amplitude (physics.md §6.12).
PAPER: dict = {
    "table2": {
        "cite": "Table II, “Computational cost (u(t) = sin(2π300t))”, 5 trials",
        "conventional": (75.00, 75.63, 69.38, 74.22, 73.44),
        "proposed": (33.12, 30.62, 42.81, 34.40, 39.37),
    },
    "table3": {
        "cite": "Table III, “Computational cost (u(t) = sin(2πt))”, 5 trials",
        "conventional": (158.75, 159.37, 150.13, 155.31, 158.25),
        "proposed": (53.11, 58.42, 58.13, 57.99, 59.13),
    },
    "design": {
        "cite": "§V.D, text under Figs. 7–10",
        "conventional": 223.0,
        "proposed": 101.0,
        "same_optimum_both_forms": True,       # "even though the optimized results are the same in both"
        "cases_differ": True,                  # Figs. 5–6: "the robots are designed differently"
        "particles_converge": True,            # Figs. 7–10: "all ten particles converge to a fixed position"
        "optimum_values": None,                # the optimised (a, b) are drawn in Figs. 5–6, never printed
    },
    "fig3": {
        "cite": "Fig. 3, “Disturbance response of q(t), p+(t), p−(t)”",
        "claim": "the conventional and proposed responses are “sufficiently similar” and the joint displacement stays "
                 "finite",
    },
}

#: Two forms' times are called alike when their medians differ by less than this fraction, or by less
#: than the larger run-to-run spread of the two (what the load alone can do).
ALIKE_TOLERANCE = 0.15


@dataclass
class CaseTiming:
    """Timed runs of one case: per (engine, representation) the loop times [s] of the repeats (after a
    warm-up run), and the steps and RHS evaluations of the last repeat."""

    key: str
    duration: dict = field(default_factory=dict)       # engine -> simulated seconds of each timed run
    times: dict = field(default_factory=dict)          # (engine, rep) -> list of loop times [s]
    cpu: dict = field(default_factory=dict)            # (engine, rep) -> list of CPU times of the whole call [s]
    steps: dict = field(default_factory=dict)          # (engine, rep) -> int
    rhs: dict = field(default_factory=dict)            # (engine, rep) -> int

    def series(self, engine: str, rep: str, measure: str = "loop") -> list:
        """The repeats' times [s]: ``"loop"`` (the integration loop's wall time) or ``"cpu"`` (process CPU
        time of the whole call, setup included)."""
        return list((self.cpu if measure == "cpu" else self.times).get((engine, rep)) or [])

    def measure(self, engine: str) -> str:
        """What the verdicts compare: CPU time when it was recorded (other processes change it far less than
        wall time), else the loop's wall time."""
        return "cpu" if all(self.cpu.get(k) for k in self.times if k[0] == engine) and self.cpu else "loop"

    def median(self, engine: str, rep: str, measure: str = "loop") -> float:
        t = self.series(engine, rep, measure)
        return float(statistics.median(t)) if t else float("nan")

    def cpu_median(self, engine: str, rep: str) -> float:
        """Median process CPU time of the whole call [s]."""
        return self.median(engine, rep, "cpu")

    def spread(self, engine: str, rep: str, measure: str = "loop") -> float:
        """(max − min) / median of the repeats [1]."""
        t = self.series(engine, rep, measure)
        med = statistics.median(t) if t else 0.0
        return float((max(t) - min(t)) / med) if med > 0 else 0.0


def timing_engines() -> list[str]:
    """Both engines when the compiled one is available, else the reference engine alone."""
    return ["reference", "compiled"] if resolve_engine("auto") == "compiled" else ["reference"]


def time_cases(robot, cases, representations, *, duration: float, method: str, rtol: float,
               engines=None, repeats: dict | None = None, windows: dict | None = None,
               say=lambda msg: None) -> list[CaseTiming]:
    """Time each case in each representation on each engine: one untimed warm-up run, then repeats.

    Parameters
    ----------
    cases : list of (key, input, x0)
    duration : float [s]
        Simulated time of a compiled run (the report's runs).
    engines : list of str, optional
        Default :func:`timing_engines`.
    repeats : dict engine -> int, optional
        Timed repeats after the warm-up (default 7 compiled, 3 reference).
    windows : dict engine -> float [s], optional
        Simulated time of the timed runs per engine (default: ``duration`` compiled, ``min(duration, 0.05)``
        reference, whose numpy RHS costs about a millisecond a call).

    Returns
    -------
    list of CaseTiming, in the order of ``cases``.
    """
    engines = engines or timing_engines()
    repeats = {"compiled": 7, "reference": 3, **(repeats or {})}
    windows = {"compiled": duration, "reference": min(duration, 0.05), **(windows or {})}
    out = []
    for key, inp, x0 in cases:
        ct = CaseTiming(key)
        for engine in engines:
            span = float(windows[engine])
            ct.duration[engine] = span
            t_eval = np.linspace(0.0, span, int(round(span * 2000)) + 1)
            say(f"[paper] timing {key} on the {engine} engine: warm-up + {repeats[engine]} repeats of {span:g} s")
            for rep in representations:
                times, cpu = [], []
                for i in range(repeats[engine] + 1):
                    start, start_cpu = time.perf_counter(), time.process_time()
                    tr = hp.simulate(robot, x0, span, inp, representation=rep, method=method, rtol=rtol,
                                     t_eval=t_eval, engine=engine, progress=False)
                    elapsed, elapsed_cpu = time.perf_counter() - start, time.process_time() - start_cpu
                    if i:                                      # the first run loads kernels and caches
                        times.append(float(tr.stats.get("wall_time", elapsed)))
                        cpu.append(float(elapsed_cpu))
                ct.times[(engine, rep)] = times
                ct.cpu[(engine, rep)] = cpu
                ct.steps[(engine, rep)] = int(tr.stats.get("steps", 0))
                ct.rhs[(engine, rep)] = int(tr.stats.get("rhs_count", 0))
        out.append(ct)
    return out


def verdict_speed(ct: CaseTiming, engine: str, rep: str, base: str = "pressure") -> str:
    """How ``rep``'s median time compares with ``base``'s, in words that survive a skim: "alike" unless the
    difference exceeds both :data:`ALIKE_TOLERANCE` and the spread of the repeats. Compares CPU times when
    they were recorded (:meth:`CaseTiming.measure`)."""
    m = ct.measure(engine)
    tb, tr = ct.median(engine, base, m), ct.median(engine, rep, m)
    if not (tb > 0 and tr > 0):
        return "not measurable"
    ratio = tr / tb
    noise = max(ALIKE_TOLERANCE, ct.spread(engine, base, m), ct.spread(engine, rep, m))
    what = "CPU time" if m == "cpu" else "time"
    if abs(ratio - 1.0) <= noise:
        return f"alike ({ratio:.2f}× the {base} {what}, within the ±{noise:.0%} noise)"
    return (f"{ratio:.2f}× the {base} {what} ({'more' if ratio > 1 else 'less'} per run; the step counts "
            f"differ by {ct.steps[(engine, rep)] / max(ct.steps[(engine, base)], 1) - 1:+.1%})")


def short_verdict(ct: CaseTiming, engine: str, rep: str, base: str = "pressure") -> str:
    """``"1.12× (alike)"`` or ``"1.31×"``: ``rep``'s median time over ``base``'s ("alike" as in
    :func:`verdict_speed`)."""
    m = ct.measure(engine)
    tb, tr = ct.median(engine, base, m), ct.median(engine, rep, m)
    if not (tb > 0 and tr > 0):
        return "not measurable"
    return f"{tr / tb:.2f}×" + (" (alike)" if verdict_speed(ct, engine, rep, base).startswith("alike") else "")


def timing_section(timings: list[CaseTiming], titles: dict, representations) -> list[str]:
    """Markdown: counts first (load-independent), then medians with their spread, per engine."""
    lines = ["## Cost of the three representations", "",
             "Step counts and RHS evaluations do not depend on the machine or its load, so they come first. "
             "Times are the integration loop's, the median of repeated runs after one untimed warm-up run "
             "(which loads the compiled kernel and fills the caches), with the spread (max − min) / median "
             "of the repeats, and the median CPU time of the whole call (setup included; other processes "
             "affect it less than wall time). The reference (numpy) engine is timed on a shorter window of each "
             "case. The last column compares CPU times: on a loaded machine the wall time of a run grows with "
             "every other process, its CPU time far less. Two forms are called *alike* when their medians differ "
             f"by less than {ALIKE_TOLERANCE:.0%} or by less than the repeats' spread.", ""]
    engines = list(timings[0].duration) if timings else []
    for ct in timings:
        lines += [f"### {titles.get(ct.key, ct.key)}", "",
                  "| engine | representation | steps | RHS evaluations | simulated [s] | repeats | "
                  "median loop time [ms] | spread | median CPU time [ms] | spread | vs pressure |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        for engine in engines:
            for rep in representations:
                n = len(ct.times[(engine, rep)])
                lines.append(f"| {engine} | {rep} | {ct.steps[(engine, rep)]} | {ct.rhs[(engine, rep)]} | "
                             f"{ct.duration[engine]:g} | {n} | {1e3 * ct.median(engine, rep):.3g} | "
                             f"{ct.spread(engine, rep):.0%} | {1e3 * ct.cpu_median(engine, rep):.3g} | "
                             f"{ct.spread(engine, rep, 'cpu'):.0%} | "
                             f"{'—' if rep == 'pressure' else verdict_speed(ct, engine, rep)} |")
        lines.append("")
    return lines


def _paper_ratio(entry) -> tuple[float, float, float]:
    """Median of the conventional trials / median of the proposed ones, and the range over trial pairs."""
    conv, prop = np.asarray(entry["conventional"]), np.asarray(entry["proposed"])
    pair = conv / prop
    return float(np.median(conv) / np.median(prop)), float(pair.min()), float(pair.max())


def comparison_section(timings: list[CaseTiming], design: dict | None, representations,
                       runs=None) -> tuple[list[str], list[str]]:
    """The paper's Tables II–III and §V.D beside hydropin's numbers, with what reproduces.

    Parameters
    ----------
    timings : list of CaseTiming (keys ``table2``, ``table3`` are compared)
    design : dict or None
        :func:`hydropin.apps.paper.design.run_paper_design`'s result (or None when the design section
        did not run).
    runs : list of PaperRun, optional
        The report's runs; the ``fig3`` one is compared with the paper's Fig. 3 claim.

    Returns
    -------
    (lines, summary) : the section's markdown lines and one-line verdicts for the report's summary.
    """
    by_key = {ct.key: ct for ct in timings}
    casimir = "casimir" if "casimir" in representations else representations[-1]
    lines = ["## The paper's numbers beside hydropin's", "",
             f"Source: {PAPER_SOURCE}. The paper's times are seconds per run on its 2.0 GHz machine with "
             "Adams–Bashforth–Moulton at an unstated tolerance and duration; it reports no step or RHS counts. "
             "The ratio conventional / proposed is what can be compared across machines.", "",
             "| run | paper: conventional [s] (median of 5) | paper: proposed [s] | paper: conventional / proposed "
             "(range over trials) | hydropin steps, pressure / casimir | hydropin RHS evaluations, pressure / "
             "casimir | hydropin median CPU time, pressure / casimir | reproduces |",
             "|---|---:|---:|---|---|---:|---:|---|"]
    summary = []
    for key in ("table2", "table3"):
        entry, ct = PAPER[key], by_key.get(key)
        med, lo, hi = _paper_ratio(entry)
        if ct is None:
            continue
        engine = "compiled" if "compiled" in ct.duration else next(iter(ct.duration))
        sp, sc = ct.steps[(engine, "pressure")], ct.steps[(engine, casimir)]
        rp, rc = ct.rhs[(engine, "pressure")], ct.rhs[(engine, casimir)]
        m = ct.measure(engine)
        tratio = ct.median(engine, "pressure", m) / ct.median(engine, casimir, m)
        noise = ", alike within the noise" if verdict_speed(ct, engine, casimir).startswith("alike") else ""
        step_ratio = sp / max(sc, 1)
        ok = abs(step_ratio - med) < 0.25 * med
        verdict = ("yes" if ok else f"no: hydropin's forms take the same steps ({step_ratio:.2f}×), the paper's "
                   f"{med:.2f}× does not come from the change of coordinates")
        lines.append(f"| {entry['cite']} | {statistics.median(entry['conventional']):.2f} | "
                     f"{statistics.median(entry['proposed']):.2f} | {med:.2f}× ({lo:.2f}–{hi:.2f}) | "
                     f"{sp} / {sc} | {rp} / {rc} ({rp / max(rc, 1):.2f}×) | {tratio:.2f}× ({engine}{noise}) | "
                     f"{verdict} |")
        summary.append(f"{entry['cite'].split(',')[0]}: the paper's conventional form took {med:.2f}× the proposed "
                       f"form's time; hydropin's pressure and Casimir forms take {sp} and {sc} steps "
                       f"({'reproduces' if ok else 'does not reproduce'}).")
    lines.append("")
    fig3 = next((r for r in runs or () if r.key == "fig3"), None)
    if fig3 is not None and "pressure" in fig3.trajectories and casimir in fig3.trajectories:
        tp, tc = fig3.trajectories["pressure"], fig3.trajectories[casimir]
        dq = float(np.max(np.abs(tc.q - tp.q)))
        drift = float(np.max(np.abs(tp.q - tp.q[0])))
        finite = bool(np.all(np.isfinite(tp.q))) and drift < 1.0
        lines += [f"{PAPER['fig3']['cite']}: the paper says {PAPER['fig3']['claim']}. Here the pressure and "
                  f"{casimir} forms differ by at most {dq:.1e} rad, and the joints move at most {drift:.2e} rad from "
                  f"the start ({'reproduces' if finite else 'does not reproduce'}).", ""]
    if design:
        d = PAPER["design"]
        res, walls = design["results"], design["wall_times"]
        cases = sorted({c for c, _ in res})
        reps = [r for r in representations if any((c, r) == k for k in res for c in cases)]
        same_forms = all(np.allclose(res[(c, reps[0])].x, res[(c, r)].x, atol=1e-6) for c in cases for r in reps)
        differ = len(cases) > 1 and not np.allclose(res[(cases[0], reps[0])].x, res[(cases[1], reps[0])].x,
                                                     atol=1e-6)
        spread = max(float(np.max(np.ptp(res[(c, reps[0])].positions[-1], axis=0))) for c in cases)
        names = design.get("variables") or []
        corner = bool(names) and all(len(design.get("at_bounds", {}).get(f"Case {c} ({reps[0]})", [])) == len(names)
                                     for c in cases)
        tot = {r: sum(walls[(c, r)] for c in cases) for r in reps}
        evals = {r: sum(res[(c, r)].n_evaluations - res[(c, r)].n_cached for c in cases) for r in reps}
        rows = [("design time, conventional / proposed", f"{d['conventional']:.0f} s / {d['proposed']:.0f} s "
                 f"({d['conventional'] / d['proposed']:.2f}×)",
                 " / ".join(f"{r} {tot[r]:.2f} s" for r in reps) + " (simulated designs " +
                 " / ".join(str(evals[r]) for r in reps) + ")",
                 "no: same simulated designs and steps per design in both forms"
                 if len(set(evals.values())) == 1 else "see the counts"),
                ("both forms give the same optimum", "yes", "yes" if same_forms else "no",
                 "yes" if same_forms == d["same_optimum_both_forms"] else "no"),
                ("Case I and Case II give different designs (Figs. 5–6)", "yes",
                 "yes" if differ else "no: both end at the same design" + (", a corner of the box" if corner else ""),
                 "yes" if differ == d["cases_differ"] else "no (see the design section)"),
                ("all ten particles converge (Figs. 7–10)", "yes", f"final swarm spread {spread:.1e} m",
                 "yes" if spread < 1e-3 else "no"),
                ("optimised (a, b)", "drawn in Figs. 5–6, not printed", "in the design table", "not comparable")]
        lines += [f"Design optimisation ({d['cite']}):", "",
                  "| claim | paper | hydropin | reproduces |", "|---|---|---|---|"]
        lines += [f"| {a} | {b} | {c} | {e} |" for a, b, c, e in rows]
        lines.append("")
        summary.append(f"Design (§V.D): the paper's conventional optimisation took {d['conventional']:.0f} s against "
                       f"{d['proposed']:.0f} s; here both forms simulate the same designs with the same steps, "
                       f"and {'reach the same optimum, as in the paper' if same_forms else 'differ'}.")
    return lines, summary
