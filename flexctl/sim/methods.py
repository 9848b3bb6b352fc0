"""Integration methods of the closed-loop simulation, and the default's choice.

``method="auto"`` (the default of :func:`flexctl.simulate` and
:func:`flexctl.sim.fast.simulate_fast`) takes RK45 unless the model is stiff
and the run is smooth, and Radau IIA (order 5, L-stable) then:

- *stiff*: the highest lumped-FEM frequency (:func:`highest_frequency`) is
  above :data:`STIFF_FREQUENCY`. It grows with the square of the element count
  (the paper's arm: 2.0e3 rad/s at 4 elements per link, 5.0e3 at 6, 9.2e3 at
  8, 1.6e5 at 32), and RK45 needs steps shorter than about 3.3 / omega_max however slow the
  motion, while Radau's step follows the motion. The paper's 4 + 4 arm stays on
  RK45, so its results are unchanged.
- *smooth*: a continuous control law and a maneuver that is not a step. A step
  reference or an initial state off the equilibrium sets every mode of the undamped
  model ringing. The compiled Radau splits what rings off in closed form
  (:func:`rings`), which cuts its right-hand-side calls three- to eightfold, but the
  remainder (what the arm's motion makes of the ringing, some 0.1 to 5 % of it) must
  still be followed, and the cost stays that of RK45 (the paper's step at 16 and 32
  elements per link: 2.2 and 12 s either way, ``python benchmarks/run.py --only
  step``): RK45 is kept. With structural damping that makes the highest mode
  overdamped (``damping * omega_max > 2``), the ringing dies out at once, and Radau is
  taken whatever the excitation.
- *joint damping and friction*: the smoothed Coulomb friction is a damper of slope
  ``coulomb_friction / friction_velocity`` near rest, and with the joint dampers it
  acts on the motor rates through an inertia that shrinks with the mesh (a joint-2 rate
  can be taken up by the last element of link 1). Its rate (:func:`joint_rate`, the
  largest of ``M^-1 D`` at rest, 1/s) also bounds RK45's step, and counts as the
  highest frequency does in the *stiff* test of a smooth run: a 4 + 4 arm with
  friction 0.01 N m runs Radau there. Runs that ring and sampled runs keep the rule
  above: a run that rings on a stiff friction could take far longer on Radau than on
  RK45 (measured on an 8 + 8 arm with friction 0.01 N m from a deflected start). Without
  friction or joint damping (the paper's arm) nothing changes.
- *sampled*: on the compiled path a sampled law's torque steps are no obstacle: the
  compiled Radau splits the transients they excite off in closed form
  (:func:`flexctl.sim.implicit.radau_interval`), and takes Radau on a stiff model
  damped or not. The scipy path (a law without a compiled form, ``backend="scipy"``)
  restarts Radau at every sample, and keeps RK45 there. The times behind that rule (a
  1 ms sampled PD on 4 to 32 elements per link, damped and undamped, both methods)
  are in the table of docs/performance.md (``python benchmarks/run.py --only
  sampled``).

Both compiled methods follow their scipy counterparts (:class:`scipy.integrate.RK45`,
:class:`scipy.integrate.Radau`) step for step (Radau under a sampled law, or under a
continuous one whose run rings, integrates what is left once the transients are split
off, with steps of its own), so the scipy path with the same method gives the same
solution to the solver tolerance.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..model.arm import FlexibleArm

__all__ = ["METHODS", "COMPILED_METHODS", "STIFF_FREQUENCY", "highest_frequency",
           "joint_rate", "resolve_method", "rings"]

#: Methods :func:`flexctl.simulate` accepts: "auto" and the solve_ivp methods.
METHODS = ("auto", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
#: Methods the compiled path runs.
COMPILED_METHODS = ("RK45", "Radau")
#: Highest frequency in rad/s above which ``method="auto"`` may take Radau.
STIFF_FREQUENCY = 3.0e3


def highest_frequency(arm: FlexibleArm) -> float:
    """Highest frequency in rad/s of the links clamped, with their masses (lumped or consistent).

    The largest of the two links' sqrt(max eig(M_k^-1 K_k)): the top of the
    arm's spectrum to within the hub and joint coupling, which touches the
    lowest modes only. Cost O(n^3) in numpy, a fraction of a millisecond at 32
    elements.
    """
    top = 0.0
    for K, L, n in zip(arm.link_stiffness, arm.link_mass, (arm.n, arm.m)):
        top = max(top, float(scipy.linalg.eigh(K[:n, :n], L.quadratic[:n, :n], eigvals_only=True,
                                               subset_by_index=(n - 1, n - 1))[0]))
    return float(np.sqrt(top))


def joint_rate(arm: FlexibleArm) -> float:
    """Largest rate in 1/s of the joints' dampers at rest: the largest eigenvalue of
    ``M(0)^-1 D``, ``D`` the joint damping plus the friction's slope at rest
    (:meth:`~flexctl.model.arm.FlexibleArm.friction_damping`) on the motor rates; 0.0
    without either.

    An explicit method's step is bounded by about 3.3 / rate near rest, as by
    3.3 / omega_max (:func:`highest_frequency`). The dampers act on two motor rates,
    so ``D`` has rank two at most: the pencil is solved on the motor rates alone,
    ``B^T M^-1 B`` (2 x 2) against the dampers' slopes. Cost: one solve with ``M``.
    """
    B = np.asarray(arm.input_matrix, dtype=float)
    slope = (np.asarray(arm.params.joint_damping, dtype=float)
             + np.asarray(arm.friction, dtype=float) / arm.friction_velocity)
    if not np.any(slope > 0.0):
        return 0.0
    Minv_B = np.linalg.solve(arm.mass_matrix(np.zeros(arm.n_q)), B)
    # D = B diag(slope) B^T: the nonzero eigenvalues of M^-1 D are those of
    # diag(sqrt(slope)) B^T M^-1 B diag(sqrt(slope)) (symmetric, 2 x 2)
    r = np.sqrt(slope)
    G = r[:, None] * (B.T @ Minv_B) * r[None, :]
    return float(np.linalg.eigvalsh(0.5 * (G + G.T))[-1])


def rings(arm: FlexibleArm, maneuver, x0_default: bool = True) -> bool:
    """Whether a run under a continuous law sets the elastic modes ringing for good.

    A step reference or a start off the equilibrium (``x0_default`` false) excites every
    mode, and on links without structural damping the ringing never dies out. The
    compiled Radau then splits what rings off in closed form
    (:func:`flexctl.sim.implicit.radau_interval`). In a smooth run there is nothing to
    split; with structural damping the fast modes' ringing dies out within a few of their
    periods, and the split's intervals cost more steps than they save (the paper's step
    on 8 + 8 elements, damping 1e-4 s: 2068 steps split, 1161 not).
    """
    if getattr(maneuver, "profile", None) != "step" and x0_default:
        return False
    return min(arm.params.structural_damping) == 0.0


def _smooth(controller, maneuver, x0) -> bool:
    if getattr(controller, "sample_time", None) is not None:
        return False
    if getattr(maneuver, "profile", None) == "step":
        return False
    return x0 is None


def resolve_method(method: str, arm: FlexibleArm, controller, maneuver, x0=None,
                   modes=None, *, compiled: bool = True) -> str:
    """The solve_ivp method name ``method`` stands for (``"auto"`` resolved as the module says).

    With ``modes`` (a modally reduced model, whose highest frequency is that of
    its last kept mode) ``"auto"`` is RK45. ``compiled``: whether the run takes the
    compiled path (whose Radau splits a sampled law's transients off).

    Raises
    ------
    ParameterError
        If ``method`` is not one of :data:`METHODS`.
    """
    if method not in METHODS:
        raise ParameterError(f"method must be one of {METHODS}; got {method!r}")
    if method != "auto":
        return method
    if modes is not None:
        return "RK45"
    w = highest_frequency(arm)
    smooth = _smooth(controller, maneuver, x0)
    if smooth and max(w, joint_rate(arm)) > STIFF_FREQUENCY:
        return "Radau"
    if w <= STIFF_FREQUENCY:
        return "RK45"
    damping = max(arm.params.structural_damping)
    if damping * w > 2.0:  # (a smooth run on a stiff model has taken Radau above)
        return "Radau"
    if compiled and getattr(controller, "sample_time", None) is not None:
        return "Radau"
    return "RK45"
