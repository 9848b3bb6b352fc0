r"""Joint PD tuning against the arm's flexibility.

A PD from a rigid-body specification (:meth:`flexctl.PD.from_rigid_spec`)
treats each joint as a rigid inertia; on the flexible arm its closed loop mixes the joint motion
with the link modes. This module looks at that closed loop on the linear
model at a pose (:func:`flexctl.model.linearization.linearize`):

* :func:`analyze_pd`: closed-loop poles with their frequencies and damping
  ratios, and the stability margins of each joint loop;
* :func:`tune_pd`: the rigid specification (omega_n, zeta), common to both
  joints, that maximises the smallest damping ratio of the closed-loop poles
  below a frequency ``f_max`` (by default 1.5 times the second joints-free
  flexible mode), optionally with a bandwidth floor ``omega_min``. With a
  joint PD the rigid and flexible motions mix, so every closed-loop pole in
  that band counts;
* :func:`root_locus` (drawn by :func:`flexctl.plots.plot_root_locus`): the closed-loop poles as
  one joint's gains (kp and kd together) are scaled.

The loop of joint k is broken at its torque input with the other loop
closed, ``L_k(s) = K_k (sI - A + B_o K_o)^{-1} B_k`` (``K`` the PD as state
feedback), the usual loop at the plant input. Its margins are read from the frequency
response at every crossover (:func:`flexctl.analyze`), not from polynomial roots.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
import scipy.optimize

from ..errors import DesignError, ParameterError, StabilityWarning
from ..model.arm import FlexibleArm
from ..model.parameters import check_positive
from ..sim.controllers import PD
from .margins import LoopMargins

__all__ = [
    "closed_loop",
    "loop_transfer",
    "LoopMargins",
    "stability_margins",
    "PDAnalysis",
    "analyze_pd",
    "PDTuning",
    "tune_pd",
    "RootLocus",
    "root_locus",
]


def _plant(arm: FlexibleArm, pose, sample_time) -> ct.StateSpace:
    from ..model.linearization import linearize

    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    sys = linearize(arm, *pose, outputs=("phi", "beta"))
    return sys if sample_time is None else ct.c2d(sys, sample_time, method="zoh")


def _check_pd(pd) -> PD:
    if not isinstance(pd, PD):
        raise ParameterError(f"pd must be a flexctl PD; got {type(pd).__name__}")
    return pd


def closed_loop(arm: FlexibleArm, pd: PD, *, pose: tuple[float, float] = (0.0, 0.0)
                ) -> ct.StateSpace:
    """Closed loop of the linear model at ``pose`` with the PD (sampled if ``pd.sample_time``).

    Returns
    -------
    control.StateSpace
        ``A - B K`` with inputs ``phi_ref, beta_ref, dphi_ref, dbeta_ref``
        (``B F``) and outputs ``phi``, ``beta``; discrete with ``dt =
        pd.sample_time`` for a digital PD (zero-order hold).
    """
    _check_pd(pd)
    plant = _plant(arm, pose, pd.sample_time)
    K, F = pd.state_feedback(arm)
    A, B, C = np.asarray(plant.A), np.asarray(plant.B), np.asarray(plant.C)
    return ct.ss(A - B @ K, B @ F, C, 0, dt=plant.dt, states=list(plant.state_labels),
                 inputs=["phi_ref", "beta_ref", "dphi_ref", "dbeta_ref"],
                 outputs=list(plant.output_labels), name="pd_closed_loop")


def _loop(plant: ct.StateSpace, arm: FlexibleArm, pd: PD, joint: int) -> ct.StateSpace:
    A, B = np.asarray(plant.A), np.asarray(plant.B)
    K = pd.state_feedback(arm)[0]
    k, o = joint - 1, 2 - joint
    Kk, Dk = K[[k]], 0.0
    if joint == 2 and pd.joint2 == "motor":
        # the motor PD reads gamma = b.q + tau2/k: its loop has the feedthrough kp2/k, and
        # K[1] is the gain after solving for it (divided by 1 + kp2/k)
        Dk = pd.kp[1] * arm.gamma_feedthrough
        Kk = K[[k]] * (1.0 + Dk)
    # L_k = K_k (sI - (A - B_o K_o))^-1 B_k + D_k: joint k's loop with the other closed
    return ct.ss(A - np.outer(B[:, o], K[o]), B[:, [k]], Kk, Dk, dt=plant.dt,
                 name=f"loop_joint{joint}")


def _check_joint(joint) -> int:
    if joint not in (1, 2):
        raise ParameterError(f"joint must be 1 or 2; got {joint!r}")
    return joint


def loop_transfer(arm: FlexibleArm, pd: PD, joint: int = 1, *,
                  pose: tuple[float, float] = (0.0, 0.0)) -> ct.StateSpace:
    """SISO loop transfer of joint ``joint`` (1 or 2), broken at its torque, other loop closed."""
    _check_pd(pd)
    plant = _plant(arm, pose, pd.sample_time)
    return _loop(plant, arm, pd, _check_joint(joint))


def stability_margins(arm: FlexibleArm, pd: PD, *, pose: tuple[float, float] = (0.0, 0.0)
                      ) -> tuple[LoopMargins, LoopMargins]:
    """Margins of both joint loops, read at every crossover of the frequency response.

    Each loop is broken at its joint torque with the other loop closed (see
    :func:`loop_transfer`), ``l_k = 1 / [S_i]_kk - 1`` from :func:`flexctl.analyze`; a
    sampled PD is analysed on the ZOH model. No polynomial roots are taken, so any number
    of elements works.

    Parameters
    ----------
    arm : FlexibleArm
    pd : PD
    pose : (float, float)
        (phi, beta) in rad of the linear model.

    Returns
    -------
    (LoopMargins, LoopMargins)
        Joint 1, joint 2. Gain margins are factors, phase margins degrees, crossover
        frequencies rad/s. ``gain_margin`` and ``phase_margin_deg`` are the worst over every
        crossover (resonances included, all listed in ``crossovers``);
        ``bandwidth_phase_margin_deg`` is read at the lowest gain crossover. When
        ``unstable_poles`` is nonzero (the other loop closed leaves ``l_k`` unstable), the
        classical margins do not apply.

    Examples
    --------
    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> joint1, joint2 = flexctl.stability_margins(arm, flexctl.PD())
    >>> print(f"joint 1: phase margin {joint1.phase_margin_deg:.1f} deg at "
    ...       f"{joint1.gain_crossover:.2f} rad/s, gain margin {joint1.gain_margin}")
    joint 1: phase margin 69.9 deg at 11.04 rad/s, gain margin inf
    >>> round(joint2.phase_margin_deg, 1)
    81.6
    """
    from .analysis import analyze

    _check_pd(pd)
    m = analyze(arm, pd, pose).loop_margins("input")
    return m[0], m[1]


def _margins(loop: ct.StateSpace):
    """:func:`control.stability_margins`, on a dense frequency response if the exact one fails.

    The exact method forms the loop's characteristic polynomials, whose
    coefficients overflow for large models (about 6 + 6 elements and up); the
    frequency-response method evaluates the loop on a log grid instead (5000
    points from 1e-3 rad/s to ten times its fastest pole, or to Nyquist).
    """
    try:
        with np.errstate(all="ignore"):
            return ct.stability_margins(loop)
    except np.linalg.LinAlgError:
        poles = np.abs(np.linalg.eigvals(np.asarray(loop.A)))
        if loop.dt:
            w_hi = np.pi / loop.dt * (1 - 1e-9)
        else:
            w_hi = 10.0 * max(float(np.max(poles)) if poles.size else 1.0, 1.0)
        w = np.logspace(-3.0, np.log10(w_hi), 5000)
        return ct.stability_margins(ct.frd(loop, w))


@dataclass(frozen=True, eq=False)
class PDAnalysis:
    """Closed-loop picture of a PD on the linear model at a pose.

    Attributes
    ----------
    pd : PD
    poles : ndarray, shape (n_x,)
        Closed-loop poles (rad/s; z-plane for a digital PD), sorted by frequency.
    frequency_hz : ndarray, shape (n_x,)
        Natural frequency of each pole in Hz (of ``log(z) / T`` when sampled).
    damping : ndarray, shape (n_x,)
        Damping ratio of each pole.
    f_max : float
        Upper end in Hz of the band used by :attr:`min_damping`.
    min_damping : float
        Smallest damping ratio of the poles below ``f_max`` (negative if unstable).
    stable : bool
        All poles in the open left half plane (inside the unit circle).
    margins : (LoopMargins, LoopMargins)
    loop : LoopAnalysis or None
        The full closed-loop analysis (:func:`flexctl.analyze`); its ``verdict`` and
        ``warnings`` are the stability gate's report.
    """

    pd: PD
    poles: np.ndarray
    frequency_hz: np.ndarray
    damping: np.ndarray
    f_max: float
    min_damping: float
    stable: bool
    margins: tuple[LoopMargins, LoopMargins]
    loop: Any = None


def _damp(A: np.ndarray, dt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poles, natural frequency (rad/s) and damping via :meth:`control.StateSpace.damp`."""
    sys = ct.ss(A, np.zeros((A.shape[0], 1)), np.zeros((1, A.shape[0])), 0, dt=dt)
    wn, zeta, poles = sys.damp()
    order = np.argsort(wn, kind="stable")
    return np.asarray(poles)[order], np.asarray(wn)[order], np.asarray(zeta)[order]


def _default_f_max(arm: FlexibleArm, pose, n_modes: int) -> float:
    f = arm.natural_frequencies(*pose, joints="free")
    return 1.5 * float(f[min(n_modes, f.size) - 1])


def _min_damping(A: np.ndarray, dt, f_max: float) -> float:
    _, wn, zeta = _damp(A, dt)
    band = wn <= 2 * np.pi * f_max
    return float(np.min(zeta[band])) if np.any(band) else 1.0


def analyze_pd(arm: FlexibleArm, pd: PD, *, pose: tuple[float, float] = (0.0, 0.0),
               f_max: float | None = None, n_modes: int = 2) -> PDAnalysis:
    """Closed-loop poles, damping ratios and loop margins of ``pd`` at ``pose``.

    Parameters
    ----------
    arm : FlexibleArm
    pd : PD
    pose : (float, float)
        (phi, beta) in rad.
    f_max : float, optional
        Band in Hz for :attr:`PDAnalysis.min_damping`; default 1.5 times the
        ``n_modes``-th joints-free natural frequency.
    n_modes : int
        Flexible modes inside the default band.

    Returns
    -------
    PDAnalysis
        Poles sorted by frequency with frequency in Hz and damping ratio, the
        smallest damping ratio below ``f_max``, stability and both loops' margins.
    """
    _check_pd(pd)
    f_max = _default_f_max(arm, pose, n_modes) if f_max is None else check_positive("f_max", f_max)
    cl = closed_loop(arm, pd, pose=pose)
    A = np.asarray(cl.A)
    poles, wn, zeta = _damp(A, cl.dt)
    stable = bool(np.all(np.abs(poles) < 1.0)) if pd.sample_time else bool(
        np.all(poles.real < 0.0))
    band = wn <= 2 * np.pi * f_max
    from .analysis import analyze

    loop = analyze(arm, pd, pose)
    m = loop.loop_margins("input")
    return PDAnalysis(pd=pd, poles=poles, frequency_hz=wn / (2 * np.pi), damping=zeta,
                      f_max=f_max, min_damping=float(np.min(zeta[band])) if band.any() else 1.0,
                      stable=stable, margins=(m[0], m[1]), loop=loop)


@dataclass(frozen=True, eq=False)
class PDTuning:
    """Result of :func:`tune_pd`.

    Attributes
    ----------
    pd : PD
        The tuned PD.
    omega_n : float
        Rigid-body natural frequency of the tuned PD in rad/s.
    zeta : float
        Rigid-body damping ratio of the tuned PD.
    min_damping : float
        The criterion reached: smallest closed-loop damping ratio below ``f_max``.
    analysis : PDAnalysis
        Closed-loop analysis of the tuned PD.
    success : bool
        The optimiser's report.
    """

    pd: PD
    omega_n: float
    zeta: float
    min_damping: float
    analysis: PDAnalysis
    success: bool


def tune_pd(
    arm: FlexibleArm,
    *,
    pose: tuple[float, float] = (0.0, 0.0),
    omega_min: float | None = None,
    omega_max: float | None = None,
    zeta_bounds: tuple[float, float] = (0.3, 3.0),
    f_max: float | None = None,
    n_modes: int = 2,
    sample_time: float | None = None,
    grid: int = 9,
    joint2: str = "beta",
) -> PDTuning:
    """Rigid spec (omega_n, zeta) that maximises the smallest closed-loop damping ratio.

    A coarse grid over ``[omega_min, omega_max] x zeta_bounds`` (omega_n
    log-spaced) is refined by bounded Nelder-Mead (:func:`scipy.optimize.minimize`).

    Parameters
    ----------
    arm : FlexibleArm
    pose : (float, float)
        (phi, beta) in rad.
    omega_min : float, optional
        Bandwidth floor in rad/s; default 0.1 times the first joints-locked mode.
    omega_max : float, optional
        Largest omega_n in rad/s; default 2 times the first joints-locked mode.
    zeta_bounds : (float, float)
        Range of the rigid damping ratio.
    f_max : float, optional
        Band in Hz of the criterion (see :func:`analyze_pd`).
    n_modes : int
        Flexible modes inside the default band.
    sample_time : float, optional
        Tune a digital PD (zero-order hold) with this sample time in s.
    grid : int
        Grid points per parameter (>= 2).
    joint2 : {"beta", "motor"}
        What joint 2 of the PD feeds back (see :class:`flexctl.PD`).

    Returns
    -------
    PDTuning
        The tuned PD, its (omega_n, zeta), smallest damping ratio and analysis.

    Raises
    ------
    DesignError
        If no PD in the search box damps every pole below ``f_max``.

    Warns
    -----
    StabilityWarning
        If the tuned PD's linear closed loop at ``pose`` is not stable (a mode above
        ``f_max`` grows); ``analysis.loop.verdict`` says which.

    Notes
    -----
    Joint 2 is not collocated (the PD reads beta, the motor turns gamma), so
    on an undamped arm a few high FEM modes above ``f_max`` can be very
    slightly unstable under any joint PD (e.g. damping ratio -5e-4 at 325 Hz
    with 4 elements per link). ``analysis.stable`` reports it; a little
    structural damping (``ArmParameters.structural_damping``) removes it.

    Examples
    --------
    The most damped PD with a rigid bandwidth of at least 2 Hz:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> tuning = flexctl.tune_pd(arm, omega_min=2 * np.pi * 2.0)
    >>> print(f"omega_n {tuning.omega_n:.2f} rad/s, zeta {tuning.zeta:.1f}, "
    ...       f"least damping ratio {tuning.min_damping:.3f}")
    omega_n 12.57 rad/s, zeta 1.0, least damping ratio 0.517
    >>> pd = tuning.pd      # a flexctl.PD, ready for flexctl.simulate
    """
    w_lock = 2 * np.pi * float(arm.natural_frequencies(*pose, joints="locked")[0])
    lo = 0.1 * w_lock if omega_min is None else check_positive("omega_min", omega_min)
    hi = 2.0 * w_lock if omega_max is None else check_positive("omega_max", omega_max)
    z_lo, z_hi = (check_positive("zeta_bounds[0]", zeta_bounds[0]),
                  check_positive("zeta_bounds[1]", zeta_bounds[1]))
    if hi <= lo or z_hi <= z_lo:
        raise ParameterError(f"empty search box: omega_n in [{lo}, {hi}], zeta in "
                             f"[{z_lo}, {z_hi}]")
    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise ParameterError(f"grid must be an integer >= 2; got {grid!r}")
    f_max = _default_f_max(arm, pose, n_modes) if f_max is None else check_positive("f_max", f_max)
    plant = _plant(arm, pose, sample_time)
    A, B = np.asarray(plant.A), np.asarray(plant.B)

    def cost(p: np.ndarray) -> float:
        pd = PD.from_rigid_spec(arm, float(np.exp(p[0])), float(p[1]), pose=pose,
                                sample_time=sample_time, joint2=joint2)
        return -_min_damping(A - B @ pd.state_feedback(arm)[0], plant.dt, f_max)

    bounds = [(np.log(lo), np.log(hi)), (z_lo, z_hi)]
    cands = [(cost(np.array([a, b])), a, b) for a in np.linspace(*bounds[0], grid)
             for b in np.linspace(*bounds[1], grid)]
    _, a0, b0 = min(cands)
    res = scipy.optimize.minimize(cost, np.array([a0, b0]), method="Nelder-Mead", bounds=bounds,
                                  options={"xatol": 1e-4, "fatol": 1e-6})
    omega_n, zeta = float(np.exp(res.x[0])), float(res.x[1])
    pd = PD.from_rigid_spec(arm, omega_n, zeta, pose=pose, sample_time=sample_time,
                            joint2=joint2)
    analysis = analyze_pd(arm, pd, pose=pose, f_max=f_max)
    if analysis.min_damping <= 0.0:
        raise DesignError(f"no PD with damped poles below {f_max:.3g} Hz found for omega_n in "
                          f"[{lo:.3g}, {hi:.3g}] rad/s, zeta in [{z_lo}, {z_hi}]")
    if not analysis.stable:  # the stability gate: damped below f_max, not above it
        warnings.warn(f"tuned PD: {analysis.loop.verdict}", StabilityWarning, stacklevel=2)
    return PDTuning(pd=pd, omega_n=omega_n, zeta=zeta, min_damping=-float(res.fun),
                    analysis=analysis, success=bool(res.success))


@dataclass(frozen=True, eq=False)
class RootLocus:
    """Closed-loop poles as one joint's PD gains are scaled by ``gains``.

    Attributes
    ----------
    joint : int
    gains : ndarray, shape (n_g,)
        Scale factors on (kp, kd) of the joint; 1 is the PD as given.
    loci : ndarray, shape (n_g, n_x)
        Closed-loop poles (rad/s; z-plane for a digital PD) at each gain.
    nominal : ndarray, shape (n_x,)
        Closed-loop poles at gain 1.
    dt : float or None
        Sample time in s of a digital PD.
    """

    joint: int
    gains: np.ndarray
    loci: np.ndarray
    nominal: np.ndarray
    dt: float | None


def root_locus(arm: FlexibleArm, pd: PD, *, joint: int = 1, gains: np.ndarray | None = None,
               pose: tuple[float, float] = (0.0, 0.0)) -> RootLocus:
    """Root locus of joint ``joint`` over a scale of its gains, by :func:`control.root_locus_map`.

    Parameters
    ----------
    arm : FlexibleArm
    pd : PD
    joint : {1, 2}
        Joint whose (kp, kd) are scaled; the other loop stays closed.
    gains : ndarray, optional
        Scale factors (>= 0); default 100 values log-spaced from 0.01 to 10, and 1.
    pose : (float, float)
        (phi, beta) in rad.

    Returns
    -------
    RootLocus
        Gain scales and the closed-loop poles at each (rad/s, or z-plane when sampled).
    """
    L = loop_transfer(arm, pd, _check_joint(joint), pose=pose)
    g = np.union1d(np.logspace(-2, 1, 100), [1.0]) if gains is None else np.asarray(
        gains, dtype=float).reshape(-1)
    if g.size == 0 or not np.all(np.isfinite(g)) or np.any(g < 0):
        raise ParameterError("gains must be a non-empty array of finite numbers >= 0")
    data = ct.root_locus_map(L, g)
    nominal = ct.root_locus_map(L, [1.0]).loci[0]
    return RootLocus(joint=joint, gains=np.asarray(data.gains), loci=np.asarray(data.loci),
                     nominal=np.asarray(nominal),
                     dt=None if pd.sample_time is None else pd.sample_time)
