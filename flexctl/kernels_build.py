"""The workload that compiles the shipped kernels: short runs of the common paths.

``pip install .`` (``setup.py``'s ``build_py``) and ``flexctl kernels --build`` call
:func:`build`, which runs :func:`workloads` through :func:`flexctl.kernels.build` in a
fresh interpreter and keeps what it compiles. The workload reaches every stage (the
demo's designs, the simulation, the estimators), so it lives here at the top, beside the
front ends, and :mod:`flexctl.kernels`, which every stage imports, imports none of them.
"""

from __future__ import annotations

import os

from . import kernels

#: the ``"module:function"`` that :func:`build` runs
WORKLOAD = "flexctl.kernels_build:workloads"


def workloads() -> None:
    """Short runs that compile the kernels of the common paths: the demo's four designs
    (continuous and sampled laws, feedforward, an observer) on the full model with RK45
    and Radau, the modal model, torque limits, and the compiled EKF and UKF. Signatures
    do not depend on the mesh or the gains, so a 2+2 arm and short runs serve."""
    import numpy as np

    from .demo import reference_designs
    from .design.estimation import estimate, nonlinear_filter
    from .design.sensors import Sensors
    from .model.arm import FlexibleArm
    from .model.parameters import ArmParameters
    from .sim.maneuver import Maneuver
    from .sim.simulation import simulate

    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    man = Maneuver(end=(0.2, 0.1), duration=0.02)
    designs = reference_designs(arm)
    for ctrl in designs.values():
        simulate(arm, ctrl, man, 0.02)
    for method in ("RK45", "Radau"):
        simulate(arm, designs["PD"], man, 0.02, method=method, torque_limit=1.0)
    simulate(arm, designs["LQR"], man, 0.02, method="Radau")
    simulate(arm, designs["LQR"], man, 0.02, modes=1)
    ts = 5e-4
    run = simulate(arm, designs["PD"].__class__.from_rigid_spec(arm, 8.0, 0.5, sample_time=ts),
                   man, 0.005, ts)
    P0 = np.diag([1e-5] * arm.n_q + [1e-2] * arm.n_q)
    for kind in ("ekf", "ukf"):
        estimate(run, nonlinear_filter(arm, Sensors(noise_std=1e-4, seed=3), ts, Qn=1e-3,
                                       x_hat0=arm.pose_state(0.03, -0.02), P0=P0, kind=kind),
                 Sensors(noise_std=1e-4, seed=3))


def build(directory: str | os.PathLike, *, quiet: bool = False) -> list[str]:
    """Compile the common kernels (:func:`workloads`) into ``directory``.

    :func:`flexctl.kernels.build` with this module's workload; see it for the details.

    Returns
    -------
    list of str
        The kernels built, as ``module.function``.

    Raises
    ------
    FlexctlError
        If the build fails; the message ends with the interpreter's last error line.
    """
    return kernels.build(directory, quiet=quiet, workload=WORKLOAD)
