"""The demo's H-infinity law with each feedforward, on the demo's maneuver.

```
python benchmarks/hinf_feedforward.py             # the comparison rows (about 1 minute)
python benchmarks/hinf_feedforward.py --certify   # and each law's certificate (some 3 minutes)
```

:func:`flexctl.demo.robust_design` on the Table I arm with ``feedforward="computed"`` (the
rigid arm's computed torque along the reference, what ``flexctl demo`` runs) and
``feedforward="rigid"`` (the rigid arm's inertia at the design pose times the reference
accelerations), compared on the demo's maneuver (the paper's poses, a 1 s quintic, 2 s run)
as :func:`flexctl.demo.run_demo` compares them, and certified as it certifies them (the 80
corners of :data:`flexctl.DEFAULT_UNCERTAINTY` against a disk margin of 0.3). The numbers
docs/robust_design.md and docs/modelling.md quote are these.
"""

from __future__ import annotations

import argparse

import flexctl
from flexctl.demo import DEMO_REQUIREMENTS, robust_design
from flexctl.paper import paper_maneuver

COLUMNS = ("phi_overshoot_pct", "beta_overshoot_pct", "phi_settling_time_s",
           "beta_settling_time_s", "settling_time_s", "residual_tip_rms_m", "peak_tau1_Nm",
           "peak_tau2_Nm")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--certify", action="store_true", help="also certify each law")
    args = ap.parse_args(argv)
    arm = flexctl.FlexibleArm()
    laws = {f"H-inf {ff}": robust_design(arm, feedforward=ff) for ff in ("computed", "rigid")}
    cmp = flexctl.compare(arm, laws, paper_maneuver("quintic", duration=1.0), 2.0)
    print(cmp.table[list(COLUMNS)].T.to_string())
    if args.certify:
        for name, law in laws.items():
            cert = flexctl.certify(arm, law, flexctl.DEFAULT_UNCERTAINTY, DEMO_REQUIREMENTS,
                                   n_per_range=2, refine=False)
            print(f"{name}: {cert}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
