"""Performance benchmarks: prints the table of the README's performance section.

Usage::

    python benchmarks/run.py            # medians of 5 runs (several minutes)
    python benchmarks/run.py --quick    # fewer repeats and a smaller batch

Wall times are medians of repeated runs in this process; ratios are against
the baseline (``benchmarks/baseline.py``: dense NumPy model through
``solve_ivp`` RK45) run in the same process, so machine load cancels out
as far as possible. Errors are the largest tip-position difference from a
converged solution of the same discretisation, relative to that solution's
peak tip deflection.
"""

from __future__ import annotations

import os

# Small matrices: one BLAS thread is fastest, and threaded BLAS stalls when other
# processes load the cores (set these variables yourself to override).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import functools  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baseline import simulate_baseline  # noqa: E402

import flexctl  # noqa: E402
from flexctl.sim import fast  # noqa: E402
from flexctl.sim.batch import Case, run_case, simulate_many  # noqa: E402

TOL = dict(rtol=1e-6, atol=1e-9)
TIGHT = dict(rtol=1e-11, atol=1e-14)
MODES = 3


def timed(fn, repeat):
    """Median wall time in s of ``repeat`` calls and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def tip_error(arm, X, ref):
    """Max tip-position error over peak tip deflection of ``ref`` (a SimulationResult)."""
    tip = arm.tip_position(X[:, : arm.n_q])
    return np.linalg.norm(tip - ref.tip, axis=1).max() / np.abs(ref.tip_deflection).max()


def arm_of(n, **kw):
    return flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=n, **kw))


def paper_step(rows, repeat, base_repeat):
    """Target 1: the paper's step maneuver, joint PD, 4 elements, undamped."""
    arm, pd, man = arm_of(4), flexctl.PD(), flexctl.Maneuver(profile="step")
    ref = fast.simulate_fast(arm, pd, man, 1.5, **TIGHT)
    tb, (_, Xb, nb) = timed(lambda: simulate_baseline(arm, pd.kp, pd.kd, man, 1.5, **TOL),
                            base_repeat)
    rows.append(("paper step", 4, "baseline: dense numpy + RK45", tb, 1.0, nb,
                 tip_error(arm, Xb, ref)))
    ts, rs = timed(lambda: flexctl.simulate(arm, pd, man, 1.5, backend="scipy", **TOL), 1)
    rows.append(("paper step", 4, "flexctl.simulate (numpy, arrow solve)", ts, tb / ts, rs.nfev,
                 tip_error(arm, rs.x, ref)))
    tc, rc = timed(lambda: fast.simulate_fast(arm, pd, man, 1.5, **TOL), repeat)
    rows.append(("paper step", 4, "compiled RK45", tc, tb / tc, rc.nfev, tip_error(arm, rc.x, ref)))
    tm, rm = timed(lambda: fast.simulate_fast(arm, pd, man, 1.5, modes=MODES, **TOL), repeat)
    rows.append(("paper step", 4, f"compiled RK45, {MODES} modes/link", tm, tb / tm, rm.nfev,
                 tip_error(arm, rm.x, ref)))
    agree = np.abs(rc.x - Xb).max(axis=0) / (np.abs(Xb).max(axis=0) + 1e-12)
    return tb, f"compiled vs baseline, largest state difference / state peak: {agree.max():.1e}"


def _timed_split(flag, on, arm, controller, man, solver, reps):
    """``timed`` of a compiled 1.5 s run with ``solver`` and ``implicit.<flag>`` set to
    ``on`` (restored to True after)."""
    from flexctl.sim import implicit

    setattr(implicit, flag, on)
    try:
        return timed(lambda: fast.simulate_fast(arm, controller, man, 1.5, method=solver,
                                                **TOL), reps)
    finally:
        setattr(implicit, flag, True)


def step_scaling(rows, repeat, elements, tb):
    """The paper's step (continuous joint PD, undamped) at growing element counts: RK45
    against Radau, which splits off what the step sets ringing (``implicit.SPLIT_CONTINUOUS``),
    and Radau without that split (up to 16 elements: at 32 it takes minutes)."""
    pd, man = flexctl.PD(), flexctl.Maneuver(profile="step")
    times: dict[str, list[float]] = {"RK45": [], "Radau": []}
    for n in elements:
        arm = arm_of(n)
        ref = fast.simulate_fast(arm, pd, man, 1.5, method="RK45", **TIGHT)
        reps = 1 if n >= 16 else repeat
        for label in ("RK45", "Radau", "Radau, ringing not split"):
            if "not split" in label and n > 16:
                continue
            t, r = _timed_split("SPLIT_CONTINUOUS", "not split" not in label, arm, pd, man,
                                label.split(",")[0], reps)
            times.setdefault(label, []).append(t)
            rows.append(("paper step", n, f"compiled {label}", t, tb / t, r.nfev,
                         tip_error(arm, r.x, ref)))
    return [f"paper step, {label}: wall time {elements[0]} -> {elements[-1]} elements grows "
            f"x{t[-1] / t[0]:.2f}" for label, t in times.items() if len(t) == len(elements)]


def scaling(rows, repeat, elements):
    """Target 2: quintic rest-to-rest (1.0 s, simulated 1.5 s) at growing element counts."""
    pd, man = flexctl.PD(), flexctl.Maneuver(profile="quintic", duration=1.0)
    arm4 = arm_of(4)
    tb, (_, Xb, nb) = timed(lambda: simulate_baseline(arm4, pd.kp, pd.kd, man, 1.5, **TOL), 1)
    ref4 = fast.simulate_fast(arm4, pd, man, 1.5, **TIGHT)
    rows.append(("quintic", 4, "baseline: dense numpy + RK45", tb, 1.0, nb,
                 tip_error(arm4, Xb, ref4)))
    times = {"full": [], "radau": [], "default": [], "modes": []}
    for n in elements:
        arm = arm_of(n)
        ref = ref4 if n == 4 else fast.simulate_fast(arm, pd, man, 1.5, method="RK45", **TIGHT)
        reps = 1 if n >= 32 else repeat
        tf, rf = timed(lambda arm=arm: fast.simulate_fast(arm, pd, man, 1.5, method="RK45",
                                                          **TOL), reps)
        tr, rr = timed(lambda arm=arm: fast.simulate_fast(arm, pd, man, 1.5, method="Radau",
                                                          **TOL), repeat)
        td, rd = timed(lambda arm=arm: flexctl.simulate(arm, pd, man, 1.5, **TOL), repeat)
        tm, rm = timed(lambda arm=arm: fast.simulate_fast(arm, pd, man, 1.5, modes=MODES, **TOL),
                       repeat)
        for key, t in (("full", tf), ("radau", tr), ("default", td), ("modes", tm)):
            times[key].append(t)
        rows.append(("quintic", n, "compiled RK45, full model", tf, tb / tf, rf.nfev,
                     tip_error(arm, rf.x, ref)))
        rows.append(("quintic", n, "compiled Radau, full model", tr, tb / tr, rr.nfev,
                     tip_error(arm, rr.x, ref)))
        rows.append(("quintic", n, f"flexctl.simulate default (auto: {rd.info['method']}), "
                     "full model", td, tb / td, rd.nfev, tip_error(arm, rd.x, ref)))
        rows.append(("quintic", n, f"compiled RK45, {MODES} modes/link", tm, tb / tm, rm.nfev,
                     tip_error(arm, rm.x, ref)))
    notes = []
    for key, label in (("full", "full model, RK45"), ("radau", "full model, Radau"),
                       ("default", "full model, default path (method='auto')"),
                       ("modes", f"{MODES} modes/link")):
        t = np.array(times[key])
        slope = np.polyfit(np.log(elements), np.log(t), 1)[0]
        notes.append(f"{label}: wall time {elements[0]} -> {elements[-1]} elements grows "
                     f"x{t[-1] / t[0]:.2f}, exponent {slope:.2f} (t ~ n^p)")
    return notes


#: the smooth Radau run (continuous PD) at the largest mesh of ``sampled``, by damping: its
#: median wall time (s) and the run itself
_SMOOTH: dict[float, tuple[float, object]] = {}
#: pairs of runs behind the ratio to the smooth run
_PAIRS = 11


def _paired_ratio(run, yardstick, pairs):
    """The shortest wall time of ``run()`` over the shortest of ``yardstick()``, each run
    ``pairs`` times in turn, and the median of the pairs' ratios: (min ratio, median ratio).

    This machine's speed moves by 30 % and more over minutes, and single pairs of the
    1 ms PD at 32 + 32 elements and its smooth run moved from 3.9 to 6.7 over seven pairs
    in a row (medians of seven from 5.2 to 5.8); other work only ever adds time, and the
    ratio of the shortest of interleaved runs moved by 1 to 3 % between such series (5.84,
    5.82, 5.55, 5.37; against the default path at 4 elements 11.94, 12.10, 10.98, 11.33)."""
    a, b = [], []
    for _ in range(pairs):
        t0 = time.perf_counter()
        run()
        t1 = time.perf_counter()
        yardstick()
        t2 = time.perf_counter()
        a.append(t1 - t0)
        b.append(t2 - t1)
    return min(a) / min(b), statistics.median([x / y for x, y in zip(a, b)])


def _growth_notes(label, sizes, runs):
    """The growth from ``sizes[0]`` to ``sizes[-1]`` elements of the split Radau run and of the
    default path (``runs``: {(method, n): run}; "auto" at the first size), as ratios of the
    shortest of interleaved runs (:func:`_paired_ratio`)."""
    n0, n1 = sizes[0], sizes[-1]
    big = runs["Radau", n1]
    notes = []
    for name, method in (("Radau", "Radau"),
                         (f"the default path (Radau at {n1}, auto at {n0})", "auto")):
        low, mid = _paired_ratio(big, runs[method, n0], _PAIRS)
        notes.append(f"{label}, {name}: wall time {n0} -> {n1} elements grows x{low:.2f} (the "
                     f"shortest of {_PAIRS} runs of each in turn; the median of their ratios "
                     f"x{mid:.2f})")
    return notes


def _smooth_note(label, damping, n, run):
    """The split run ``run`` at ``n`` elements against the smooth run of the same arm."""
    if damping not in _SMOOTH:
        return []
    t, smooth = _SMOOTH[damping]
    low, mid = _paired_ratio(run, smooth, _PAIRS)
    return [f"{label}, damping {damping:g}: at {n} elements {low:.2f} times the smooth Radau "
            f"run of the same arm (continuous PD; the shortest of {_PAIRS} runs of each in "
            f"turn; the median of their ratios {mid:.2f}; the smooth run's median alone "
            f"{t * 1e3:.1f} ms)"]


def sampled(rows, repeat, elements):
    """A 1 ms sampled joint PD (zero-order hold) on the quintic at growing element counts,
    structural damping 1e-4 and none: RK45 against Radau (its step sizes on a ladder of the
    sample time, factorisations kept across samples, the torque steps' transients split off
    in closed form) and Radau without the split (``implicit.SPLIT_SAMPLED = False``); at the
    largest mesh also the smooth Radau run of the same arm under the continuous PD, the
    yardstick of a sampled run's cost there."""
    pd, man = flexctl.PD(sample_time=1e-3), flexctl.Maneuver(profile="quintic", duration=1.0)
    arm4 = arm_of(4)
    tb, _ = timed(lambda: simulate_baseline(arm4, pd.kp, pd.kd, man, 1.5, **TOL), 1)
    notes = []
    for damping in (1e-4, 0.0):
        times = {"RK45": [], "Radau": [], "Radau, transients not split": []}
        for n in elements:
            arm = arm_of(n, structural_damping=(damping, damping))
            ref = fast.simulate_fast(arm, pd, man, 1.5, method="RK45", **TIGHT)
            for method in times:
                # the split Radau's runs are short at every size: timed as often as the rest
                reps = repeat if n < 32 or method == "Radau" else 1
                t, r = _timed_split("SPLIT_SAMPLED", "not split" not in method, arm, pd, man,
                                    method.split(",")[0], reps)
                times[method].append(t)
                rows.append((f"quintic, 1 ms sampled PD, damping {damping:g}", n,
                             f"compiled {method}", t, tb / t, r.nfev, tip_error(arm, r.x, ref)))
        for method, t in times.items():
            notes.append(f"1 ms sampled PD, damping {damping:g}, {method}: wall time "
                         f"{elements[0]} -> {elements[-1]} elements grows x{t[-1] / t[0]:.2f}")
        arms = {n: arm_of(n, structural_damping=(damping, damping))
                for n in (elements[0], elements[-1])}
        runs = {(m, n): functools.partial(flexctl.simulate, arms[n], pd, man, 1.5, method=m,
                                          **TOL) for m in ("Radau", "auto") for n in arms}
        notes += _growth_notes(f"1 ms sampled PD, damping {damping:g}", elements, runs)
        arm = arm_of(elements[-1], structural_damping=(damping, damping))

        def smooth(arm=arm):
            return fast.simulate_fast(arm, flexctl.PD(), man, 1.5, method="Radau", **TOL)

        t, r = timed(smooth, repeat)
        rows.append((f"quintic, continuous PD, damping {damping:g}", elements[-1],
                     "compiled Radau (smooth)", t, tb / t, r.nfev, float("nan")))
        _SMOOTH[damping] = t, smooth
        notes += _smooth_note("1 ms sampled PD, Radau", damping, elements[-1],
                              runs["Radau", elements[-1]])
        auto = [min(a, b) for a, b in zip(times["RK45"], times["Radau"])]
        notes.append(f"1 ms sampled PD, damping {damping:g}, the faster of the two at each "
                     f"size: {elements[0]} -> {elements[-1]} elements grows "
                     f"x{auto[-1] / auto[0]:.2f}")
    return notes


def sampled_output_feedback(rows, repeat, elements):
    """2 ms sampled output feedback from the encoders phi and gamma on the 1 s quintic at
    growing element counts (structural damping 1e-4 s), RK45 against Radau: the demo's
    certified H-infinity law (:func:`flexctl.demo.robust_design`, 18 states) and an LQG
    (discrete LQR with a Kalman filter, exact readings, 20 states), both designed on the
    4 + 4 arm and run on each mesh (as a robust law is judged; the LQG in its state-space
    form on the encoders, :meth:`flexctl.LQGController.on_arm`: its full-order filter does
    not design from 12 + 12 on, where the hub encoders leave clusters of overdamped poles the
    observability check and the Riccati solver cannot resolve)."""
    from flexctl.demo import DEMO_SAMPLE_TIME, robust_design
    from flexctl.design.lqr import DESIGN_OUTPUTS
    from flexctl.paper import PAPER_END

    man = flexctl.Maneuver(profile="quintic", duration=1.0)
    pd = flexctl.PD(sample_time=1e-3)
    tb, _ = timed(lambda: simulate_baseline(arm_of(4), pd.kp, pd.kd, man, 1.5, **TOL), 1)
    import importlib.util

    slycot = importlib.util.find_spec("slycot") is not None  # the H-inf law needs it
    labels = ("H-inf", "LQG") if slycot else ("LQG",)
    arm4 = arm_of(4, structural_damping=(1e-4, 1e-4))
    hinf = robust_design(arm4) if slycot else None
    sensors = flexctl.Sensors(noise_std=0.0, quantization=0.0)
    sys4 = flexctl.linearize(arm4, *PAPER_END, outputs=DESIGN_OUTPUTS + ("gamma",))
    lqg = flexctl.design_lqg(sys4, flexctl.design_lqr(sys4, sample_time=DEMO_SAMPLE_TIME).K,
                             sensors=sensors, sample_time=DEMO_SAMPLE_TIME, Qn=1e-3,
                             Rn=np.diag([1e-8, 1e-8]))
    notes = [] if hinf else ["2 ms H-inf: not run (needs slycot: pip install '.[robust]')"]
    for label in labels:
        times: dict[str, list[float]] = {"RK45": [], "Radau": []}
        sizes = list(elements)
        arms, laws = {}, {}
        for n in sizes:
            arm = arms[n] = arm_of(n, structural_damping=(1e-4, 1e-4))
            law = laws[n] = (hinf if label == "H-inf" else lqg).on_arm(arm)
            ref = fast.simulate_fast(arm, law, man, 1.5, method="RK45", **TIGHT)
            for method in times:
                reps = repeat if n < 32 or method == "Radau" else 1
                t, r = timed(lambda arm=arm, c=law, m=method: fast.simulate_fast(
                    arm, c, man, 1.5, method=m, **TOL), reps)
                times[method].append(t)
                rows.append((f"quintic, 2 ms {label} (phi, gamma), damping 1e-4", n,
                             f"compiled {method}", t, tb / t, r.nfev, tip_error(arm, r.x, ref)))
        notes += [f"2 ms {label}, damping 1e-4, {method}: wall time {sizes[0]} -> {sizes[-1]} "
                  f"elements grows x{t[-1] / t[0]:.2f}" for method, t in times.items()]
        runs = {(m, n): functools.partial(flexctl.simulate, arms[n], laws[n], man, 1.5,
                                          method=m, **TOL)
                for m in ("Radau", "auto") for n in (sizes[0], sizes[-1])}
        notes += _growth_notes(f"2 ms {label}, damping 1e-4", sizes, runs)
        notes += _smooth_note(f"2 ms {label}, Radau", 1e-4, sizes[-1], runs["Radau", sizes[-1]])
    return notes


def _cpu() -> float:
    """CPU time in s of this process (all threads) and of its reaped children."""
    import resource

    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _batched(run, reps):
    """Median wall time of ``run()`` and its CPU time per call (this process and children)."""
    c0 = _cpu()
    tw, _ = timed(run, reps)
    return tw, (_cpu() - c0) / reps


def _one_by_one(fn, items):
    """Wall and CPU time per item of ``fn`` on each item, one after the other here, and
    the results."""
    c0, w0 = _cpu(), time.perf_counter()
    out = [fn(item) for item in items]
    return (time.perf_counter() - w0) / len(items), (_cpu() - c0) / len(items), out


def _ratio_note(label, n, workers, wall, cpu, single, cpu_single):
    return (f"{label}: per run, wall x workers / runs = {wall * workers / n / single:.2f} x a "
            f"single run ({single * 1e3:.1f} ms); CPU {cpu / n / cpu_single:.2f} x a single "
            f"run's; wall {wall / n / single:.2f} x")


def batch(rows, repeat, n_cases, tb):
    """Target 3: per-run cost of a sweep across workers against a single run, in the same run.

    A single run's cost is the mean of the same cases run one by one in this process, before
    and after the batches (a change of machine load shows in both); a batch of N runs on
    ``w`` workers costs ``wall x w / N`` per run, 1.0 being perfect scaling.
    """
    from flexctl.demo import reference_designs
    from flexctl.design.robustness import _point

    pd, man = flexctl.PD(), flexctl.Maneuver(profile="step")
    cases = [Case(flexctl.ArmParameters(payload_mass=m), pd, man, 1.5, options=TOL)
             for m in np.linspace(0.0, 0.02, n_cases)]
    run_case(cases[0])  # load the compiled kernels before timing
    workers = os.cpu_count() or 1
    reps = max(1, repeat // 2)
    notes = [f"batch section: {workers} cores, load average {os.getloadavg()[0]:.2f} at start"]

    def threads():
        with ThreadPoolExecutor(workers) as ex:
            return simulate_many(cases, executor=ex)

    before = _one_by_one(run_case, cases)
    nfev = sum(r.nfev for r in before[2])
    runs = [(label, _batched(make, reps)) for label, make in (
        ("process pool", lambda: simulate_many(cases)), ("thread pool", threads))]
    after = _one_by_one(run_case, cases)
    t1, cpu1 = (before[0] + after[0]) / 2, (before[1] + after[1]) / 2
    for label, (wall, cpu) in runs:
        rows.append((f"batch x{n_cases}", 4, f"simulate_many, {label}, {workers} workers", wall,
                     tb * n_cases / wall, nfev, float("nan")))
        notes.append(_ratio_note(f"payload sweep x{n_cases}, {label}", n_cases, workers, wall,
                                 cpu, t1, cpu1))

    arm = arm_of(4)
    lqg = reference_designs(arm, lqg="textbook")["LQG"]
    # 8 payloads x 12 poses: each worker process pays a fixed start (some 50 ms on 2 cores:
    # the memory pages it copies from this process as its first point touches them), which
    # a map of a few dozen 25 ms points does not amortise
    masses = [0.0, 0.001, 0.002, 0.003, 0.005, 0.007, 0.01, 0.02]
    poses = [(phi, beta) for phi in (0.0, 0.3, 0.768) for beta in (0.0, 0.384, 1.0, 1.5)]
    tasks = [(arm.params.replace(payload_mass=m), lqg, p) for m in masses for p in poses]
    _point(tasks[0])  # load python-control's and the analysis's caches
    before = _one_by_one(_point, tasks)
    wall, cpu = _batched(lambda: flexctl.robustness_map(arm, lqg, payload_mass=masses,
                                                        poses=poses), reps)
    after = _one_by_one(_point, tasks)
    rows.append(("robustness map", 4, f"{len(masses)} payloads x {len(poses)} poses, LQG, "
                 f"process pool, {workers} workers", wall, float("nan"), 0, float("nan")))
    notes.append(_ratio_note(f"robustness map {len(masses)} x {len(poses)}, LQG, process pool",
                             len(tasks), workers, wall, cpu, (before[0] + after[0]) / 2,
                             (before[1] + after[1]) / 2))
    notes.append(f"load average at the end of the batch section: {os.getloadavg()[0]:.2f}")
    return notes


def design(rows, repeat):
    """Target 4: linearise and design an LQR at 16 elements per link."""
    from flexctl.design.lqr import design_lqr
    from flexctl.model.linearization import linearize

    arm = arm_of(16)
    tl, sys_ = timed(lambda: linearize(arm, 0.3, 0.2), repeat)
    td, des = timed(lambda: design_lqr(arm, pose=(0.3, 0.2)), repeat)
    nan = float("nan")
    rows.append(("linearise", 16, f"linearize ({sys_.nstates} states)", tl, nan, 0, nan))
    rows.append(("LQR design", 16, "design_lqr (linearise + Riccati)", td, nan, 0, nan))
    return [f"LQR closed-loop poles: slowest real part {des.poles.real.max():.3g} rad/s"]


def analysis(rows, repeat):
    """Closed-loop analysis: the textbook 4 + 4 LQG (``reference_designs(arm,
    lqg="textbook")``), and a 5 x 3 robustness map of it."""
    from flexctl.demo import reference_designs

    arm = arm_of(4)
    lqg = reference_designs(arm, lqg="textbook")["LQG"]

    def one():
        an = flexctl.analyze(arm, lqg)
        return an, an.sensitivity_peak("input"), an.disk_margin("input")

    ta, (an, pk, dm) = timed(one, repeat)
    nan = float("nan")
    rows.append(("analyze", 4, f"analyze LQG ({an.poles.size} poles, {an.grid.size} "
                 "frequencies; peak, disk margin)", ta, nan, 0, nan))
    masses, poses = [0.0, 0.002, 0.01, 0.05, 0.1], [(0.768, 0.384), (0.0, 0.0), (0.0, 1.5)]
    with ThreadPoolExecutor(1) as pool:
        tm, rm = timed(lambda: flexctl.robustness_map(arm, lqg, payload_mass=masses,
                                                      poses=poses, executor=pool), 1)
    rows.append(("robustness map", 4, "5 payloads x 3 poses, LQG, one thread", tm, nan, 0, nan))
    tp, _ = timed(lambda: flexctl.robustness_map(arm, lqg, payload_mass=masses, poses=poses), 1)
    rows.append(("robustness map", 4, f"5 payloads x 3 poses, LQG, process pool "
                 f"({os.cpu_count()} workers)", tp, nan, 0, nan))
    return [f"LQG input sensitivity peak {pk.value:.3g} at {pk.frequency_hz:.1f} Hz, disk margin "
            f"{dm.alpha:.3g}; robustness map: {rm.verdict}"]


def _state_error(res, ref):
    """Largest state difference over that state's peak, over every state."""
    return (np.abs(res.x - ref.x).max(axis=0) / np.maximum(np.abs(ref.x).max(axis=0),
                                                          1e-300)).max()


AGREE = dict(rtol=1e-9, atol=1e-12)  # where both paths take the same steps


def _tight_agreement(arm, ctrl, man, t_final, **run):
    """Largest state difference / peak of the two paths at AGREE tolerances, and whether
    they took the same number of steps."""
    res = flexctl.simulate(arm, ctrl, man, t_final, **AGREE, **run)
    ref = flexctl.simulate(arm, ctrl, man, t_final, backend="scipy", **AGREE, **run)
    assert res.info.get("backend") == "compiled"
    return _state_error(res, ref), res.nfev == ref.nfev


def _replay_error(ctrl, arm, res):
    """Largest torque / controller-state difference of a sampled run from its replay through
    the controller's own methods at the run's plant states (the quantised readings check)."""
    step = round(ctrl.sample_time / (res.t[1] - res.t[0]))
    idx = np.arange(0, res.t.size - 1, step)
    err = 0.0
    for i, j in zip(idx[:-1], idx[1:]):
        ref = res.maneuver(res.t[i])
        tau = ctrl.output(arm, res.t[i], res.xc[i], res.x[i], ref)
        nxt = ctrl.update(arm, res.t[i], res.xc[i], res.x[i], ref, res.tau[i])
        err = max(err, np.abs(tau - res.tau[i]).max(), np.abs(nxt - res.xc[j]).max())
    return err / max(np.abs(res.xc).max(), 1e-300)


def _kinds(arm, vertical, lqg):
    """The controller kinds compiled beyond the demo's four, on the 4+4 arm (``lqg``: its LQG)."""
    import dataclasses

    from flexctl.demo import DEMO_SAMPLE_TIME, DEMO_SENSORS, PAPER_END

    ts = DEMO_SAMPLE_TIME
    lin = flexctl.linearize(arm, *PAPER_END)
    vlin = flexctl.linearize(vertical, *PAPER_END)
    rng = np.random.default_rng(0)
    return [
        ("LQR integral + anti-windup, limit 0.3/0.05 N m", arm,
         flexctl.design_lqr(lin, integral=True).controller(), (0.3, 0.05)),
        ("LQR designed for a 1-sample delay", arm,
         flexctl.design_lqr(lin, sample_time=ts, delay=1, integral=True).controller(
             feedforward="rigid"), None),
        ("Delayed(LQG), 1 sample", arm,
         flexctl.Delayed(dataclasses.replace(lqg, sensors=dataclasses.replace(
             DEMO_SENSORS, quantization=0.0))), None),
        ("LQR scheduled on theta2 (3 points)", arm,
         flexctl.design_lqr(arm, schedule=(0.0, 0.2, 0.4)).controller(feedforward="rigid"), None),
        ("LQG scheduled on theta2 (3 points), 2 ms", arm, flexctl.design_scheduled_lqg(
            arm, schedule=(-0.4, -0.2, 0.0), sample_time=ts, Qn=1e-3,
            sensors=dataclasses.replace(DEMO_SENSORS, quantization=0.0)), None),
        ("LQG reduced to 8 states (reduce_lqg)", arm,
         flexctl.reduce_lqg(lqg, 8, arm=arm).controller, None),
        ("OpenLoop torque record", arm,
         flexctl.OpenLoop(0.02 * rng.normal(size=(500, 2)), sample_time=ts), None),
        ("PD under gravity", vertical, flexctl.PD(), None),
        ("LQR integral under gravity", vertical,
         flexctl.design_lqr(vlin, integral=True).controller(), None),
        ("LQR with rigid feedforward under gravity", vertical,
         flexctl.design_lqr(vlin).controller(feedforward="rigid"), None),
    ]


def controllers(rows, repeat):
    """Target: the demo's four designs (PD, tuned PD, LQR, LQG) compared on the compiled path."""
    import dataclasses

    from flexctl.demo import PAPER_END, reference_designs

    arm = arm_of(4)
    designs = reference_designs(arm)
    man = flexctl.Maneuver(profile="quintic", duration=1.0, end=PAPER_END)
    flexctl.compare(arm, designs, man, 2.0)  # load the kernels
    tc, cc = timed(lambda: flexctl.compare(arm, designs, man, 2.0), repeat)
    ts, cs = timed(lambda: flexctl.compare(arm, designs, man, 2.0, backend="scipy"), 1)
    nan = float("nan")
    errs = []
    for name, r in cc.results.items():
        assert r.info.get("backend") == "compiled", name
        if name != "LQG":  # quantised encoders: checked below
            same = "same steps" if r.nfev == cs.results[name].nfev else (
                f"steps part: {r.nfev} vs {cs.results[name].nfev} evaluations")
            errs.append(f"{name} {_state_error(r, cs.results[name]):.1e} ({same})")
    # the LQG's encoders are quantised: a reading within round-off of a step reads one quantum
    # apart on the two paths, so check the same loop unquantised, and the quantised run's
    # readings by replaying it through the controller's own methods
    lqg = designs["LQG"]
    plain = dataclasses.replace(lqg, sensors=dataclasses.replace(lqg.sensors, quantization=0.0))
    lqg_err = _state_error(flexctl.simulate(arm, plain, man, 2.0),
                           flexctl.simulate(arm, plain, man, 2.0, backend="scipy"))
    replay = _replay_error(lqg, arm, cc.results["LQG"])
    tight = []
    for name, ctrl in designs.items():
        err, same = _tight_agreement(arm, plain if name == "LQG" else ctrl, man, 2.0)
        tight.append(f"{name} {err:.1e}" + ("" if same else " (steps part)"))
    nfev = sum(r.nfev for r in cc.results.values())
    rows.append(("compare x4", 4, "compare, backend='scipy'", ts, 1.0, nfev, nan))
    rows.append(("compare x4", 4, "compare, compiled (default)", tc, ts / tc, nfev, nan))
    notes = [f"compare of {', '.join(designs)} (quintic, 2 s): compiled {tc:.3f} s, "
             f"{ts / tc:.1f} x faster than backend='scipy' ({ts:.2f} s); largest state "
             f"difference / state peak: {', '.join(errs)}, LQG without quantisation "
             f"{lqg_err:.1e}; quantised LQG replayed through its own methods: {replay:.1e} of "
             f"its state's peak (once a step is accepted on one path and rejected on the other "
             f"the runs differ at the solver tolerance, not round-off); at rtol 1e-9, atol "
             f"1e-12: {', '.join(tight)} (LQG without quantisation)"]
    vertical = arm_of(4, gravity=9.81, structural_damping=1e-3)
    short = flexctl.Maneuver(profile="quintic", duration=0.5, end=PAPER_END)
    for name, a, ctrl, limit in _kinds(arm, vertical, lqg):
        run = dict(torque_limit=limit)
        flexctl.simulate(a, ctrl, short, 0.05, **run)  # the check and the kernels
        def one(backend, a=a, ctrl=ctrl, run=run):
            return flexctl.simulate(a, ctrl, short, 1.0, backend=backend, **run)

        tk, rk = timed(lambda: one("auto"), repeat)
        tsc, rs = timed(lambda: one("scipy"), 1)
        assert rk.info.get("backend") == "compiled", name
        err = _state_error(rk, rs)
        err_tight, same = _tight_agreement(a, ctrl, short, 1.0, **run)
        rows.append((name, 4, "scipy", tsc, 1.0, rs.nfev, nan))
        rows.append((name, 4, "compiled", tk, tsc / tk, rk.nfev, nan))
        notes.append(f"{name} (quintic, 1 s): compiled {tk * 1e3:.1f} ms, {tsc / tk:.0f} x "
                     f"faster than scipy; largest state difference / peak {err:.1e}"
                     + ("" if rk.nfev == rs.nfev else " (steps part)")
                     + f", at rtol 1e-9 {err_tight:.1e}" + ("" if same else " (steps part)"))
    return notes


def filters(rows, repeat, quick):
    """Target: EKF and UKF on the nonlinear 4 + 4 arm at 0.5 ms sampling, compiled vs NumPy.

    The true trajectory is the arm under a sampled joint PD through a small maneuver; the
    filters start 30 / 20 mrad off and run ``estimate`` (measurements, update, predict) over
    it. The NumPy reference (``backend="python"``) runs over the first part only, the compiled
    filters over all of it and over that same part (for the ratio and the agreement).
    """
    from flexctl.design.estimation import estimate, nonlinear_filter
    from flexctl.design.sensors import Sensors

    arm, ts = arm_of(4), 5e-4
    t_motion, t_ref = 0.4, (0.01 if quick else 0.05)
    man = flexctl.Maneuver(end=(0.2, 0.1), duration=0.3)
    pd = flexctl.PD.from_rigid_spec(arm, 8.0, 0.5, sample_time=ts)
    run = flexctl.simulate(arm, pd, man, t_motion, ts)
    short = flexctl.simulate(arm, pd, man, t_ref, ts)
    sensors = Sensors(noise_std=1e-4, seed=3)
    x0 = arm.pose_state(0.03, -0.02)
    P0 = np.diag([1e-5] * arm.n_q + [1e-2] * arm.n_q)

    def make(kind, backend):
        return nonlinear_filter(arm, sensors, ts, Qn=1e-3, x_hat0=x0, P0=P0, kind=kind,
                                backend=backend)

    nan, notes = float("nan"), []
    for kind in ("ekf", "ukf"):
        estimate(short, make(kind, "compiled"), sensors)  # load the kernels
        tp, ep = timed(lambda kind=kind: estimate(short, make(kind, "python"), sensors), 1)
        tc, ec = timed(lambda kind=kind: estimate(short, make(kind, "compiled"), sensors),
                       repeat)
        c0 = time.process_time()
        reps = max(1, repeat // 2)
        tl, el = timed(lambda kind=kind: estimate(run, make(kind, "compiled"), sensors), reps)
        cpu = (time.process_time() - c0) / reps  # wall minus what other processes took
        f = make(kind, "compiled")
        per_sample = (2 * arm.n_x + 1) * 4 * f.substeps if kind == "ukf" else (
            2 * arm.n_x + 4 * f.substeps)  # dynamics calls: sigma points x RK4, or A and RK4
        gap = (np.abs(ec.x_hat - ep.x_hat).max(axis=0) / np.abs(ep.x_hat).max(axis=0)).max()
        tip = np.abs(ec.tip_deflection_hat - ep.tip_deflection_hat).max() / np.abs(
            ep.tip_deflection).max()
        label = kind.upper()
        rows.append((f"{label} {ts * 1e3:g} ms", 4, f"estimate {t_ref:g} s, backend='python'",
                     tp, 1.0, per_sample * ep.t.size, nan))
        rows.append((f"{label} {ts * 1e3:g} ms", 4, f"estimate {t_ref:g} s, compiled", tc,
                     tp / tc, per_sample * ec.t.size, tip))
        rows.append((f"{label} {ts * 1e3:g} ms", 4, f"estimate {t_motion:g} s, compiled", tl,
                     nan, per_sample * el.t.size, nan))
        notes.append(
            f"{label} at 4 + 4, {ts * 1e3:g} ms: compiled {tl / t_motion:.3f} s of wall time per "
            f"s of motion ({tl / el.t.size * 1e6:.0f} us per sample; CPU {cpu / t_motion:.3f} "
            f"s per s), python "
            f"{tp / t_ref:.1f} s per s: {tp / tc:.0f} x faster; largest estimate difference "
            f"/ state peak {gap:.1e}")
    return notes


ROOT = Path(__file__).resolve().parents[1]


def _run_python(args, env=None, cpu=False):
    """Wall time in s of ``python args`` in a fresh interpreter (flexctl from this tree).

    With ``cpu``, (wall, CPU) in s: the CPU time (user + system) of the child, which
    a machine shared with other work inflates far less than the wall time.
    """
    import resource

    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, cwd=ROOT)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    used = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return (wall, used) if cpu else wall


def startup(rows, repeat):
    """Target: fresh-interpreter start-up, and a first run with an empty compile cache."""
    nan = float("nan")
    bare = statistics.median(_run_python(["-c", "pass"]) for _ in range(repeat))
    imp = statistics.median(_run_python(["-c", "import flexctl"]) for _ in range(repeat))
    hlp = statistics.median(_run_python(["-m", "flexctl", "--help"]) for _ in range(repeat))
    rows.append(("startup", "", "python -c pass (the interpreter alone)", bare, nan, 0, nan))
    rows.append(("startup", "", "python -c 'import flexctl'", imp, nan, 0, nan))
    rows.append(("startup", "", "python -m flexctl --help", hlp, nan, 0, nan))
    from flexctl import kernels_build

    with tempfile.TemporaryDirectory() as tmp:
        demo = ["-m", "flexctl", "demo", "--quiet", "--out", str(Path(tmp) / "out")]
        shipped = Path(tmp) / "kernels"
        t0 = time.perf_counter()
        kernels_build.build(shipped, quiet=True)  # what pip install . does while it builds
        build = time.perf_counter() - t0
        # the first run after pip install .: numba's cache empty, the shipped kernels there
        first = {"NUMBA_CACHE_DIR": str(Path(tmp) / "empty"), "FLEXCTL_KERNELS": str(shipped)}
        cold, cold_cpu = _run_python(demo, first, cpu=True)
        # without shipped kernels (an editable install): numba compiles, then caches
        cache = {"NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache"), "FLEXCTL_KERNELS": ""}
        jit, jit_cpu = _run_python(demo, cache, cpu=True)
        warm, warm_cpu = min(_run_python(demo, cache, cpu=True)
                             for _ in range(max(1, repeat // 3)))
    rows.append(("first run", 4, "compile the kernels (part of pip install .)", build, nan, 0,
                 nan))
    rows.append(("first run", 4, "flexctl demo, empty compile cache, kernels from install",
                 cold, nan, 0, nan))
    rows.append(("first run", 4, "flexctl demo, empty compile cache, no shipped kernels", jit,
                 nan, 0, nan))
    rows.append(("first run", 4, "flexctl demo, compile cache filled", warm, nan, 0, nan))
    return [f"start-up: import flexctl {imp:.3f} s, flexctl --help {hlp:.3f} s (the interpreter "
            f"alone {bare:.3f} s); first demo after pip install . with an empty compile cache "
            f"{cold / warm:.2f} x a warm one ({cold:.2f} s vs {warm:.2f} s; CPU time "
            f"{cold_cpu:.2f} s vs {warm_cpu:.2f} s, {cold_cpu / warm_cpu:.2f} x); without the "
            f"shipped kernels {jit / warm:.2f} x ({jit:.1f} s, CPU {jit_cpu / warm_cpu:.2f} x); "
            f"compiling them took {build:.0f} s of the install"]


def exudyn(rows, repeat, elements=(4, 32)):
    """Target 2: the default path against Exudyn's ANCF model of the same arm, in this run."""
    import exudyn_arm

    why = exudyn_arm.available()
    if why:
        return [f"Exudyn rows skipped: {why}"]
    pd, man = flexctl.PD(), flexctl.Maneuver(profile="quintic", duration=1.0)
    notes = []
    for n in elements:
        arm = arm_of(n)
        exudyn_arm.simulate_exudyn(arm, pd, man, 0.01)  # the first build loads Exudyn
        walls = []
        for _ in range(1 if n >= 32 else repeat):
            te, tip, wall = exudyn_arm.simulate_exudyn(arm, pd, man, 1.5)
            walls.append(wall)
        tx = statistics.median(walls)
        td, rd = timed(lambda arm=arm: flexctl.simulate(arm, pd, man, 1.5, **TOL), repeat)
        ref = fast.simulate_fast(arm, pd, man, 1.5, method="RK45", **TIGHT)
        rows.append(("quintic", n, "Exudyn: ANCF cables, generalised-alpha, 1 ms", tx, np.nan,
                     None, np.nan))
        rows.append(("quintic", n, f"flexctl.simulate default (auto: {rd.info['method']})", td,
                     np.nan, rd.nfev, tip_error(arm, rd.x, ref)))
        notes.append(f"{n} elements per link: flexctl's default path {tx / td:.1f} x faster than "
                     f"Exudyn (same run); Exudyn's tip differs from flexctl's converged one by "
                     f"{exudyn_arm.tip_difference(arm, ref, te, tip):.2e} of its peak deflection "
                     "(consistent-mass, geometrically exact ANCF with axial stiffness, the "
                     "reference held over each 1 ms step, vs the lumped small-deflection "
                     "model)")
    return notes


def mass(rows, repeat, elements=(4, 8, 16, 32)):
    """Consistent against lumped mass on the quintic: cost on the default path, and how the
    peak tip deflection converges (against 16 consistent elements, stiffened for the
    stiffened rows), with Exudyn if present."""
    pd, man = flexctl.PD(), flexctl.Maneuver(profile="quintic", duration=1.0)
    peak_ref = {stiff: np.abs(flexctl.simulate(
        arm_of(16, mass="consistent", geometric_stiffening=stiff), pd, man, 1.5, rtol=1e-9,
        atol=1e-12).tip_deflection).max() for stiff in (False, True)}
    notes, cost = [], {}
    for n in elements:
        for kind in ("lumped", "consistent", "consistent, stiffening"):
            stiff = "," in kind
            arm = arm_of(n, mass=kind.split(",")[0], geometric_stiffening=stiff)
            t, res = timed(lambda arm=arm: flexctl.simulate(arm, pd, man, 1.5, **TOL),
                           1 if n >= 32 else repeat)
            cost[kind, n] = t
            err = abs(np.abs(res.tip_deflection).max() / peak_ref[stiff] - 1)
            label = "consistent mass, stiffening" if stiff else f"{kind} mass"
            rows.append(("quintic", n, f"{label}, default path (auto: {res.info['method']}); "
                         f"error: peak tip deflection vs 16 consistent{', stiffening' * stiff}",
                         t, np.nan, res.nfev, err))
    for n in elements:
        notes.append(f"{n} elements per link: consistent mass costs "
                     f"{cost['consistent', n] / cost['lumped', n]:.2f} x the lumped default path,"
                     f" with stiffening {cost['consistent, stiffening', n] / cost['lumped', n]:.2f}"
                     " x")
    import exudyn_arm

    why = exudyn_arm.available()
    if why:
        return notes + [f"Exudyn comparison skipped: {why}"]
    for n in (8, 16):
        arm = arm_of(n)
        te, tip, angles, joint2, _ = exudyn_arm.simulate_exudyn(arm, pd, man, 1.5,
                                                                with_angles=True)
        for kind in ("lumped", "consistent"):
            for stiff in (False, True):
                a = arm_of(n, mass=kind, geometric_stiffening=stiff)
                res = flexctl.simulate(a, pd, man, 1.5, **TOL)
                worst, peak = exudyn_arm.deflection_difference(a, res, te, tip, angles, joint2)
                notes.append(f"{n} elements, {kind} mass{', stiffening' if stiff else ''}: tip "
                             f"deflection vs Exudyn's, largest difference {worst:.2%}, peaks "
                             f"{peak:.2%} of the peak")
    return notes


def friction(rows, repeat, elements=(4, 8)):
    """Joint friction 0.01 N m and dampers 0.01 N m s/rad on both joints, the 1 s quintic and
    0.5 s at rest under the continuous PD: compiled RK45 against Radau, with the method
    ``"auto"`` takes (the dampers' rate near rest, :func:`flexctl.sim.methods.joint_rate`,
    counts as the highest frequency in a smooth run's stiff test). The ratio column is RK45's
    time over the row's, in this run."""
    from flexctl.sim import methods

    pd, man = flexctl.PD(), flexctl.Maneuver(profile="quintic", duration=1.0)
    notes = []
    for n in elements:
        arm = arm_of(n, coulomb_friction=(0.01, 0.01), joint_damping=(0.01, 0.01))
        ref = fast.simulate_fast(arm, pd, man, 1.5, method="RK45", **TIGHT)
        t = {}
        for method in ("RK45", "Radau"):
            t[method], r = timed(lambda arm=arm, m=method: fast.simulate_fast(
                arm, pd, man, 1.5, method=m, **TOL), repeat)
            rows.append(("quintic, friction 0.01 N m, joint dampers 0.01 N m s/rad", n,
                         f"compiled {method}", t[method], t["RK45"] / t[method], r.nfev,
                         tip_error(arm, r.x, ref)))
        notes.append(f"friction, {n} elements per link: \"auto\" takes "
                     f"{methods.resolve_method('auto', arm, pd, man)} (highest frequency "
                     f"{methods.highest_frequency(arm):.3g} rad/s, the dampers' rate "
                     f"{methods.joint_rate(arm):.3g} 1/s); Radau {t['RK45'] / t['Radau']:.1f} "
                     "x faster than RK45")
    return notes


def _old_update(panel, axes):
    """What one slider move cost before the panel kept its runs: every design redesigned and
    re-simulated, ``analyze`` of each, the figure (``axes``, not the panel's) replotted."""
    from flexctl.sim.comparison import RESIDUAL_WINDOW

    ctrls = {name: panel._design_one(name) for name in panel._keys()}
    man = panel._maneuver()
    t_final = max(panel.t_final, float(man.t_end) + RESIDUAL_WINDOW)
    cmp = flexctl.compare(panel.arm, ctrls, man, t_final, panel.dt_out)
    verdicts = {n: flexctl.analyze(panel.arm, c, panel.pose).summary() for n, c in ctrls.items()}
    for ax in axes:
        ax.clear()
    for k, (name, r) in enumerate(cmp.results.items()):
        style = dict(color=f"C{k}", lw=max(0.8, 2.6 - 0.8 * k))
        axes[0].plot(r.t, r.phi, label=f"{name}: phi", **style)
        axes[0].plot(r.t, r.beta, ls="--", label=f"{name}: beta", **style)
        axes[1].plot(r.t, 1e3 * r.tip_deflection, label=name, **style)
        axes[2].plot(r.t, r.tau[:, 0], label=name, **style)
        axes[3].plot(r.t, r.tau[:, 1], label=name, **style)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.axvline(cmp.maneuver.t_end, color="0.6", lw=0.8)
        ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return verdicts


def panel(rows, repeat):
    """The tuning panel at 4 + 4 elements, headless: one slider move, by part.

    Each move changes one slider (back and forth between two values); the time is the
    median of ``panel.latency`` over ``2 x repeat`` moves, with the CPU time of this process
    (every thread; other jobs on the machine inflate it less). The baseline, in this process, is
    what a move cost before the panel kept its runs (:func:`_old_update`: every design
    redesigned and re-simulated, ``analyze`` of each, the figure replotted), on the same
    panel. The figure's PNG, what a notebook adds to show it, is timed apart.
    """
    import io

    import matplotlib.pyplot as plt

    from flexctl.interactive import tune
    from flexctl.paper import paper_maneuver

    arm, man = arm_of(4), paper_maneuver("quintic", 1.0)
    nan, notes = float("nan"), []
    groups = ((("pd", "lqr"), ("pd_hz", "torque")),
              (("pd", "lqr", "lqg"), ("pd_hz", "torque", "joint_angle", "lqg_torque",
                                      "noise_ratio")))
    for designs, moves in groups:
        p = tune(arm, man, designs=designs, save_dir=tempfile.gettempdir())
        tag = "panel " + "+".join(d.upper() for d in designs)
        fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8.5, 8.5), layout="constrained")
        plt.close(fig)
        c0 = time.process_time()
        tb, _ = timed(lambda p=p, axes=axes: _old_update(p, axes), repeat)
        cb = (time.process_time() - c0) / repeat
        rows.append((tag, 4, "before: every design re-run, analyze, figure replotted; CPU "
                     f"{1e3 * cb:.1f} ms", tb, 1.0, 0, nan))
        for key in moves + ("shaper",):
            w = p.sliders[key]
            values = ("none", "zv") if key == "shaper" else (w.value, w.value * 1.5)
            lat, cpu = [], []
            for k in range(2 * repeat):
                c0 = time.process_time()  # this process, every thread: less load-dependent
                w.value = values[(k + 1) % 2]
                cpu.append(time.process_time() - c0)
                lat.append(p.latency)
            w.value = values[0]
            med = {part: statistics.median(getattr(x, part) for x in lat)
                   for part in ("design", "simulate", "analyze", "draw", "total")}
            parts = ", ".join(f"{part} {1e3 * med[part]:.1f}" for part in
                              ("design", "simulate", "analyze", "draw"))
            rows.append((tag, 4, f"move {key} (redoes {'+'.join(lat[-1].changed)}): {parts} ms; "
                         f"CPU {1e3 * statistics.median(cpu):.1f} ms", med["total"],
                         tb / med["total"], 0, nan))
        tr, _ = timed(lambda p=p: p.figure.savefig(io.BytesIO(), format="png"), repeat)
        ta, _ = timed(lambda p=p: p.analyze(), 1)
        notes.append(f"{tag} (4 + 4, quintic 1 s, simulated 2 s, load average "
                     f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores): a move before "
                     f"{tb * 1e3:.0f} ms; the figure as PNG (what a notebook adds to show it, "
                     f"not in the headless times) {tr * 1e3:.0f} ms; the full analyze verdict "
                     f"of every design, on request, {ta * 1e3:.0f} ms")
    return notes


def print_table(rows):
    head = ("case", "elements", "method", "wall [s]", "x baseline", "RHS calls",
            "tip error / peak")
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for case, n, method, wall, ratio, nfev, err in rows:
        r = "" if np.isnan(ratio) else f"{ratio:.1f}"
        e = "" if np.isnan(err) else f"{err:.1e}"
        w = f"{wall * 1e3:.2f} ms" if wall < 0.1 else f"{wall:.3f} s"
        print(f"| {case} | {n} | {method} | {w} | {r} | {nfev or ''} | {e} |")


SECTIONS = ("startup", "controllers", "step", "scaling", "sampled", "exudyn", "mass", "friction",
            "batch",
            "design", "analysis", "filters", "robust", "mpc", "panel")


def mpc(rows, quick):
    """Torque limits: the MPC and the planned maneuver on the Table I arm at 4+4 (and, unless
    quick, 8+8 and the De Luca & Siciliano arm)."""
    from flexctl.design.mpc import LOOKAHEAD_HOLD
    from flexctl.io.files import load_arm_parameters

    # (name, arm, limit in N m, MPC run in s, plan design modes, MPC weights and hold): the
    # De Luca arm is heavier (0.3 N m, a rigid minimum time of 2.4 s): its MPC looks 1.19 s
    # ahead with weights for its torque and tip, and its low modes need four modes per link
    table = {"weights": None, "hold": LOOKAHEAD_HOLD}
    cases = [("Table I", arm_of(4), 0.03, 4.0, 2, table)]
    if not quick:
        deluca = flexctl.FlexibleArm(load_arm_parameters(
            Path(__file__).resolve().parents[1] / "examples" / "arms"
            / "deluca_siciliano_1991.toml"))
        long_hold = (1,) * 4 + (2,) * 4 + (6,) * 4 + (20,) * 4 + (120,) * 4
        cases += [("Table I", arm_of(8), 0.03, 4.0, 2, table),
                  ("De Luca & Siciliano", deluca, 0.3, 8.0, 2, table),
                  ("De Luca & Siciliano", deluca, 0.3, 8.0, 4, {
                      "weights": flexctl.LQRWeights(torque=0.3, tip_error=0.003),
                      "hold": long_hold})]
    notes = []
    for k, (name, arm, lim, t_final, modes, mpc_kw) in enumerate(cases):
        notes += _mpc_case(rows, quick, name, arm, lim, estimator=k == 0, t_final=t_final,
                           design_modes=modes, mpc_kw=mpc_kw)
    return notes


def _mpc_case(rows, quick, name, arm, lim, *, estimator, t_final, design_modes, mpc_kw):
    """One arm: the integral LQR baseline (with the MPC's weights too when they are not the
    presets), the MPC (20 moves; the time of one step), the plan and its tracking, on the
    nonlinear arm, to (0.768, 0.384) rad at 2 ms."""
    from flexctl.sim.comparison import metrics

    end, ts = (0.768, 0.384), 2e-3
    nan, notes = float("nan"), []
    elements = "+".join(map(str, arm.params.n_elements))
    tag = f"{name} {elements}, limit {lim:g} N m"
    w = mpc_kw["weights"]
    for prof, weights in (("quintic", None), ("step", None)) + ((("step", w),) if w else ()):
        man = flexctl.Maneuver(end=end, profile=prof, duration=1.0)
        lqr = flexctl.design_lqr(arm, weights, pose=end, sample_time=ts,
                                 integral=True).controller()
        tl, r = timed(lambda man=man, lqr=lqr: flexctl.simulate(arm, lqr, man, 10.0,
                                                              torque_limit=lim), 1)
        m = metrics(r)
        wtag = "" if weights is None else f" ({weights!r})"
        rows.append((f"{tag}, {prof}", elements, "integral LQR, anti-windup" + wtag, tl, nan,
                     r.nfev, nan))
        notes.append(f"{tag}: integral LQR with anti-windup{wtag}, {prof}: tip within 1 mm from "
                     f"{m['settling_time_s'] + man.t_end:.3f} s after the start, phi overshoot "
                     f"{m['phi_overshoot_pct']:.1f} %, beta overshoot "
                     f"{m['beta_overshoot_pct']:.1f} %")
    man = flexctl.Maneuver(end=end, profile="step")
    kinds = [("full state", {})]
    if estimator:
        kinds.append(("Kalman filter on phi, gamma", {"measured": ("phi", "gamma")}))
    for label, kw in kinds:
        c = flexctl.design_mpc(arm, end, sample_time=ts, horizon=20, torque_limit=lim,
                               **mpc_kw, **kw)
        label += f", {sum(c.hold) * ts:.3g} s ahead" + ("" if w is None else f", {w!r}")
        tm, r = timed(lambda c=c: flexctl.simulate(arm, c, man, t_final, torque_limit=lim), 1)
        m, info = metrics(r), r.info["mpc"]
        rows.append((f"{tag}, step", elements, f"MPC, 20 moves, {label}", tm, nan, r.nfev, nan))
        # one step (estimate, QP, torque) at the samples of the run, timed alone
        ks = np.arange(r.t.size - 1)
        ks = ks[np.isclose(r.t[ks] / ts, np.round(r.t[ks] / ts))]  # the sample instants
        times, cpu = [], []
        for k in ks:
            x, xc, ref = r.x[k], r.xc[k], man(r.t[k])
            c.__dict__["_last"] = None
            t0, c0 = time.perf_counter(), time.thread_time()
            c.step(arm, float(r.t[k]), xc, x, ref)
            cpu.append(time.thread_time() - c0)  # CPU time: without preemption by other jobs
            times.append(time.perf_counter() - t0)
        times, cpu = np.array(times), np.array(cpu)
        notes.append(f"{tag}: MPC ({label}, {c.solver}), step: tip within 1 mm from "
                     f"{m['settling_time_s']:.3f} s after the start, phi overshoot "
                     f"{m['phi_overshoot_pct']:.1f} %, beta overshoot "
                     f"{m['beta_overshoot_pct']:.1f} %, largest |tau| "
                     f"{np.abs(r.tau).max(axis=0).round(6).tolist()} N m; "
                     f"{info['solves']} solves, {info['mean_iterations']:.2f} iterations on "
                     f"average, at most {info['max_iterations']}, {info['fallbacks']} fallbacks; "
                     f"one step (wall) median {np.median(times) * 1e3:.3f} ms, 99th percentile "
                     f"{np.percentile(times, 99) * 1e3:.3f} ms, largest "
                     f"{times.max() * 1e3:.3f} ms, {int(np.sum(times >= 5e-4))} over 0.5 ms; "
                     f"CPU time median {np.median(cpu) * 1e3:.3f} ms, largest "
                     f"{cpu.max() * 1e3:.3f} ms over {times.size} samples (load average "
                     f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores); controller time "
                     f"of the run {times.sum():.3f} s for {t_final:g} s")
    tp, (plan, tracker, rep) = timed(lambda: flexctl.plan_maneuver(
        arm, (0.0, 0.0), end, torque_limit=lim, design_modes=design_modes), 1)
    tag += f", design_modes={design_modes}"
    rows.append((f"{tag}, plan", elements, "plan_maneuver (bisection of LPs)", tp, nan, 0, nan))
    tt, r = timed(lambda: flexctl.simulate(arm, tracker, plan, plan.t_end + 1.0,
                                           torque_limit=lim), 1)
    rows.append((f"{tag}, plan", elements, "planned maneuver tracked by the LQR", tt, nan,
                 r.nfev, nan))
    err = np.linalg.norm(r.tip - arm.rigid_tip_position(*end), axis=1)
    notes.append(f"{tag}: planned maneuver {rep['duration_s']:.3f} s, the rigid arm's minimum "
                 f"time {rep['rigid_minimum_time_s']:.3f} s (ratio {rep['ratio_to_rigid']:.3f}),"
                 f" planned in {tp:.1f} s; tracked by the LQR with its feedforward on the "
                 f"nonlinear arm: tip within {err[r.t >= plan.t_end - 1e-9].max() * 1e3:.3f} mm "
                 f"of the target from the planned end on (1 s simulated after it), largest "
                 f"|tau| {np.abs(r.tau).max(axis=0).round(6).tolist()} N m")
    return notes


def robust(rows, quick):
    """Robust design: a certificate over the default set, one design_robust, and a gain
    schedule checked over the continuum."""
    from flexctl.demo import reference_designs

    arm = arm_of(4)
    lqg = reference_designs(arm, lqg="textbook")["LQG"]
    nan = float("nan")
    tc, cert = timed(lambda: flexctl.certify(arm, lqg, flexctl.DEFAULT_UNCERTAINTY,
                                             flexctl.Requirements(disk_margin=0.3)), 1)
    rows.append(("certify", 4, f"textbook LQG over the default set ({len(cert.table)} points, "
                 "serial)", tc, nan, 0, nan))
    u = flexctl.Uncertainty(payload_mass=(0, 0.01), structural_damping=(1e-4, 1e-3),
                            flexural_rigidity_scale=(0.9, 1.1), delay_samples=(0, 1),
                            poses=[(0.768, 0.384), (0, 1.5), (0.3, 0.3)])
    # quick: the winning candidate alone, certified on the design mesh; else every route and
    # 8+8
    from flexctl.design.robust import CERTIFIED_LQG

    cands = [("lqg", dict(CERTIFIED_LQG))] if quick else None
    td, d = timed(lambda: flexctl.design_robust(
        arm, u, flexctl.Requirements(disk_margin=0.3), sample_time=2e-3, candidates=cands,
        mesh=None if quick else (8, 8)), 1)
    rows.append(("design_robust", 4, f"{len(d.candidates)} candidate(s), issue set"
                 + ("" if quick else ", certified on 8+8"), td, nan, 0, nan))
    # a gain schedule over the continuum of theta2, against frozen loops at the same count of
    # evenly spaced angles (the baseline in this process: what the walk costs per loop)
    sched = flexctl.design_lqr(arm, schedule=np.linspace(-np.pi, np.pi, 5))
    tw, walk = timed(lambda: sched.stability_over(arm), 1)
    grid = np.linspace(-np.pi, np.pi, walk.n_evaluations)
    tg, _ = timed(lambda: sched.check_stability(arm, grid), 1)
    rows.append(("schedule check", 4, f"5 LQR over +-pi, continuum walk ({walk.n_evaluations} "
                 "loops)", tw, nan, 0, nan))
    rows.append(("schedule check", 4, "the same number of evenly spaced frozen loops", tg, nan,
                 0, nan))
    return [f"certify: textbook LQG {cert.verdict} over {len(cert.table)} points; design_robust: "
            f"{d.route} {'certified' if d.certified else 'NOT certified'}, worst disk margin "
            f"{d.certificate.table.disk_margin.min():.3g}",
            f"schedule check: {len(walk.unstable)} unstable range(s) "
            + ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in walk.unstable)
            + f" rad; walk / grid of as many loops: x{tw / tg:.2f}"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats, smaller batch")
    p.add_argument("--only", metavar="NAME[,NAME]", help=f"run only these of {', '.join(SECTIONS)}")
    args = p.parse_args(argv)
    only = set(SECTIONS if args.only is None else args.only.split(","))
    if only - set(SECTIONS):
        p.error(f"unknown section(s) {', '.join(sorted(only - set(SECTIONS)))}")
    repeat, base_repeat, n_cases = (3, 1, 24) if args.quick else (5, 3, 64)
    rows, notes = [], []
    if "startup" in only:  # fresh interpreters first, before this process loads the kernels
        notes += startup(rows, repeat)
    fast.simulate_fast(arm_of(1), flexctl.PD(), flexctl.Maneuver(), 0.01)  # load kernels
    fast.simulate_fast(arm_of(1), flexctl.PD(), flexctl.Maneuver(), 0.01, modes=1)
    tb = None
    if "controllers" in only:
        notes += controllers(rows, repeat)
    if "step" in only:
        tb, agree = paper_step(rows, repeat, base_repeat)
        notes.append(agree)
        notes += step_scaling(rows, repeat, [4, 8, 16, 32], tb)
    if "scaling" in only:
        notes += scaling(rows, repeat, [4, 8, 16, 32])
    if "sampled" in only:
        notes += sampled(rows, repeat, [4, 8, 16, 32])
        notes += sampled_output_feedback(rows, repeat, [4, 8, 16, 32])
    if "exudyn" in only:
        notes += exudyn(rows, repeat)
    if "mass" in only:
        notes += mass(rows, repeat)
    if "friction" in only:
        notes += friction(rows, repeat)
    if "batch" in only:
        if tb is None:
            tb = timed(lambda: simulate_baseline(arm_of(4), flexctl.PD().kp, flexctl.PD().kd,
                                                 flexctl.Maneuver(), 1.5, **TOL), 1)[0]
        notes += batch(rows, repeat, n_cases, tb)
    if "design" in only:
        notes += design(rows, 2 * repeat)
    if "analysis" in only:
        notes += analysis(rows, repeat)
    if "filters" in only:
        notes += filters(rows, repeat, args.quick)
    if "robust" in only:
        notes += robust(rows, args.quick)
    if "mpc" in only:
        notes += mpc(rows, args.quick)
    if "panel" in only:
        notes += panel(rows, repeat)
    print(f"flexctl benchmarks, {os.cpu_count()} cores, rtol {TOL['rtol']:g}, atol {TOL['atol']:g};"
          f" converged reference: compiled RK45 at rtol {TIGHT['rtol']:g}")
    print()
    print_table(rows)
    print()
    for line in notes:
        print("- " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
