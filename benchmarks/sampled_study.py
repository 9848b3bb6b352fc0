"""Ways to cut the cost of a sampled law on a fine mesh, measured against a converged run.

A 1 ms sampled joint PD on the 1 s quintic (1.5 s) costs Radau 24 steps per sample at 32
elements per link: after every torque jump the error control follows the elastic transient
(overdamped modes that decay in about the damping constant, 0.1 ms; undamped modes that ring).
This script measures the remedy in the library and two outside it, so that their numbers can
be reproduced:

``split``
    The compiled Radau as the library runs it: the transients of the torque steps split off in
    closed form from a modal model of the held-torque plant
    (:func:`flexctl.sim.implicit.radau_interval`), the model rebuilt when due; against the model
    rebuilt at every sample (the fewest steps the split can give: what the model's drift costs),
    without moving what rings in the integrated part into the split at each sample
    (``implicit.SPLIT_RECAPTURE = math.inf``) and against no split
    (``implicit.SPLIT_SAMPLED = False``). Steps per sample, builds of the
    model, wall time (one run after a warm-up; machine-dependent), tip error, the Newton
    iterations of a sample's first step (the one after the torque's jump) and of the other
    steps on average, and the rejected steps (of which first steps).

``step``
    The paper's step under the continuous joint PD (undamped), where the compiled Radau
    splits off what the step sets ringing (``implicit.SPLIT_CONTINUOUS``). From the
    converged run's state at ``t0`` (0.1 and 0.3 s): the share of each fast mode's ringing
    (its spectral peak over the next 50 ms) that a closed form fitted there leaves (the
    closed loop's Jacobian at that state, the ringing estimated from the rate,
    ``w_k y' / lam_k``), and the compiled Radau's steps over the next 20 ms from that state,
    with the split and without.
``exponential``
    Krogstad's fourth-order exponential Runge-Kutta method (ETDRK4) on ``x' = L x + g(x)``,
    one step per sample, with ``L`` the Jacobian of the held-torque plant at the state of every
    ``N``-th sample and ``g = f - L x``. The stiff linear part is then integrated exactly,
    whatever the transient. The phi functions are computed exactly, from the exponential of the
    block matrix ``[[hL, I, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0]`` (scipy's ``expm``). From an
    eigendecomposition of ``L`` (``--phi eig``) they are not accurate enough once ``L`` is
    a few samples old, likely because the overdamped pairs near critical damping make the
    eigenvectors ill-conditioned.
``velocity-atol``
    Radau (``solve_ivp``, one solve per sample, the Jacobian of the first sample) with the
    absolute tolerance of the velocities scaled by a factor, the positions' left at 1e-9.
``drift``
    What a build of the split's modal model on the mass drift is made of: the singular
    values of the drift of the position block of the held plant's Jacobian
    (:func:`flexctl.sim.loop.mass_drift`) between the library's states at 0.5 s and 2, 10 and
    30 samples later (its rank bounds what a low-rank update of the modes could save), the
    size of the first-order correction of the modes over that drift, and the compiled
    parts of such a build timed alone (median of 200 calls): the drift itself, the
    correction (:func:`flexctl.sim.implicit._corrected_modes`: three products and an
    inverse of order n_q), and a product and an inverse of order n_q for scale.

The error is the largest tip-position difference from the compiled RK45 run at rtol 1e-11,
atol 1e-14, over the peak tip deflection (as in ``benchmarks/run.py``). The cost column of
``exponential`` is what one refresh of ``L`` costs (the compiled Jacobian and the four
phi functions at the two step sizes), here in NumPy and SciPy.

Usage::

    python benchmarks/sampled_study.py --study split --elements 4 8 16 32
    python benchmarks/sampled_study.py --study step --elements 4 8
    python benchmarks/sampled_study.py                       # both, 4 / 8 / 16 elements
    python benchmarks/sampled_study.py --study exponential --elements 4 16 --every 5 20
    python benchmarks/sampled_study.py --cost --elements 16 32   # one refresh of L, timed
    python benchmarks/sampled_study.py --study drift --elements 32 --damping 1e-4
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.integrate
import scipy.linalg

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import flexctl  # noqa: E402
from flexctl.sim import fast, loop  # noqa: E402
from flexctl.sim.propagation import ArmFlow  # noqa: E402

TS, T_FINAL = 1e-3, 1.5
TIGHT = dict(rtol=1e-11, atol=1e-14)


class Plant:
    """The held-torque plant x' = f(x, tau) of ``arm`` (compiled accelerations) and its Jacobian
    (central differences in compiled code, :meth:`flexctl.sim.propagation.ArmFlow.jacobian`)."""

    def __init__(self, arm: flexctl.FlexibleArm):
        self.arm, (self.P, self.dims) = arm, loop.pack_arm(arm)
        self.nq = arm.n_q
        self.W, self.acc = np.empty(self.nq), np.empty(self.nq)
        self.jacobian = ArmFlow(arm, TS, 1).jacobian

    def f(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        nq = self.nq
        loop.accel_full(self.P, self.dims, x[:nq], x[nq:], tau, self.W, self.acc)
        return np.concatenate((x[nq:], self.acc))


def phi_functions(L: np.ndarray, h: float) -> list[np.ndarray]:
    """phi_0 .. phi_3 of h L, exactly (the exponential of a block matrix)."""
    n = L.shape[0]
    B = np.zeros((4 * n, 4 * n))
    B[:n, :n] = h * L
    for k in range(3):
        B[k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n] = np.eye(n)
    E = scipy.linalg.expm(B)
    return [E[:n, k * n:(k + 1) * n] for k in range(4)]


def phi_functions_eig(L: np.ndarray, h: float) -> list[np.ndarray]:
    """phi_0 .. phi_3 of h L from the eigendecomposition of L (inaccurate here: see above)."""
    lam, V = np.linalg.eig(L)
    Vi, z = np.linalg.inv(V), h * lam
    small = np.abs(z) < 1e-2
    out = []
    for k in range(4):
        p = np.empty_like(z)
        p[small] = sum(z[small] ** j / math.factorial(j + k) for j in range(12))
        zb = z[~small]
        p[~small] = (np.exp(zb) - sum(zb**j / math.factorial(j) for j in range(k))) / zb**k
        out.append(np.real(V @ (p[:, None] * Vi)))
    return out


PHI = {"expm": phi_functions, "eig": phi_functions_eig}


def reference(arm, pd, man):
    return fast.simulate_fast(arm, pd, man, T_FINAL, dt_out=TS, method="RK45", **TIGHT)


def tip_error(arm, X, ref) -> float:
    tip = arm.tip_position(X[:, : arm.n_q])
    return float(np.linalg.norm(tip - ref.tip, axis=1).max() / np.abs(ref.tip_deflection).max())


def exponential(arm, pd, man, ref, every: int, phi: str = "expm") -> tuple[float, float]:
    """ETDRK4, one step per sample, L refreshed every ``every`` samples: (tip error, s/refresh)."""
    plant, h, x = Plant(arm), TS, ref.x[0].copy()
    X, cost, n_ref = [x.copy()], 0.0, 0
    for k in range(round(T_FINAL / TS)):
        t = k * TS
        tau = pd.output(arm, t, None, x, man(t))
        if k % every == 0:
            c0 = time.perf_counter()
            L = plant.jacobian(x, tau)
            E, P1, P2, P3 = PHI[phi](L, h)
            Eh, P1h, P2h, _ = PHI[phi](L, h / 2)
            cost, n_ref = cost + time.perf_counter() - c0, n_ref + 1

        def g(y, tau=tau, L=L):
            return plant.f(y, tau) - L @ y

        Nu = g(x)
        a = Eh @ x + h / 2 * P1h @ Nu
        Na = g(a)
        b = a + h * P2h @ (Na - Nu)
        Nb = g(b)
        c = E @ x + h * P1 @ Nu + 2 * h * P2 @ (Nb - Nu)
        Nc = g(c)
        x = E @ x + h * ((P1 - 3 * P2 + 4 * P3) @ Nu + (2 * P2 - 4 * P3) @ (Na + Nb)
                         + (4 * P3 - P2) @ Nc)
        X.append(x.copy())
    return tip_error(arm, np.array(X), ref), cost / n_ref


def velocity_atol(arm, pd, man, ref, scale: float) -> tuple[float, float]:
    """Radau per sample with the velocities' atol scaled: (tip error, steps per sample)."""
    plant, x, nq = Plant(arm), ref.x[0].copy(), arm.n_q
    atol = np.full(x.size, 1e-9)
    atol[nq:] *= scale
    J = plant.jacobian(x, np.zeros(2))
    X, steps, n = [x.copy()], 0, round(T_FINAL / TS)
    for k in range(n):
        t = k * TS
        tau = pd.output(arm, t, None, x, man(t))
        sol = scipy.integrate.solve_ivp(lambda t, y, tau=tau: plant.f(y, tau), (t, t + TS), x,
                                        method="Radau", rtol=1e-6, atol=atol,
                                        jac=lambda t, y: J)
        x = sol.y[:, -1]
        X.append(x.copy())
        steps += sol.t.size - 1
    return tip_error(arm, np.array(X), ref), steps / n


def split(arm, pd, man, ref) -> dict[str, tuple]:
    """The compiled Radau with the split when due, rebuilt every sample, without the
    recapture of what rings in the integrated part, and off: {label: (steps per sample,
    wall time in s, builds of the modal model, tip error, (Newton iterations of a
    sample's first step, of an other step; means), first steps rejected, steps
    rejected)}."""
    from flexctl.sim import implicit

    held, real = [], implicit.workspace

    def workspace(*args):
        held.append(real(*args))
        return held[-1]

    out = {}
    names = ("workspace", "SPLIT_SAMPLED", "SPLIT_REBUILD_EVERY", "SPLIT_RECAPTURE")
    saved = [getattr(implicit, name) for name in names]
    implicit.workspace = workspace
    try:
        for label, on, every, recapture in (
                ("when due", True, 0, saved[3]), ("every sample", True, 1, saved[3]),
                ("no recapture", True, 0, math.inf), ("off", False, 0, saved[3])):
            implicit.SPLIT_SAMPLED, implicit.SPLIT_REBUILD_EVERY = on, every
            implicit.SPLIT_RECAPTURE = recapture
            fast.simulate_fast(arm, pd, man, T_FINAL, dt_out=TS, method="Radau")  # warm-up
            t0 = time.perf_counter()
            res = fast.simulate_fast(arm, pd, man, T_FINAL, dt_out=TS, method="Radau")
            wall = time.perf_counter() - t0
            c = implicit.counters(held[-1])
            n = round(T_FINAL / TS)
            # Newton iterations a sample's first step took, and an other step, on average
            newton = (c["first_step_iterations"] / n,
                      c["other_step_iterations"] / max(c["steps"] - n, 1))
            out[label] = ((c["steps"] + c["rejected"]) / n, wall, c["transient_models"],
                          tip_error(arm, res.x, ref), newton, c["first_steps_rejected"],
                          c["rejected"])
    finally:
        for name, value in zip(names, saved):
            setattr(implicit, name, value)
    return out


def _median_us(fn, *args, n: int = 200) -> float:
    """The median wall time of ``fn(*args)`` over ``n`` calls, in microseconds."""
    fn(*args)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def drift(arm, pd, man, gaps=(2, 10, 30), k0: int = 500) -> tuple[dict, dict]:
    """The mass drift of the held plant's Jacobian along the library's run from sample ``k0``:
    ({gap in samples: (singular values over the largest, the largest correction of a mode
    it makes)}, {part of a build: median microseconds})."""
    from flexctl.sim import implicit

    res = fast.simulate_fast(arm, pd, man, T_FINAL, dt_out=TS, method="Radau")
    P, dims = loop.pack_arm(arm)
    nq, plant = arm.n_q, Plant(arm)
    lam_min = implicit.SPLIT_SLOWEST / TS
    xa = np.ascontiguousarray(res.x[k0])
    qa = xa[:nq].copy()
    Aq = np.ascontiguousarray(plant.jacobian(xa, np.asarray(res.tau[k0], float))[nq:, :nq])
    mu, Pq = np.linalg.eig(Aq)
    if np.iscomplexobj(mu):  # (the held plant's position modes are real on these arms)
        raise SystemExit(f"sampled_study: the held plant's position modes at 0.5 s are "
                         f"complex at {arm.n_elements} elements; --study drift needs real ones")
    Pq = np.ascontiguousarray(Pq)
    Ps = np.ascontiguousarray(np.linalg.inv(Pq))
    out, moved = {}, {}
    for gap in gaps:
        qb = np.ascontiguousarray(res.x[k0 + gap, :nq])
        Jt = np.zeros((nq, 2 * nq))
        loop._mass_drift_full(P, dims, qb, qa, Jt)
        moved[gap] = (qb, Aq + Jt[:, :nq])
        sv = np.linalg.svd(Jt[:, :nq], compute_uv=False)
        C = Ps @ (Aq + Jt[:, :nq]) @ Pq  # the moved block on the old modes
        d = np.diag(C)
        slow = np.sqrt(np.abs(d)) <= lam_min
        gaps_kj = d[None, :] - d[:, None]  # C_kk - C_jj at [j, k]
        mix = np.abs(C) / np.where(gaps_kj == 0.0, np.inf, np.abs(gaps_kj))
        mix[np.eye(nq, dtype=bool) | (slow[:, None] & slow[None, :])] = 0.0
        out[gap] = (sv / sv[0], float(mix.max()))
    qb, Ab = moved[gaps[0]]  # the parts timed on the shortest drift
    Ab = np.ascontiguousarray(Ab)
    parts = {"mass drift": _median_us(loop._mass_drift_full, P, dims, qb, qa,
                                      np.zeros((nq, 2 * nq))),
             "correction of the modes": _median_us(implicit._corrected_modes, Ab, nq, lam_min,
                                                   Pq, Ps, mu.copy()),
             f"product of order {nq}": _median_us(np.dot, Pq, Ps),
             f"inverse of order {nq}": _median_us(np.linalg.inv, Pq)}
    return out, parts


def step_remainder(arm, t0: float, window: float = 0.05) -> tuple[dict[int, float], dict]:
    """The paper's step from the converged state at ``t0``: ({mode |lam| in rad/s: share of
    its ringing a closed form fitted at t0 leaves}, {split: Radau steps over 20 ms})."""
    from flexctl.sim import implicit

    pd, man, dt = flexctl.PD(), flexctl.Maneuver(profile="step"), 2e-5
    ref = fast.simulate_fast(arm, pd, man, t0 + window, dt_out=dt, method="RK45", **TIGHT)
    plant, k0 = Plant(arm), round(t0 / dt)
    x0 = ref.x[k0]

    def f(x):
        return plant.f(x, np.asarray(pd.output(arm, t0, None, x, man(t0)), dtype=float))

    f0, ny = f(x0), x0.size
    L = np.empty((ny, ny))
    for j in range(ny):  # the closed loop's Jacobian, forward differences
        e = np.zeros(ny)
        e[j] = 1e-7 * max(1.0, abs(x0[j]))
        L[:, j] = (f(x0 + e) - f0) / e[j]
    lam, V = scipy.linalg.eig(L)
    Wl = np.linalg.inv(V)
    fast_modes = np.abs(lam) * implicit.SPLIT_SPAN > implicit.SPLIT_RECAPTURE
    rho = np.where(fast_modes, (Wl @ f0) / lam, 0.0)
    seg = slice(k0, k0 + round(window / dt))
    s = ref.t[seg] - t0
    ys = ref.x[seg] - np.real(V @ (rho[:, None] * np.exp(lam[:, None] * s[None, :]))).T
    win, freq = np.hanning(s.size), np.fft.fftfreq(s.size, dt) * 2 * np.pi
    left = {}
    for k in np.flatnonzero(fast_modes & (lam.imag > 0)):
        band = np.abs(freq - lam[k].imag) < max(0.15 * lam[k].imag, 130.0)
        peak = [np.abs(np.fft.fft((c - c.mean()) * win))[band].max()
                for c in (Wl[k] @ ref.x[seg].T, Wl[k] @ ys.T)]
        left[round(abs(lam[k]))] = peak[1] / peak[0]
    held, real = [], implicit.workspace
    steps = {}
    implicit.workspace = lambda *a: held.append(real(*a)) or held[-1]
    try:
        for on in (False, True):
            implicit.SPLIT_CONTINUOUS = on
            fast.simulate_fast(arm, pd, man, 0.02, dt_out=1e-3, method="Radau", x0=x0)
            c = implicit.counters(held[-1])
            steps[on] = c["steps"] + c["rejected"]
    finally:
        implicit.workspace, implicit.SPLIT_CONTINUOUS = real, True
    return left, steps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", choices=("split", "step", "exponential", "velocity-atol",
                                        "drift", "both"),
                    default="both", help="both: exponential and velocity-atol")
    ap.add_argument("--elements", type=int, nargs="+", default=[4, 8, 16])
    ap.add_argument("--every", type=int, nargs="+", default=[5, 20, 100],
                    help="exponential: refresh L every N samples")
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 100.0, 1000.0],
                    help="velocity-atol: factors on the velocities' atol")
    ap.add_argument("--damping", type=float, nargs="+", default=[1e-4, 0.0])
    ap.add_argument("--phi", choices=tuple(PHI), default="expm",
                    help="exponential: phi functions by the block exponential or by eig(L)")
    ap.add_argument("--cost", action="store_true",
                    help="only time one refresh of L (Jacobian, phi functions) per mesh")
    a = ap.parse_args(argv)
    if a.cost:
        for n in a.elements:
            arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=n))
            plant, x = Plant(arm), np.zeros(2 * arm.n_q)
            plant.jacobian(x, np.zeros(2))  # compiles the kernel
            t0 = time.perf_counter()
            L = plant.jacobian(x, np.zeros(2))
            t1 = time.perf_counter()
            phi_functions(L, TS)
            phi_functions(L, TS / 2)
            t2 = time.perf_counter()
            print(f"refresh of L at {n}+{n} ({x.size} states): Jacobian {(t1 - t0) * 1e3:.1f} ms, "
                  f"phi functions at two step sizes {(t2 - t1) * 1e3:.0f} ms", flush=True)
        return 0
    if a.study == "step":
        for n in a.elements:
            arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=n))
            for t0 in (0.1, 0.3):
                left, steps = step_remainder(arm, t0)
                shares = ", ".join(f"{w}: {v:.1%}" for w, v in sorted(left.items()))
                print(f"step {n:2d}+{n:<2d} from t = {t0} s: ringing left by the closed form "
                      f"(mode rad/s: share) {shares}; Radau over 20 ms: {steps[False]} steps "
                      f"plain, {steps[True]} split", flush=True)
        return 0
    pd, man = flexctl.PD(sample_time=TS), flexctl.Maneuver(profile="quintic", duration=1.0)
    for n in a.elements:
        for damping in a.damping:
            arm = flexctl.FlexibleArm(flexctl.ArmParameters(
                n_elements=n, structural_damping=(damping, damping)))
            ref = reference(arm, pd, man) if a.study != "drift" else None
            if a.study == "split":
                for label, (steps, wall, builds, err, newton, rej1, rej) in split(
                        arm, pd, man, ref).items():
                    print(f"split {n:2d}+{n:<2d} damping {damping:g}: model {label:12s} "
                          f"{steps:5.1f} steps per sample, {builds:4d} builds, "
                          f"{wall * 1e3:7.1f} ms, tip error {err:.2e}; Newton iterations "
                          f"{newton[0]:.2f} a first step, {newton[1]:.2f} an other; "
                          f"rejected {rej} ({rej1} first steps)", flush=True)
            if a.study == "drift":
                ranks, parts = drift(arm, pd, man)
                for gap, (sv, mix) in ranks.items():
                    big = ", ".join(f"{v:.1e}" for v in sv[:6])
                    print(f"drift {n:2d}+{n:<2d} damping {damping:g}: over {gap:2d} samples "
                          f"from 0.5 s, singular values / largest {big}; above 1e-10: "
                          f"{int(np.sum(sv > 1e-10))} of {sv.size}; largest correction of a "
                          f"mode {mix:.1e}", flush=True)
                print(f"drift {n:2d}+{n:<2d} damping {damping:g}: parts of a build, alone: "
                      + ", ".join(f"{k} {v:.0f} us" for k, v in parts.items()), flush=True)
            if a.study in ("exponential", "both"):
                for every in a.every:
                    err, cost = exponential(arm, pd, man, ref, every, a.phi)
                    print(f"exponential ({a.phi}) {n:2d}+{n:<2d} damping {damping:g}: L every "
                          f"{every:3d} samples, tip error {err:.2e}, "
                          f"{cost * 1e3:.1f} ms per refresh", flush=True)
            if a.study in ("velocity-atol", "both") and damping > 0.0:
                for scale in a.scales:
                    err, steps = velocity_atol(arm, pd, man, ref, scale)
                    print(f"velocity-atol {n:2d}+{n:<2d} damping {damping:g}: velocity atol "
                          f"x{scale:g}, tip error {err:.2e}, {steps:.1f} steps per sample",
                          flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
