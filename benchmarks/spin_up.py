"""The spin-up benchmark with and without geometric stiffening, and what stiffening costs.

```
python benchmarks/spin_up.py            # the benchmark table and the cost table
python benchmarks/spin_up.py --no-cost  # the benchmark only
```

The beam of Kane, Ryan and Banerjee (1987) (L = 10 m, EI = 14000 N m^2, rho A = 1.10667
kg/m, 10 elements) clamped to a hub whose angle follows their spin-up profile
(:func:`flexctl.spin_up`, T = 15 s), prescribed (:func:`flexctl.simulate_prescribed`),
with a negligible link 2. Reference: the geometrically exact models quoted in the
project's issue 24 (Exudyn ANCF and a Hermite beam with centrifugal stiffening).
The cost table times the paper's step maneuver under the joint PD on the compiled
RK45 path with and without stiffening.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from flexctl import (
    PD,
    ArmParameters,
    FlexibleArm,
    Maneuver,
    Prescribed,
    simulate,
    simulate_prescribed,
    spin_up,
)

REFERENCE = {5.0: -0.431, 7.0: -0.527, 10.0: -0.337, 15.0: -3e-4, 20.0: -2e-3}


def beam(stiffening: bool, n: int = 10) -> FlexibleArm:
    return FlexibleArm(ArmParameters(
        length=(10.0, 0.1), flexural_rigidity=(7e10 * 2e-7, 1e-4),
        mass_per_length=(2766.67 * 4e-4, 1e-4), area=(4e-4, 1e-6), n_elements=(n, 1),
        joint2_mass=0.0, payload_mass=0.0, geometric_stiffening=stiffening))


def residual_frequency(run, after: float) -> float:
    """Mean rate of the vibration after ``after`` s from rising zero crossings, rad/s."""
    u, t = run.joint2_deflection[run.t > after], run.t[run.t > after]
    k = np.nonzero((u[:-1] < 0) & (u[1:] >= 0))[0]
    if k.size < 2:
        return float("nan")
    tz = t[k] - u[k] * (t[k + 1] - t[k]) / (u[k + 1] - u[k])
    return 2 * np.pi / float(np.mean(np.diff(tz)))


def benchmark() -> None:
    print("| Omega [rad/s] | stiffening | peak [m] at [s] | t = 5 | 7 | 10 | 15 | 20 s | "
          "residual w [rad/s] | w_lin(Omega) [rad/s] | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("| 6 | reference | -0.529 at 6.72 | " + " | ".join(f"{v:.4g}" for v in
                                                         REFERENCE.values()) + " | | | |")
    for omega, t_final in ((6.0, 20.0), (3.0, 21.0)):
        for stiff in (True, False):
            arm = beam(stiff)
            t0 = time.perf_counter()
            run = simulate_prescribed(arm, Prescribed(phi=spin_up(omega, 15.0)), t_final, 0.01,
                                      method="Radau", rtol=1e-5, atol=1e-6)
            wall = time.perf_counter() - t0
            u = run.joint2_deflection
            k = int(np.argmax(np.abs(u[run.t <= 15.0])))  # the spin-up peak
            vals = [u[np.argmin(np.abs(run.t - t))] for t in REFERENCE if t <= t_final]
            w_lin = 2 * np.pi * arm.natural_frequencies(joints="locked", spin=omega)[0]
            print(f"| {omega:g} | {'on' if stiff else 'off'} | {u[k]:.4g} at {run.t[k]:.2f} | "
                  + " | ".join(f"{v:.4g}" for v in vals) + f" | "
                  f"{residual_frequency(run, 15.5):.4g} | {w_lin:.4g} | {wall:.1f} |")
            sys.stdout.flush()


def cost() -> None:
    print()
    print("| elements | stiffening | wall [s] | RHS calls | peak tip deflection [m] |")
    print("|---|---|---|---|---|")
    man = Maneuver(end=(0.768, 0.384), duration=1.5)
    for n in (4, 32):
        for stiff in (False, True):
            arm = FlexibleArm(ArmParameters(n_elements=(n, n), geometric_stiffening=stiff))
            simulate(arm, PD(), man, 0.05, method="RK45")  # compile or load the kernels
            t0 = time.perf_counter()
            res = simulate(arm, PD(), man, 1.5, method="RK45")
            wall = time.perf_counter() - t0
            tip = arm.tip_deflection(res.x[:, : arm.n_q])
            print(f"| {n} | {'on' if stiff else 'off'} | {wall:.3g} | {res.nfev} | "
                  f"{np.abs(tip).max():.4g} |")
            sys.stdout.flush()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--no-cost", action="store_true", help="skip the cost table")
    args = p.parse_args(argv)
    benchmark()
    if not args.no_cost:
        cost()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
