"""The paper's two-link flexible arm in Exudyn: the benchmarks' outside yardstick.

Exudyn (``pip install exudyn``, a benchmark-only dependency: the ``bench`` extra)
builds the same planar arm from its own parts, with its own discretisation and
integrator:

- each link a chain of 2D ANCF cable elements (``ObjectANCFCable2D``: consistent
  mass, Euler-Bernoulli bending with Table I's EI and rho, and an axial stiffness
  E A that flexctl's model takes as rigid);
- the hub a rigid body with flexctl's hub inertia J1, pinned to the ground, link 1
  clamped to it; the joint-2 rotor a rigid body with the joint mass and J2, pinned
  to link 1's tip, link 2 clamped to it; the payload a point mass at link 2's tip;
- motor 1 acts between ground and hub, motor 2 between link 1's tip and the rotor;
  both run flexctl's joint PD, ``tau = kp (theta_ref - theta) + kd (dtheta_ref -
  dtheta)`` on the hub angle phi and the absolute angle beta of link 2's root, as
  coordinate spring-dampers (so that Exudyn's Newton matrix holds them) whose
  offsets follow the reference once per step, plus motor 2's reaction on link 1's
  tip as a load;
- generalised-alpha (Exudyn's implicit second-order solver) with 1 ms steps.

Run it alone to see the tip against flexctl's::

    python benchmarks/exudyn_arm.py --elements 8

``benchmarks/run.py --only exudyn`` times it against flexctl in the same process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import flexctl  # noqa: E402

VERBOSE = 0
TABLE_I_AREA_MOMENT = 0.3e-12  # m^4: with EI it gives Table I's E, and E A the axial stiffness


def available() -> str:
    """``""`` if Exudyn imports, else the plain reason it does not."""
    try:
        import exudyn  # noqa: F401
    except ImportError as exc:
        return f"Exudyn is not installed ({exc}); pip install exudyn (or flexctl[bench])"
    return ""


def _quintic(t: float, t0: float, T: float, a: float, b: float) -> tuple[float, float]:
    """Angle and rate of flexctl's quintic rest-to-rest profile from a to b."""
    s = min(max((t - t0) / T, 0.0), 1.0)
    sig = 10 * s**3 - 15 * s**4 + 6 * s**5
    dsig = (30 * s**2 - 60 * s**3 + 30 * s**4) / T if 0.0 < s < 1.0 else 0.0
    return a + (b - a) * sig, (b - a) * dsig


def simulate_exudyn(arm: flexctl.FlexibleArm, pd: flexctl.PD, maneuver: flexctl.Maneuver,
                    t_final: float, step: float = 1e-3, spectral_radius: float = 0.9,
                    with_angles: bool = False):
    """Simulate the arm in Exudyn; returns (t, tip (N, 2) in m, wall time in s).

    With ``with_angles`` also the hub and rotor angles (phi, beta) (N, 2) in rad and the
    position of link 1's tip (joint 2) (N, 2) in m, before the wall time:
    ``(t, tip, angles, joint2, wall)``.

    The wall time covers the solve only, not building the system. Only the quintic
    profile is written out here (the benchmark's maneuver).
    """
    import exudyn as exu
    import exudyn.itemInterface as ei

    if maneuver.profile != "quintic":
        raise ValueError("the Exudyn model runs the quintic profile only")
    p = arm.params
    n, m = p.n_elements
    (l1, l2), (rho1, rho2) = p.length, p.mass_per_length
    EI1, EI2 = p.flexural_rigidity
    EA1, EA2 = (ei_ / TABLE_I_AREA_MOMENT * a for ei_, a in zip(p.flexural_rigidity, p.area))
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    ground = mbs.AddObject(ei.ObjectGround())
    mGround = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=ground, localPosition=[0, 0, 0]))

    def rigid(x, mass, inertia):
        node = mbs.AddNode(ei.NodeRigidBody2D(referenceCoordinates=[x, 0, 0]))
        body = mbs.AddObject(ei.ObjectRigidBody2D(physicsMass=mass, physicsInertia=inertia,
                                                  nodeNumber=node))
        return node, body

    def cable(x0, length, n_el, rho, EI, EA):
        h = length / n_el
        nodes = [mbs.AddNode(ei.NodePoint2DSlope1(referenceCoordinates=[x0 + i * h, 0, 1, 0]))
                 for i in range(n_el + 1)]
        elems = [mbs.AddObject(ei.ObjectANCFCable2D(
            physicsLength=h, physicsMassPerLength=rho, physicsBendingStiffness=EI,
            physicsAxialStiffness=EA, nodeNumbers=[nodes[i], nodes[i + 1]]))
            for i in range(n_el)]
        return nodes, elems, h

    def clamp(body, elem):  # link root rigidly on a rigid body (planar: x, y, rotation z)
        a = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=body, localPosition=[0, 0, 0]))
        b = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=elem, localPosition=[0, 0, 0]))
        mbs.AddObject(ei.ObjectJointGeneric(markerNumbers=[a, b],
                                            constrainedAxes=[1, 1, 0, 0, 0, 1]))

    nHub, bHub = rigid(0.0, 1e-3, arm.J1)  # the joint-1 mass sits on the axis
    mHub = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=bHub, localPosition=[0, 0, 0]))
    mbs.AddObject(ei.ObjectJointRevolute2D(markerNumbers=[mGround, mHub]))
    nodes1, elems1, h1 = cable(0.0, l1, n, rho1, EI1, EA1)
    clamp(bHub, elems1[0])
    nRot, bRot = rigid(l1, p.joint2_mass, arm.J2)
    mRot = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=bRot, localPosition=[0, 0, 0]))
    mTip1 = mbs.AddMarker(ei.MarkerBodyRigid(bodyNumber=elems1[-1], localPosition=[h1, 0, 0]))
    mbs.AddObject(ei.ObjectJointRevolute2D(markerNumbers=[mTip1, mRot]))
    nodes2, elems2, _ = cable(l1, l2, m, rho2, EI2, EA2)
    clamp(bRot, elems2[0])
    mbs.AddObject(ei.ObjectMassPoint2D(physicsMass=p.payload_mass, nodeNumber=nodes2[-1]))

    kp, kd = pd.kp, pd.kd
    (phi0, beta0), (phi1, beta1) = maneuver.start, maneuver.end
    t0, T = maneuver.t_start, maneuver.duration
    # the PD as coordinate spring-dampers from the ground to the hub and rotor angles, so that
    # it is in the Newton matrix: f = k (theta - offset) + d (dtheta - velocityOffset)
    mg = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(ei.NodePointGround()),
                                               coordinate=0))
    pds = []
    for k, node in enumerate((nHub, nRot)):
        mk = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=node, coordinate=2))
        pds.append(mbs.AddObject(ei.ObjectConnectorCoordinateSpringDamperExt(
            markerNumbers=[mg, mk], stiffness=kp[k], damping=kd[k])))

    def reference(mbs_, t):  # once per step, at the time Exudyn passes (the closest match)
        for obj, (a, b) in zip(pds, ((phi0, phi1), (beta0, beta1))):
            r, dr = _quintic(t, t0, T, a, b)
            mbs_.SetObjectParameter(obj, "offset", r)
            mbs_.SetObjectParameter(obj, "velocityOffset", dr)
        return True

    mbs.SetPreStepUserFunction(reference)

    def reaction(mbs_, t, load):  # motor 2's stator torque on link 1's tip, -tau2
        c = mbs_.GetNodeOutput(nRot, exu.OutputVariableType.Coordinates)[2]
        dc = mbs_.GetNodeOutput(nRot, exu.OutputVariableType.Coordinates_t)[2]
        r, dr = _quintic(t, t0, T, beta0, beta1)
        return [0, 0, -(kp[1] * (r - c) + kd[1] * (dr - dc))]

    mbs.AddLoad(ei.LoadTorqueVector(markerNumber=mTip1, loadVectorUserFunction=reaction))
    sensor = mbs.AddSensor(ei.SensorNode(nodeNumber=nodes2[-1], storeInternal=True,
                                         outputVariableType=exu.OutputVariableType.Position))
    joint2_sensor = mbs.AddSensor(ei.SensorNode(
        nodeNumber=nodes1[-1], storeInternal=True,
        outputVariableType=exu.OutputVariableType.Position))
    angle_sensors = [mbs.AddSensor(ei.SensorNode(
        nodeNumber=node, storeInternal=True,
        outputVariableType=exu.OutputVariableType.Coordinates)) for node in (nHub, nRot)]
    mbs.Assemble()

    ss = exu.SimulationSettings()
    ss.timeIntegration.endTime = t_final
    ss.timeIntegration.numberOfSteps = int(round(t_final / step))
    ss.timeIntegration.generalizedAlpha.spectralRadius = spectral_radius
    ss.timeIntegration.adaptiveStep = False  # fixed 1 ms steps
    # residuals are forces in N; the axial stiffness E A (1.7e7 N) leaves round-off of 1e-8 N
    # at 4 elements and 1e-6 of the first residual at 32, which Exudyn's default goals (1e-8
    # relative, 1e-10 N absolute) do not allow for; 1e-5 N is 1e-5 of the motor torques' scale
    ss.timeIntegration.newton.relativeTolerance = 1e-4
    ss.timeIntegration.newton.absoluteTolerance = 1e-5
    ss.timeIntegration.verboseMode = VERBOSE
    ss.solutionSettings.writeSolutionToFile = False
    ss.solutionSettings.sensorsWritePeriod = step
    ss.displayComputationTime = False
    ss.displayStatistics = False
    start = time.perf_counter()
    ok = mbs.SolveDynamic(ss, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    wall = time.perf_counter() - start
    if not ok:
        raise RuntimeError("Exudyn's generalised-alpha solve did not converge")
    data = mbs.GetSensorStoredData(sensor)
    if with_angles:
        angles = np.column_stack([mbs.GetSensorStoredData(a)[:, 3] for a in angle_sensors])
        joint2 = mbs.GetSensorStoredData(joint2_sensor)[:, 1:3]
        return data[:, 0], data[:, 1:3], angles, joint2, wall
    return data[:, 0], data[:, 1:3], wall


def tip_difference(arm, res, t, tip) -> float:
    """Largest tip-position difference over flexctl's peak tip deflection."""
    ours = np.column_stack([np.interp(t, res.t, res.tip[:, k]) for k in range(2)])
    return float(np.linalg.norm(tip - ours, axis=1).max() / np.abs(res.tip_deflection).max())


def deflection_difference(arm, res, t, tip, angles, joint2) -> tuple[float, float]:
    """Tip deflections of both models compared, over flexctl's peak tip deflection.

    Exudyn's tip deflection is formed as flexctl's (:meth:`FlexibleArm.tip_deflection`,
    ``U2_m + cos(beta - phi) U1_n``) from the deflections across each link: link 1's tip
    (joint 2) along link 1's normal, the tip's offset from joint 2 along link 2's normal.
    Unlike the tip position, that leaves out the links' axial shortening, which flexctl's
    model neglects (link 1's alone moves the tip by up to 1.4 % of the peak deflection
    along link 2's normal here). Returns the largest difference over the run and the
    difference of the two peaks.
    """
    phi, beta = angles[:, 0], angles[:, 1]
    u1 = -np.sin(phi) * joint2[:, 0] + np.cos(phi) * joint2[:, 1]
    rel = tip - joint2
    u2 = -np.sin(beta) * rel[:, 0] + np.cos(beta) * rel[:, 1]
    theirs = u2 + np.cos(beta - phi) * u1
    ours = np.interp(t, res.t, res.tip_deflection)
    peak = np.abs(res.tip_deflection).max()
    return (float(np.abs(theirs - ours).max() / peak),
            float(abs(np.abs(theirs).max() - peak) / peak))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=8)
    ap.add_argument("--t-final", type=float, default=1.5)
    ap.add_argument("--mass", choices=("lumped", "consistent"), default="lumped",
                    help="flexctl's mass model (Exudyn's cables have consistent mass)")
    args = ap.parse_args(argv)
    why = available()
    if why:
        print(why)
        return 1
    arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=args.elements, mass=args.mass))
    pd, man = flexctl.PD(), flexctl.Maneuver(profile="quintic", duration=1.0)
    t, tip, wall = simulate_exudyn(arm, pd, man, args.t_final)
    t0 = time.perf_counter()
    res = flexctl.simulate(arm, pd, man, args.t_final)
    ours = time.perf_counter() - t0
    print(f"{args.elements} elements per link, {args.mass} mass: Exudyn {wall:.3f} s, flexctl "
          f"({res.info['method']}) {ours:.3f} s; tip difference / flexctl's peak tip "
          f"deflection {tip_difference(arm, res, t, tip):.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

