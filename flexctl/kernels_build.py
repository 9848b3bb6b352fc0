"""The workload that compiles the shipped kernels: short runs of the common paths.

``pip install .`` (``setup.py``'s ``build_py``) and ``flexctl kernels --build`` call
:func:`build`, which runs :func:`workloads` through :func:`flexctl.kernels.build` in a
fresh interpreter and keeps what it compiles. The workload reaches every stage (the
demo's designs, the simulation, the estimators), so it lives here at the top, beside the
front ends, and :mod:`flexctl.kernels`, which every stage imports, imports none of them.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path

from . import kernels

#: the ``"module:function"`` that :func:`build` runs
WORKLOAD = "flexctl.kernels_build:workloads"


def workloads() -> None:
    """Short runs that compile the kernels of the common paths: the demo's designs
    (continuous and sampled laws, feedforward, an observer) on the full model with RK45
    and Radau, the modal model, torque limits, and the compiled EKF and UKF. Signatures
    do not depend on the mesh or the gains, so a 2+2 arm and short runs serve."""
    import numpy as np

    from .demo import reference_designs
    from .design.estimation import estimate, nonlinear_filter
    from .design.sensors import Sensors
    from .design.synthesis import collocated_pd
    from .model.arm import FlexibleArm
    from .model.parameters import ArmParameters
    from .sim.maneuver import Maneuver
    from .sim.simulation import simulate

    arm = FlexibleArm(ArmParameters(n_elements=(2, 2)))
    man = Maneuver(end=(0.2, 0.1), duration=0.02)
    designs = reference_designs(arm)
    # an LTI law on named signals (the demo's H-infinity law is one; this one needs no slycot)
    designs["LTI"] = collocated_pd(arm, (0.2, 0.1), sample_time=2e-3)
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


def cache_key() -> str:
    """What a build's machine code depends on: the kernel sources (:func:`flexctl.kernels.
    source_stamp`), the Python and numba versions and the host CPU that numba compiles for."""
    import numba
    from llvmlite import binding

    digest = hashlib.sha256(kernels.source_stamp())
    for part in (sys.version, numba.__version__, platform.machine(),
                 binding.get_host_cpu_name(), binding.get_host_cpu_features().flatten()):
        digest.update(str(part).encode())
    return digest.hexdigest()[:32]


def cache_directory() -> Path | None:
    """Where builds are kept for the next install: ``FLEXCTL_KERNEL_CACHE`` (empty: none), else
    ``$XDG_CACHE_HOME/flexctl/kernels`` (``~/.cache/flexctl/kernels``)."""
    value = os.environ.get("FLEXCTL_KERNEL_CACHE")
    if value is not None:
        return Path(value) if value else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "flexctl" / "kernels"


def build_cached(directory: str | os.PathLike, *, quiet: bool = False,
                 workload: str = WORKLOAD) -> tuple[list[str], str]:
    """:func:`build`, or a copy of the same build kept by an earlier install.

    ``pip install .``, ``pip install '.[test]'`` and ``pip install '.[docs]'`` each build the
    package afresh; the kernels of the same sources, Python, numba and CPU are the same
    machine code, so the first build is kept under :func:`cache_directory` (by
    :func:`cache_key`) and later builds copy it instead of compiling for a minute. A cache
    that cannot be read or written is skipped.

    Parameters
    ----------
    directory : path-like
        Where the kernels go (a previous build there is replaced).
    quiet : bool
        Hide the compiler's output.
    workload : str
        ``"module:function"`` that compiles them (:data:`WORKLOAD`); part of the key.

    Returns
    -------
    (list of str, str)
        The kernels, and ``"compiled"`` or ``"cached"``.
    """
    target = Path(directory)
    root = cache_directory()
    key = hashlib.sha256(f"{cache_key()} {workload}".encode()).hexdigest()[:32]
    entry = None if root is None else root / key
    if entry is not None and entry.is_dir() and any(entry.rglob("*.nbi")):
        try:
            work = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
            shutil.rmtree(work)
            shutil.copytree(entry, work)
            if target.exists():
                shutil.rmtree(target)
            work.rename(target)
            return kernels.kernel_names(target), "cached"
        except OSError:
            pass  # an unreadable cache: compile
    names = kernels.build(target, quiet=quiet, workload=workload)
    if entry is not None:
        try:  # kept aside and renamed in whole, so a concurrent install never reads half
            entry.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=".kernels-", dir=entry.parent))
            shutil.rmtree(tmp)
            shutil.copytree(target, tmp)
            try:
                tmp.rename(entry)
            except OSError:
                shutil.rmtree(tmp, ignore_errors=True)  # another install kept it first
        except OSError:
            pass
    return names, "compiled"
