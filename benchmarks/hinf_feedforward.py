"""H-infinity laws with each feedforward, on the demo's maneuver.

```
python benchmarks/hinf_feedforward.py             # the demo's law (about 1 minute)
python benchmarks/hinf_feedforward.py --certify   # and each law's certificate (some 3 minutes)
python benchmarks/hinf_feedforward.py --robust    # design_robust's law instead (some 4 minutes)
python benchmarks/hinf_feedforward.py --robust --corners  # and the 16 corners on 6+6 (+2 min)
python benchmarks/hinf_feedforward.py --robust --set default  # flexctl design robust's set (10 min)
python benchmarks/hinf_feedforward.py --robust --fine     # and both certified on 8+8 too
```

The default compares :func:`flexctl.demo.robust_design` on the Table I arm with
``feedforward="computed"`` (the rigid arm's computed torque along the reference, what
``flexctl demo`` runs) and ``feedforward="rigid"`` (the rigid arm's inertia at the design
pose times the reference accelerations) on the demo's maneuver (the paper's poses, a 1 s
quintic, 2 s run) as :func:`flexctl.demo.run_demo` compares them, and with ``--certify``
certifies them as it does (the 80 corners of :data:`flexctl.DEFAULT_UNCERTAINTY` against a
disk margin of 0.3). The numbers docs/robust_design.md (the demo's output-feedback law) and
docs/modelling.md quote are these; docs/robust_design.md's comparison of design_robust's law
with each feedforward is ``--robust --corners``.

``--robust`` does the same for :func:`flexctl.design_robust`'s law: the H-infinity route's
default candidates on the set of docs/robust_design.md (payload 0-10 g, damping 1e-4 to 1e-3
s, EI x 0.9-1.1, delay 0 or 1 sample, three poses) against a disk margin of 0.3 at 2 ms,
designed once with each feedforward (the other routes are left out: their candidates do
not depend on this feedforward; the LQG route's certified candidate, which wins the whole
design_robust on this set, is compared in docs/robust_design.md). It prints the candidates each
run ranked, the chosen laws on the demo's maneuver and their certificates on the full grid,
and checks that the two certificates are the same table (the feedforward is outside the
loop). ``--set default`` does it on :data:`flexctl.DEFAULT_UNCERTAINTY` instead, what
``flexctl design robust`` certifies over without ``--uncertainty`` (no candidate designed at
the paper's target passes there: the laws redesigned at the folded pose win). ``--corners``
also runs each of the two laws on the nonlinear 6+6 arm at the 16
corners of the set at the design pose (payload 0 / 10 g, damping 1e-4 / 1e-3 s, EI x 0.9 /
1.1, delay 0 / 1 sample; the 1 s quintic, 3 s, ``method="RK45"``, as notebook
09_robust_design does) and prints the largest tip deflection over the last 0.5 s.
``--fine`` certifies each law once more on the 8+8 mesh (``certify(..., mesh=(8, 8))``: the
high modes the 4+4 design model places wrongly) and checks that the two certificates are
the same there too.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

import flexctl
from flexctl.demo import DEMO_REQUIREMENTS, robust_design
from flexctl.paper import PAPER_END, paper_maneuver

COLUMNS = ("phi_overshoot_pct", "beta_overshoot_pct", "phi_settling_time_s",
           "beta_settling_time_s", "settling_time_s", "residual_tip_rms_m",
           "peak_tip_deflection_m", "peak_tau1_Nm",
           "peak_tau2_Nm")
#: The set of docs/robust_design.md (the issue's targets), with damping from 1e-4 s.
ROBUST_SET = flexctl.Uncertainty(payload_mass=(0, 0.01), structural_damping=(1e-4, 1e-3),
                                 flexural_rigidity_scale=(0.9, 1.1), delay_samples=(0, 1),
                                 poses=[(0.768, 0.384), (0, 1.5), (0.3, 0.3)])
FEEDFORWARDS = ("computed", "rigid")


def same_certificate(a: flexctl.Certificate, b: flexctl.Certificate) -> bool:
    """True when two certificates have the same verdict and the same table, value for value."""
    ta, tb = a.to_frame(), b.to_frame()
    if a.verdict != b.verdict or list(ta.columns) != list(tb.columns) or ta.shape != tb.shape:
        return False
    for col in ta.columns:
        x, y = ta[col].to_numpy(), tb[col].to_numpy()
        if x.dtype.kind in "fc":
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif not all(u == v for u, v in zip(x, y)):
            return False
    return True


def robust_laws(arm: flexctl.FlexibleArm, uncertainty: flexctl.Uncertainty = ROBUST_SET
                ) -> dict[str, flexctl.RobustDesign]:
    """design_robust at the paper's target, the H-infinity route, once per feedforward."""
    out = {}
    for ff in FEEDFORWARDS:
        d = flexctl.design_robust(arm, uncertainty, DEMO_REQUIREMENTS, sample_time=2e-3,
                                  pose=PAPER_END, routes=["hinf"], feedforward=ff)
        print(f"design_robust, feedforward={ff!r} ({d.elapsed_s:.0f} s):\n"
              f"{d.to_frame().drop(columns='why').to_string(index=False)}\n{d}\n")
        out[f"H-inf {ff}"] = d
    return out


def corner_runs(law: flexctl.LTIController, pose=PAPER_END) -> list[float]:
    """Largest |tip deflection| in m over the last 0.5 s at each of the 16 corners (6+6)."""
    base = flexctl.ArmParameters(n_elements=(6, 6))
    move = flexctl.Maneuver(end=pose, duration=1.0, profile="quintic")
    out = []
    for m, b, ei, dl in itertools.product((0.0, 0.01), (1e-4, 1e-3), (0.9, 1.1), (0, 1)):
        corner = {"payload_mass": m, "structural_damping": b, "flexural_rigidity_scale": ei}
        plant = flexctl.FlexibleArm(ROBUST_SET.arm_parameters(base, corner))
        here = law.on_arm(plant)
        r = flexctl.simulate(plant, flexctl.Delayed(here, dl) if dl else here, move, 3.0,
                             method="RK45")
        out.append(float(np.max(np.abs(r.tip_deflection[r.t >= 2.5]))))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--certify", action="store_true", help="also certify each law")
    ap.add_argument("--robust", action="store_true",
                    help="design_robust's law (certified on the full grid) instead of the demo's")
    ap.add_argument("--set", choices=("issue", "default"), default="issue",
                    help="with --robust: the set of docs/robust_design.md (default) or "
                    "flexctl.DEFAULT_UNCERTAINTY")
    ap.add_argument("--corners", action="store_true",
                    help="with --robust: the 16 corners of the set on the nonlinear 6+6 arm")
    ap.add_argument("--fine", action="store_true",
                    help="with --robust: certify each law on the 8+8 mesh too")
    args = ap.parse_args(argv)
    arm = flexctl.FlexibleArm()
    if args.robust:
        designs = robust_laws(arm, ROBUST_SET if args.set == "issue"
                              else flexctl.DEFAULT_UNCERTAINTY)
        laws = {name: d.controller for name, d in designs.items()}
    else:
        laws = {f"H-inf {ff}": robust_design(arm, feedforward=ff) for ff in FEEDFORWARDS}
    cmp = flexctl.compare(arm, laws, paper_maneuver("quintic", duration=1.0), 2.0)
    print(cmp.table[list(COLUMNS)].T.to_string())
    certs = {}
    if args.robust:
        certs = {name: d.certificate for name, d in designs.items()}
    elif args.certify:
        certs = {name: flexctl.certify(arm, law, flexctl.DEFAULT_UNCERTAINTY, DEMO_REQUIREMENTS,
                                       n_per_range=2, refine=False)
                 for name, law in laws.items()}
    for name, cert in certs.items():
        print(f"{name}: {cert}")
    if args.robust and args.corners:
        for name, law in laws.items():
            late = np.array(corner_runs(law))
            print(f"{name}: largest tip deflection over the last 0.5 s at the 16 corners (6+6): "
                  f"{1e3 * late.max():.4f} mm (median {1e3 * np.median(late):.4f} mm)")
    pairs = [("", certs)]
    if args.robust and args.fine:
        uncertainty = ROBUST_SET if args.set == "issue" else flexctl.DEFAULT_UNCERTAINTY
        fine = {name: flexctl.certify(arm, law, uncertainty, DEMO_REQUIREMENTS, mesh=(8, 8))
                for name, law in laws.items()}
        for name, cert in fine.items():
            print(f"{name} on 8+8: {cert}")
        pairs.append((" on 8+8", fine))
    for where, group in pairs:
        if len(group) == 2:
            a, b = group.values()
            same = same_certificate(a, b)
            print(f"certificates{where} identical (verdict and every row of the table): {same}")
            if not same:
                return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
