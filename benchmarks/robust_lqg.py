"""What makes a 2 ms LQG from the hub encoders robust: the regulator's torque weight and the
Kalman filter's process noise, each pair certified over the corners of the default set.

```
python benchmarks/robust_lqg.py     # about a minute on two cores
```

On the Table I arm at the paper's target, every LQG is the ``"lqg"`` route of
:func:`flexctl.design_robust` (designed on the arm with 1e-4 s of structural damping, the
14-bit encoders with 1e-4 rad of noise, Bryson weights of :class:`flexctl.LQRWeights` with the
tip error of :data:`flexctl.design.robust.CERTIFIED_LQG`, 5 cm, and the torque weight and
process noise of each row), certified by :func:`flexctl.certify` over the 80 corners of
:data:`flexctl.DEFAULT_UNCERTAINTY` against a disk margin of 0.3. Then the preset's residual
tip RMS on the demo's maneuver (the 1 s quintic, 2 s, the arm with 1e-4 s of damping) with
and without its computed-torque feedforward. docs/robust_design.md quotes these numbers.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import flexctl
from flexctl.design.robust import CERTIFIED_LQG
from flexctl.paper import paper_maneuver


def main() -> None:
    warnings.simplefilter("ignore")  # the designs' own stability warnings: the table says it
    arm = flexctl.FlexibleArm()
    req = flexctl.Requirements(disk_margin=0.3)
    print("| torque weight (N m) | process noise | verdict | unstable corners | worst disk "
          "margin | least damping |")
    print("|---|---|---|---|---|---|")
    for torque in (0.05, 0.02):
        for qn in (1e-3, 1e-4, 3e-5):
            c = flexctl.certified_lqg(arm, knobs={"torque": torque, "Qn": qn})
            t = flexctl.certify(arm, c, flexctl.DEFAULT_UNCERTAINTY, req, n_per_range=2,
                                refine=False)
            T = t.table
            print(f"| {torque:g} | {qn:g} | {t.verdict} | {int((~T.stable).sum())} of "
                  f"{len(T)} | {T.disk_margin.min():.3f} | {T.min_damping.min():.3g} |",
                  flush=True)
    damped = flexctl.FlexibleArm(flexctl.ArmParameters(structural_damping=(1e-4, 1e-4)))
    preset = flexctl.certified_lqg(arm)
    t0 = time.perf_counter()
    cmp = flexctl.compare(damped, {"with": preset,
                                   "without": dataclasses.replace(preset, feedforward="none")},
                          paper_maneuver("quintic", duration=1.0), 2.0)
    rms = cmp.table["residual_tip_rms_m"]
    print(f"\n{CERTIFIED_LQG}: residual tip RMS {1e3 * rms['with']:.3f} mm with the "
          f"computed-torque feedforward, {1e3 * rms['without']:.3f} mm without "
          f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
