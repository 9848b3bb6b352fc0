r"""Robustness of a closed loop: stability, modes, sensitivity peaks, disk and classical margins.

:func:`analyze` linearises the arm at a pose, writes the controller as a linear system from
the signals it measures to the torques, and closes the loop with a disturbance entering at
the plant input (torques) and one at the measured outputs:

.. math::

    S_i = (I + L_i)^{-1},\; L_i = -K P \qquad S_o = (I + L_o)^{-1},\; L_o = -P K,
    \qquad T = I - S,

``P`` the plant from torque to the measured signals and ``K`` the control law (``u = K y``).
A sampled controller is analysed in discrete time on the zero-order-hold plant, exactly as
:func:`flexctl.simulate` runs it (an LQG reads ``gamma`` while the previous torque is still
applied); ``delay=1`` adds a one-sample computation delay (:class:`flexctl.Delayed`).

What :class:`LoopAnalysis` reports:

* ``stable``, ``poles`` and ``modes``: the closed-loop modes, each matched to the open-loop
  flexible mode it mostly is, with that mode's mass-normalised size in each measured
  signal (``in_<signal>``) and from each torque (``from_tau1``, ``from_tau2``);
* :meth:`~LoopAnalysis.sensitivity_peak`, :meth:`~LoopAnalysis.complementary_peak`: the
  largest singular value of ``S`` or ``T`` over frequency, its H-infinity norm by the
  Hamiltonian method (:func:`flexctl.design.hinf.linf_norm`), which no resonance escapes (an
  undamped mode that shows in ``S`` makes it infinite);
* :meth:`~LoopAnalysis.disk_margin`: the balanced multi-loop disk margin
  :math:`\alpha = 1 / \max_\omega \mu(S - I/2)`, the :func:`control.disk_margins`
  definition (SISO loops go through that function; for several loops the structured
  singular value's D-scaled upper bound, exact for two loops); its peak is searched in the
  bands where ``sigma_max(S - I/2)`` exceeds the best value found, bracketed exactly;
* :meth:`~LoopAnalysis.loop_margins`, :meth:`~LoopAnalysis.margins`: loop-at-a-time gain and
  phase margins, one loop broken with the others closed
  (:math:`1 + l_j = 1 / [S]_{jj}`), at every crossover: the frequencies where ``l_j`` is
  real or of unit size are eigenvalues (:func:`flexctl.design.hinf.loop_crossings`), so
  two crossings a few mHz apart are both found;
* ``warnings``: plain sentences on everything above that a designer must know.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, Literal

import control as ct
import numpy as np
import scipy.linalg
import scipy.optimize

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.parameters import check_positive
from ..sim.controllers import Controller, Delayed
from .hinf import level_crossings, linf_norm, loop_crossings, merge_crossovers, sigma_max
from .laws import LinearLaw, close_loop, plant_model
from .lti import linear_law
from .margins import (
    FrequencyResponse,
    LoopMargins,
    frequency_grid,
    loop_crossovers,
    pole_damping,
    summarize_crossovers,
)

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

__all__ = ["analyze", "LoopAnalysis", "Peak", "DiskMargin", "LinearLaw", "linear_law",
           "LIGHT_DAMPING", "WEAK_SIZE", "design_pose"]

#: Damping ratio below which a closed-loop or estimator mode is called lightly damped.
LIGHT_DAMPING = 0.02
#: A flexible mode whose size in every measured signal (from every torque) is below this
#: fraction of the best-observed (best-controlled) flexible mode's is weakly observable
#: (weakly controllable).
WEAK_SIZE = 0.05
#: |damping ratio| below which a mode counts as undamped (an exact zero up to round-off:
#: the tolerance grows to 100 eps |A| / |lambda| where the eigenvalues are less accurate).
UNDAMPED = 1e-10


def undamped_tolerance(poles: np.ndarray, A: np.ndarray, dt: float | None) -> np.ndarray:
    """Per pole, the |damping ratio| that round-off alone can produce (at least UNDAMPED)."""
    wn, _ = pole_damping(poles, dt)
    err = 100 * np.finfo(float).eps * max(np.linalg.norm(A, 1), 1.0)
    if dt is not None:
        err = err / dt  # |dz| = err gives |ds| = err / (|z| dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.maximum(UNDAMPED, np.where(wn > 0, err / wn, np.inf))
Where = Literal["input", "output"]


# ---------------------------------------------------------------- results
@dataclass(frozen=True)
class Peak:
    """Largest singular value of a closed-loop map over frequency.

    Attributes
    ----------
    value : float
        ``max sigma`` (``inf`` for an undamped mode that shows in the map).
    frequency_hz : float
        Where it is reached, in Hz.
    note : str
        Why the number is infinite or means little (an undamped or unstable loop), else "".
    """

    value: float
    frequency_hz: float
    note: str = ""


@dataclass(frozen=True)
class DiskMargin:
    """Balanced (skew 0) disk margin of a set of loops.

    Attributes
    ----------
    alpha : float
        Disk margin: the loops tolerate simultaneous independent complex gain changes
        inside the disk of diameter ``[(1 - alpha/2)/(1 + alpha/2), (1 + alpha/2)/(1 -
        alpha/2)]``. 0 for an unstable or undamped closed loop.
    gain_range : (float, float)
        That interval of gain factors (the upper end is ``inf`` for ``alpha >= 2``).
    phase_deg : float
        Disk-based phase margin, ``2 atan(alpha / 2)`` in degrees.
    frequency_hz : float
        Frequency of the worst case in Hz.
    loops : int
        Number of loops.
    """

    alpha: float
    gain_range: tuple[float, float]
    phase_deg: float
    frequency_hz: float
    loops: int


def _disk(alpha: float, f_hz: float, loops: int) -> DiskMargin:
    a = float(alpha)
    lo = (1 - a / 2) / (1 + a / 2)
    hi = (1 + a / 2) / (1 - a / 2) if a < 2 else float("inf")
    return DiskMargin(a, (max(lo, 0.0), hi), float(np.degrees(2 * np.arctan(a / 2))),
                      float(f_hz), loops)


def _mu_upper(M: np.ndarray) -> np.ndarray:
    """Upper bound of mu for scalar complex blocks, ``min_D sigma_max(D M D^-1)``, per frequency.

    ``M`` has shape (F, p, p). One loop: ``|M|``. Two loops: exact, in closed form: the
    Frobenius norm ``|m11|^2 + |m22|^2 + |m12|^2 t^2 + |m21|^2 / t^2`` is least at ``t^2 =
    |m21| / |m12|`` while ``det`` does not change, and ``sigma_max^2 = (F + sqrt(F^2 - 4
    |det|^2)) / 2`` grows with it. More loops: Osborne balancing (an upper bound), then the
    convex minimisation over ``log D`` at the three worst frequencies.
    """
    M = np.asarray(M)
    p = M.shape[1]
    if p == 1:
        return np.abs(M[:, 0, 0])
    if p == 2:
        a = np.abs(M)
        F = a[:, 0, 0] ** 2 + a[:, 1, 1] ** 2 + 2 * a[:, 0, 1] * a[:, 1, 0]
        det = np.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])
        return np.sqrt(0.5 * (F + np.sqrt(np.maximum(F * F - 4 * det * det, 0.0))))
    A = np.abs(M) ** 2 + 1e-300
    logd = np.zeros(M.shape[:2])
    for _ in range(30):  # Osborne: make row and column norms (off the diagonal) equal
        for i in range(p):
            r = A[:, i].sum(axis=1) - A[:, i, i]
            c = A[:, :, i].sum(axis=1) - A[:, i, i]
            f = np.where((r > 0) & (c > 0), (c / np.where(r > 0, r, 1.0)) ** 0.25, 1.0)
            logd[:, i] += np.log(f)
            A[:, i, :] *= (f**2)[:, None]
            A[:, :, i] /= (f**2)[:, None]
    d = np.exp(logd - logd[:, :1])
    bound = np.linalg.norm(d[:, :, None] * M / d[:, None, :], 2, axis=(1, 2))
    bound = np.minimum(bound, np.linalg.norm(M, 2, axis=(1, 2)))
    for k in np.argsort(bound)[::-1][:3]:
        def scaled(x, k=k):
            dd = np.exp(np.concatenate(([0.0], x)))
            return np.linalg.norm(dd[:, None] * M[k] / dd[None, :], 2)

        res = scipy.optimize.minimize(scaled, logd[k, 1:] - logd[k, 0], method="L-BFGS-B")
        bound[k] = min(bound[k], float(res.fun))
    return bound


@dataclass(frozen=True, eq=False)
class LoopAnalysis:
    """The linear closed loop of a controller on the arm, and how robust it is.

    Built by :func:`analyze`; every frequency-domain quantity is computed on first use.

    Attributes
    ----------
    arm : FlexibleArm or None
        ``None`` when a linear model was analysed instead of the arm.
    controller : Controller
    pose : (float, float)
        (phi, beta) in rad of the linear model.
    sample_time : float or None
        Sample time in s of the analysis (``None``: continuous).
    delay : int
        Samples of computation delay.
    closed_loop : control.StateSpace
        Inputs ``du[0..1]`` (torque disturbances, N m) and ``dy[0..p-1]`` (disturbances on the
        measured signals); outputs ``u[0..1]`` (torques at the plant input) and ``ym[..]``
        (measured signals as the controller reads them).
    measured : tuple of str
        What the controller reads (the ``y`` of ``dy`` and ``ym``).
    poles : ndarray
        Closed-loop poles (rad/s, or the z-plane when sampled).
    stable : bool
        Every pole strictly inside the stability region (no undamped mode).
    modes : pandas.DataFrame
        One row per closed-loop mode (a complex pair or a real pole), by frequency:
        ``frequency_hz`` (aliased into the Nyquist band when sampled), ``damping``,
        ``origin`` (``"loop"``, ``"regulator"``, ``"estimator"`` or ``"delay"``),
        ``flexible_mode`` (the open-loop flexible mode it mostly is, 1-based; 0 for rigid
        or controller motion), ``open_loop_hz``, then that flexible mode's mass-normalised
        size in each measured signal (``in_<signal>``, omitted for full-state feedback) and
        from each torque (``from_tau1``, ``from_tau2``).
    warnings : tuple of str
        Plain sentences: unstable or undamped modes, weakly observable or controllable
        modes, modes above the Nyquist frequency and where they alias to, lightly damped
        estimator poles, loop transfers that are unstable with the other loops closed, and
        the pose used when neither the call nor the controller gave one.
    pose_source : str
        Where :attr:`pose` came from: ``"given"`` (the ``pose`` argument), ``"model"`` (the
        linear model's operating point or the design result's), ``"controller"`` (the
        controller's design pose) or ``"default"`` ((0, 0): nothing gave a pose; the
        warnings say so).
    """

    arm: FlexibleArm | None
    controller: Controller
    pose: tuple[float, float]
    sample_time: float | None
    delay: int
    closed_loop: ct.StateSpace
    measured: tuple[str, ...]
    poles: np.ndarray
    stable: bool
    modes: pd.DataFrame
    warnings: tuple[str, ...]
    _law: LinearLaw = field(repr=False)
    _plant: ct.StateSpace = field(repr=False)
    _controller: ct.StateSpace = field(repr=False)
    pose_source: str = "given"

    # ------------------------------------------------------------ basics
    @property
    def least_damped(self) -> tuple[float, float]:
        """(frequency in Hz, damping ratio) of the least damped closed-loop mode."""
        m = self.modes[self.modes.origin != "delay"]
        k = m.damping.idxmin()
        return float(m.frequency_hz[k]), float(m.damping[k])

    @cached_property
    def _growing(self) -> np.ndarray:
        _, zeta = pole_damping(self.poles, self.sample_time)
        return zeta < -undamped_tolerance(self.poles, np.asarray(self.closed_loop.A),
                                          self.sample_time)

    @property
    def verdict(self) -> str:
        """One sentence: stable or not, the least damped mode, the input sensitivity peak.

        The peak is given only for a stable loop: for an unstable or undamped one it bounds
        nothing, and the sentence says so instead.
        """
        f, z = self.least_damped
        state = "stable" if self.stable else ("NOT stable" if np.any(self._growing) else
                                              "NOT asymptotically stable (undamped mode)")
        head = (f"linear closed loop at pose ({self.pose[0]:g}, {self.pose[1]:g}) rad is "
                f"{state}: least damped mode {f:.1f} Hz, damping ratio {z:.3g}; ")
        if not self.stable:
            return head + "sensitivity peaks and margins do not apply"
        return head + f"input sensitivity peak {self.peak_text('input')}"

    def peak_text(self, where: Where = "input") -> str:
        """``max sigma(S)`` and where it is reached, as words: "1.96 at 70.7 Hz".

        A continuous loop whose ``S`` only tends to its peak as the frequency grows
        without bound (full-state feedback: ``S -> I``) has it "approached at high
        frequency" rather than at a meaningless number of megahertz.
        """
        pk = self.sensitivity_peak(where)
        wn, _ = pole_damping(self.poles, self.sample_time)
        fastest = float(np.max(wn[np.isfinite(wn)], initial=0.0)) / (2 * np.pi)
        if self.sample_time is None and pk.frequency_hz > 10.0 * max(fastest, 1e-300):
            return f"{pk.value:.3g}, approached at high frequency"
        return f"{pk.value:.3g} at {pk.frequency_hz:.1f} Hz"

    def summary(self) -> dict[str, Any]:
        """JSON-ready verdict: stable, least-damped mode, input sensitivity peak, disk margin.

        This is what gains files keep in their ``stability`` section; an infinite peak (an
        undamped mode) is ``null`` with its ``note``.
        """
        f, z = self.least_damped
        pk = self.sensitivity_peak("input")
        dm = self.disk_margin("input")

        def num(v):
            return None if not np.isfinite(v) else float(f"{v:.6g}")

        return {"stable": bool(self.stable), "pose": [float(p) for p in self.pose],
                "sample_time": self.sample_time, "delay": self.delay,
                "least_damped": {"frequency_hz": num(f), "damping": num(z)},
                "sensitivity_peak": {"value": num(pk.value), "frequency_hz": num(pk.frequency_hz),
                                     "where": "input", "note": pk.note},
                "disk_margin": num(dm.alpha), "warnings": list(self.warnings)}

    # ------------------------------------------------- frequency responses
    def _block(self, where: Where) -> tuple[list[int], list[int]]:
        p = len(self.measured)
        if where == "input":
            return [0, 1], [0, 1]
        if where == "output":
            return list(range(2, 2 + p)), list(range(2, 2 + p))
        raise ParameterError(f"where must be 'input' or 'output'; got {where!r}")

    @cached_property
    def _responses(self) -> dict[str, FrequencyResponse]:
        cl = self.closed_loop
        A, B, C, D = (np.asarray(m, dtype=float) for m in (cl.A, cl.B, cl.C, cl.D))
        out = {}
        for where in ("input", "output"):
            rows, cols = self._block(where)
            out[where] = FrequencyResponse(A, B[:, cols], C[rows], D[np.ix_(rows, cols)],
                                           self.sample_time)
        return out

    def sensitivity(self, where: Where, omega: np.ndarray) -> np.ndarray:
        """``S(jw)`` at the plant input or the measured outputs; shape (F, k, k), w in rad/s."""
        self._block(where)
        return self._responses[where](omega)

    @cached_property
    def grid(self) -> np.ndarray:
        """Frequency grid in rad/s (refined around every lightly damped closed-loop pole)."""
        return frequency_grid(self.poles, self.sample_time)

    def _undamped_in(self, where: Where) -> float | None:
        """Frequency (rad/s) of an undamped mode that shows in S, else None."""
        fr = self._responses[where]
        wn, zeta = pole_damping(fr.poles, self.sample_time)
        tol = undamped_tolerance(fr.poles, fr.A, self.sample_time)
        bad = np.nonzero(np.abs(zeta) <= tol)[0]
        if not bad.size:
            return None
        if not fr._modal:
            return float(wn[bad[0]])
        scale = np.abs(fr._CV).max() * np.abs(fr._WB).max() + 1e-300
        for i in bad:
            if np.abs(np.outer(fr._CV[:, i], fr._WB[i])).max() > 1e-9 * scale:
                return float(wn[i])
        return None

    def _peak(self, where: Where, complementary: bool) -> Peak:
        rows, _ = self._block(where)
        eye = np.eye(len(rows))
        w_bad = self._undamped_in(where)
        if w_bad is not None:
            return Peak(float("inf"), w_bad / (2 * np.pi),
                        f"undamped closed-loop mode at {w_bad / (2 * np.pi):.1f} Hz")
        A, B, C, D = self._ss(where)
        if complementary:  # T = I - S
            C, D = -C, eye - D
        value, w = linf_norm(A, B, C, D, self.sample_time)
        note = "" if self.stable else "the closed loop is unstable: the peak bounds nothing"
        return Peak(float(value), float(w) / (2 * np.pi), note)

    def _ss(self, where: Where) -> tuple[np.ndarray, ...]:
        """(A, B, C, D) of the sensitivity ``S`` at the plant input or the measured outputs."""
        rows, cols = self._block(where)
        cl = self.closed_loop
        A, B, C, D = (np.asarray(m, dtype=float) for m in (cl.A, cl.B, cl.C, cl.D))
        return A, B[:, cols], C[rows], D[np.ix_(rows, cols)]

    def _loop_ss(self, where: Where, j: int) -> tuple[np.ndarray, ...] | None:
        """A realisation of ``l_j = 1 / S_jj - 1`` (None if ``S_jj`` has no feedthrough)."""
        A, B, C, D = self._ss(where)
        b, c, d = B[:, j:j + 1], C[j:j + 1], float(D[j, j])
        if abs(d) < 1e-12:
            return None
        # 1/S_jj: x' = (A - b c / d) x + b / d v, y = -c / d x + v / d
        return A - b @ c / d, b / d, -c / d, np.array([[1.0 / d - 1.0]])

    def sensitivity_peak(self, where: Where = "input") -> Peak:
        """``max sigma(S)`` at the plant input (``"input"``) or the measured outputs."""
        return self._peak_cache[(where, False)] if (where, False) in self._peak_cache else \
            self._peak_cache.setdefault((where, False), self._peak(where, False))

    def complementary_peak(self, where: Where = "input") -> Peak:
        """``max sigma(T)``, ``T = I - S``, at the plant input or the measured outputs."""
        return self._peak_cache[(where, True)] if (where, True) in self._peak_cache else \
            self._peak_cache.setdefault((where, True), self._peak(where, True))

    @cached_property
    def _peak_cache(self) -> dict:
        return {}

    def disk_margin(self, where: Where = "input", loop: int | None = None) -> DiskMargin:
        """Balanced disk margin at the plant input or the measured outputs.

        ``alpha = 1 / max_w mu(S - I/2)`` with one independent complex perturbation per loop.
        With ``loop=j`` (1-based), the SISO disk margin of loop ``j`` alone with the others
        closed, ``1 / max_w |S_jj - 1/2|``: :func:`control.disk_margins` (``skew=0``) of
        that loop transfer.
        """
        key = (where, "disk", loop)
        if key in self._peak_cache:
            return self._peak_cache[key]
        rows, _ = self._block(where)
        k = len(rows)
        if loop is not None and not (isinstance(loop, (int, np.integer)) and 1 <= loop <= k):
            raise ParameterError(f"loop must be an integer from 1 to {k}; got {loop!r}")
        if not self.stable or self._undamped_in(where) is not None:
            f, _ = self.least_damped
            dm = _disk(0.0, f, k)
        else:
            A, B, C, D = self._ss(where)
            D = D - 0.5 * np.eye(k)  # S - I/2
            if loop is not None:
                j = loop - 1
                B, C, D, k = B[:, j:j + 1], C[j:j + 1], D[j:j + 1, j:j + 1], 1
            if k == 1:  # mu = |S_jj - 1/2|: its peak is an L-infinity norm
                peak, w = linf_norm(A, B, C, D, self.sample_time)
            else:
                peak, w = self._mu_peak(where, (A, B, C, D))
            dm = _disk(1.0 / peak if peak > 0 else float("inf"), w / (2 * np.pi), k)
        self._peak_cache[key] = dm
        return dm

    def _mu_peak(self, where: Where, M_ss: tuple[np.ndarray, ...]) -> tuple[float, float]:
        """``max_w mu(S - I/2)`` (rad/s of the peak), located on the level sets of sigma.

        ``mu <= sigma_max``, so wherever ``sigma_max(S - I/2)`` is below the best ``mu`` found
        so far the peak cannot be: the frequencies where ``sigma_max`` crosses that level
        (:func:`~flexctl.design.hinf.level_crossings`, exact) bracket every band that may
        hold a larger ``mu``, and each band is searched densely. Repeated until no band
        holds a larger value.
        """
        k = M_ss[3].shape[0]
        eye = 0.5 * np.eye(k)

        def mu(w):
            return _mu_upper(self.sensitivity(where, np.atleast_1d(w)) - eye)

        g = self.grid
        m = mu(g)
        i = int(np.argmax(m))
        best, at = float(m[i]), float(g[i])
        top = np.pi / self.sample_time if self.sample_time else 10.0 * g[-1]
        for _ in range(6):
            cross = level_crossings(*M_ss, best * (1 + 1e-9), self.sample_time)
            edges = np.unique(np.concatenate(([0.0], cross, [top])))
            raised = False
            for lo, hi in zip(edges[:-1], edges[1:]):
                mid = 0.5 * (lo + hi)
                if sigma_max(*M_ss, [mid], self.sample_time)[0] <= best:
                    continue  # sigma below the level here, so mu too
                w = np.linspace(lo, hi, 201)[1:-1] if lo > 0 else np.geomspace(
                    max(hi * 1e-6, 1e-9), hi, 201)[:-1]
                mw = mu(w)
                j = int(np.argmax(mw))
                a, b = w[max(j - 1, 0)], w[min(j + 1, w.size - 1)]
                res = scipy.optimize.minimize_scalar(lambda x: -mu(x)[0], bounds=(a, b),
                                                     method="bounded",
                                                     options={"xatol": 1e-12 * b})
                val, x = (float(-res.fun), float(res.x)) if -res.fun > mw[j] else (
                    float(mw[j]), float(w[j]))
                if val > best * (1 + 1e-9):
                    best, at, raised = val, x, True
            if not raised:
                break
        return best, at

    def _open_loop_poles(self, where: Where, j: int) -> np.ndarray:
        """Poles of the loop with signal ``j`` open and every other loop closed."""
        P, K = self._plant, self._controller
        if where == "input":
            E = np.eye(2)
            E[j, j] = 0.0
            K = ct.ss(K.A, K.B, E @ K.C, E @ K.D, dt=K.dt)
        else:
            E = np.eye(P.noutputs)
            E[j, j] = 0.0
            K = ct.ss(K.A, K.B @ E, K.C, K.D @ E, dt=K.dt)
        return np.linalg.eigvals(np.asarray(close_loop(P, K).A, dtype=float))

    def _count_unstable(self, poles: np.ndarray) -> int:
        wn, zeta = pole_damping(poles, self.sample_time)
        growing = zeta < -undamped_tolerance(poles, np.asarray(self.closed_loop.A),
                                             self.sample_time)
        rigid = wn < 1e-2  # the free joint's double integrator splits by round-off
        return int(np.sum(growing & ~rigid))

    def loop_margins(self, where: Where = "input") -> tuple[LoopMargins, ...]:
        """Loop-at-a-time margins of every loop (signal) at the plant input or the outputs.

        Loop ``j`` is broken with every other loop closed; its loop transfer is
        ``l_j = 1 / [S]_jj - 1``, read at every crossover: those of its realisation's
        eigenvalue problems (:func:`flexctl.design.hinf.loop_crossings`) and of the
        frequency grid (:func:`flexctl.design.margins.loop_crossovers`). The stability
        margin is ``1 / ||S_jj||_inf``. Crossover frequencies in rad/s. A phase margin is
        the smallest phase change that puts ``l_j`` on -1 at its crossover, ``180 - |arg
        l_j|`` (never negative, see :class:`~flexctl.design.margins.Crossover`); when the
        closed loop is not stable, or ``l_j`` itself is not, the margins measure nothing
        and every loop has ``classical`` False.
        """
        if (where, "margins") in self._peak_cache:
            return self._peak_cache[(where, "margins")]
        rows, _ = self._block(where)
        names = ("tau1", "tau2") if where == "input" else self.measured
        g = self.grid
        A, B, C, D = self._ss(where)
        out = []
        for j in range(len(rows)):
            def loop(w, j=j):
                with np.errstate(divide="ignore", invalid="ignore"):
                    return 1.0 / self.sensitivity(where, w)[:, j, j] - 1.0

            crossings = loop_crossovers(loop, g)
            lss = self._loop_ss(where, j)
            if lss is not None:  # the exact crossings (eigenvalues), with the grid's
                try:
                    crossings = merge_crossovers(loop_crossings(*lss, self.sample_time),
                                                 crossings)
                except np.linalg.LinAlgError:  # a pole at Nyquist: the grid's alone
                    pass
            peak, _ = linf_norm(A, B[:, j:j + 1], C[j:j + 1], D[j:j + 1, j:j + 1],
                                self.sample_time)
            sm = 1.0 / peak if peak > 0 else float("inf")
            out.append(summarize_crossovers(j + 1, crossings, sm,
                                            self._count_unstable(self._open_loop_poles(where, j)),
                                            signal=names[j], closed_loop_stable=self.stable))
        self._peak_cache[(where, "margins")] = tuple(out)
        return tuple(out)

    def margins(self, where: Where = "input") -> pd.DataFrame:
        """Every crossover of every loop as a table (frequencies in Hz, margins as factor/deg)."""
        import pandas as pd

        rows = []
        for lm in self.loop_margins(where):
            for c in lm.crossovers:
                rows.append({"loop": lm.signal, "crossover": c.kind,
                             "frequency_hz": c.frequency / (2 * np.pi),
                             "gain_margin": c.gain_margin, "phase_margin_deg": c.phase_margin_deg,
                             "direction": c.direction, "classical": lm.classical})
        return pd.DataFrame(rows, columns=["loop", "crossover", "frequency_hz", "gain_margin",
                                           "phase_margin_deg", "direction", "classical"])

    def to_pandas(self, where: Where = "input") -> pd.DataFrame:
        """The curves of :meth:`figure`: ``sigma_max`` of S and T and ``mu(S - I/2)`` per Hz."""
        import pandas as pd

        g = self.grid
        S = self.sensitivity(where, g)
        eye = np.eye(S.shape[1])
        return pd.DataFrame({
            "frequency_hz": g / (2 * np.pi),
            f"sigma_S_{where}": np.linalg.svd(S, compute_uv=False)[:, 0],
            f"sigma_T_{where}": np.linalg.svd(eye - S, compute_uv=False)[:, 0],
            f"sigma_S_minus_half_{where}": np.linalg.svd(S - 0.5 * eye, compute_uv=False)[:, 0],
        }).set_index("frequency_hz")

    def figure(self, where: Where = "input"):
        """Singular values of S and T, the loop-at-a-time Nyquist curves and the pole map.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from ..plots.analysis import plot_loop_analysis

        return plot_loop_analysis(self, where=where)


# ---------------------------------------------------------------- analyze
def design_pose(states: tuple[str, ...], controller: Any) -> tuple[float, float]:
    """(phi, beta) in rad at which a controller was designed (its ``design_pose``), or 0."""
    pose = getattr(controller, "design_pose", None)
    if pose is not None:
        return tuple(float(v) for v in pose)
    return 0.0, 0.0


def _modes_table(arm, pose, law, lam, vec, dt, labels) -> pd.DataFrame:
    import pandas as pd

    wn, zeta = pole_damping(lam, dt)
    if arm is None:  # a model without the arm: no modal sizes
        origin = labels if labels is not None else ["loop"] * lam.size
        origin = ["delay" if dt is not None and abs(p) < 1e-6 else o
                  for p, o in zip(lam, origin)]
        df = pd.DataFrame({"frequency_hz": np.where(np.isfinite(wn), wn, np.nan) / (2 * np.pi),
                           "damping": zeta, "origin": origin})
        return df.sort_values(["frequency_hz", "damping"], kind="stable").reset_index(drop=True)
    freqs, shapes = arm.modes(*pose, joints="free")
    M0 = arm.mass_matrix(arm.pose_state(*pose)[: arm.n_q])
    _, every = scipy.linalg.eigh(arm.stiffness_matrix, M0)  # rigid pair first, M0-normalised
    # mass-normalised sizes of each open-loop flexible mode
    sysC = linearize(arm, *pose, outputs=law.measured)
    C = np.asarray(sysC.C)
    sizes_y = np.abs(C[:, : arm.n_q] @ shapes) + np.abs(C[:, arm.n_q:] @ shapes)  # (p, nf)
    sizes_u = np.abs(shapes.T @ arm.input_matrix)  # (nf, 2)
    nq = arm.n_q
    rows = []
    for i in range(lam.size):
        v = vec[:nq, i]  # the plant's states come first in the interconnection
        eta = np.abs(every.T @ M0 @ v)  # modal coordinates: q = sum eta_k phi_k
        flex, rigid = eta[2:], eta[:2]
        origin = labels[i] if labels is not None else "loop"
        if dt is not None and abs(lam[i]) < 1e-6:
            origin = "delay"
        k = int(np.argmax(flex)) if flex.size and flex.max() > rigid.max() else -1
        row = {"frequency_hz": wn[i] / (2 * np.pi) if np.isfinite(wn[i]) else np.nan,
               "damping": zeta[i], "origin": origin, "flexible_mode": k + 1,
               "open_loop_hz": freqs[k] if k >= 0 else np.nan}
        if not law.full_state:
            for s, name in enumerate(law.measured):
                row[f"in_{name}"] = sizes_y[s, k] if k >= 0 else np.nan
        row["from_tau1"] = sizes_u[k, 0] if k >= 0 else np.nan
        row["from_tau2"] = sizes_u[k, 1] if k >= 0 else np.nan
        rows.append(row)
    df = pd.DataFrame(rows).sort_values(["frequency_hz", "damping"], kind="stable")
    return df.reset_index(drop=True)


def _label(lam: np.ndarray, law: LinearLaw, delay: int, dt) -> list[str] | None:
    if law.regulator_poles is None or delay:
        return None
    reg = np.asarray(law.regulator_poles)
    est = np.asarray(law.estimator_poles)
    out = []
    for p in lam:
        if dt is not None and abs(p) < 1e-6:  # a pure delay (a nilpotent block splits)
            out.append("delay")
            continue
        dr, de = np.min(np.abs(reg - p)), np.min(np.abs(est - p))
        out.append("regulator" if dr <= de else "estimator")
    return out


def _sentences(arm, pose, law, df, tol, dt) -> list[str]:
    out = []
    for f, z, t, o in zip(df.frequency_hz, df.damping, tol, df.origin):
        if o == "delay" or not np.isfinite(f):
            continue
        if z < -t:
            out.append(f"the closed loop is NOT stable: a mode at {f:.1f} Hz grows at "
                       f"{-z * 2 * np.pi * f:.3g} 1/s (damping ratio {z:.3g})")
        elif abs(z) <= t:
            out.append(f"a closed-loop mode at {f:.1f} Hz is undamped (damping ratio 0 to "
                       "round-off): the loop is not asymptotically stable and the "
                       "sensitivity peaks are infinite there")
    if arm is None:
        freqs = np.zeros(0)
    else:
        freqs, shapes = arm.modes(*pose, joints="free")
        sysC = linearize(arm, *pose, outputs=law.measured)
        C = np.asarray(sysC.C)
        sizes_y = np.abs(C[:, : arm.n_q] @ shapes) + np.abs(C[:, arm.n_q:] @ shapes)
        sizes_u = np.abs(shapes.T @ arm.input_matrix)

    def listing(rel):
        return ", ".join(f"{freqs[k]:.1f} Hz ({100 * r:.1f} %)" for k, r in rel)

    if arm is not None and not law.full_state:
        rel = (sizes_y / np.maximum(sizes_y.max(axis=1, keepdims=True), 1e-300)).max(axis=0)
        weak = [(k, rel[k]) for k in np.nonzero(rel < WEAK_SIZE)[0]]
        if weak:
            out.append(f"weakly observable from ({', '.join(law.measured)}): the flexible "
                       f"mode(s) {listing(weak)}, their largest size in a measured signal as "
                       "a share of the best-observed mode's")
    if arm is not None:
        relu = (sizes_u / np.maximum(sizes_u.max(axis=0, keepdims=True), 1e-300)).max(axis=1)
        weak = [(k, relu[k]) for k in np.nonzero(relu < WEAK_SIZE)[0]]
        if weak:
            out.append(f"weakly controllable from (tau1, tau2): the flexible mode(s) "
                       f"{listing(weak)}, their largest size from a torque as a share of the "
                       "best-controlled mode's")
    if dt is not None:
        fn = 0.5 / dt
        above = freqs[freqs > fn]
        if above.size:
            alias = np.abs(above - np.round(above * dt) / dt)
            pairs = ", ".join(f"{f:.1f} Hz -> {a:.1f} Hz" for f, a in zip(above, alias))
            out.append(f"{above.size} flexible mode(s) lie above the Nyquist frequency "
                       f"{fn:.1f} Hz of the {dt * 1e3:g} ms sample time and alias to lower "
                       f"frequencies in the sampled loop: {pairs}")
    if law.estimator_poles is not None:
        wn, z = pole_damping(np.asarray(law.estimator_poles), dt)
        light = (z < LIGHT_DAMPING) & np.isfinite(wn) & (wn > 1e-2)
        seen = set()
        for w, zz in sorted(zip(wn[light], z[light])):
            key = round(w, 3)
            if key in seen:
                continue
            seen.add(key)
            out.append(f"an estimator pole at {w / (2 * np.pi):.1f} Hz is lightly damped "
                       f"(damping ratio {zz:.3g}): the estimate of that motion converges "
                       "slowly")
    return out


def analyze(
    arm: FlexibleArm | ct.StateSpace,
    controller: Controller | Any,
    pose: tuple[float, float] | None = None,
    *,
    sample_time: float | None = None,
    delay: int = 0,
) -> LoopAnalysis:
    """Linear closed-loop analysis of ``controller`` on ``arm`` at ``pose``.

    Parameters
    ----------
    arm : FlexibleArm or control.StateSpace
        The arm, linearised at ``pose``; or a continuous linear model of it (e.g. a reduced
        one) with named states and the controller's measured signals among its outputs,
        analysed as given (its operating point's pose is the pose; no modal sizes then).
    controller : Controller or LQRDesign
        A PD (on beta or on the motor angle), an LQR (continuous or sampled, with or
        without integral action), an LQG (continuous or sampled, current or predictor
        form), a :class:`flexctl.Delayed` one of those, any linear law with a
        state-space form (:class:`flexctl.LTIController`, :func:`flexctl.design.lti.law_of`)
        or a kind with a method ``linear_law(model)`` (an MPC). An
        :class:`~flexctl.design.lqr.LQRDesign` brings its design pose.
    pose : (float, float), optional
        (phi, beta) in rad of the linear model. By default the design pose the controller
        carries (an LQRDesign's operating point, an LQG's estimator operating point, an
        LQR's fixed target); for one that carries none (a PD) (0, 0), and the first of
        the warnings says so (``pose_source`` is then ``"default"``).
    sample_time : float, optional
        Analyse a continuous controller run digitally at this sample time in s (a static
        law as is, a dynamic one discretised by ZOH). A sampled controller is analysed at
        its own sample time; another value is refused.
    delay : int
        Samples of computation delay added to a sampled loop (the torque computed at
        sample k is applied at k + 1 for ``delay=1``).

    Returns
    -------
    LoopAnalysis

    Raises
    ------
    ParameterError
        For an unknown controller kind, a controller made for another arm, a delay without
        a sample time, or a sample time that contradicts the controller's.

    Examples
    --------
    The default PD on the 2 + 2 element arm, at rest at (0.3, 0.2) rad:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> an = flexctl.analyze(arm, flexctl.PD(), pose=(0.3, 0.2))
    >>> peak = an.sensitivity_peak("input")
    >>> an.stable, f"input sensitivity peak {peak.value:.2f} at {peak.frequency_hz:.1f} Hz"
    (True, 'input sensitivity peak 6.65 at 52.0 Hz')
    >>> print(f"disk margin {an.disk_margin('input').alpha:.3f}")
    disk margin 0.855
    """
    model = arm
    source = "given"
    if isinstance(model, ct.StateSpace):
        if not ct.isctime(model, strict=True) or model.ninputs != 2:
            raise ParameterError("a model for analyze must be a continuous StateSpace with the "
                                 "inputs tau1, tau2")
        arm = None
        op = getattr(model, "operating_point", None)
        if pose is None and op is not None:
            pose, source = op.pose, "model"
        states = tuple(model.state_labels)
    elif isinstance(model, FlexibleArm):
        states = tuple(model.state_names)
    else:
        raise ParameterError(f"arm must be a FlexibleArm or a control.StateSpace; got "
                             f"{type(model).__name__}")
    if not isinstance(controller, Controller) and callable(getattr(controller, "controller",
                                                                   None)):
        # a design result (LQRDesign): its controller, at the pose it was designed at
        op = getattr(controller, "operating_point", None)
        if pose is None and op is not None:
            pose, source = op.pose, "model"
        controller = controller.controller()
    if not isinstance(controller, Controller):
        raise ParameterError(f"controller must be a flexctl Controller; got "
                             f"{type(controller).__name__}")
    if isinstance(delay, bool) or not isinstance(delay, (int, np.integer)) or delay < 0:
        raise ParameterError(f"delay must be an integer >= 0; got {delay!r}")
    delay = int(delay)
    inner = controller
    while isinstance(inner, Delayed):
        delay += inner.delay
        inner = inner.controller
    # a law designed for a computation delay (Kw) runs with it: the torque it computes at
    # sample k is applied from k + 1 on; its loop view holds that delay as a state
    designed = int(getattr(inner, "delay", 0) or 0)
    if pose is None:
        source = "default" if getattr(inner, "design_pose", None) is None else "controller"
        pose = design_pose(states, inner)
    pose = tuple(float(v) for v in np.asarray(pose, dtype=float).reshape(-1))
    if len(pose) != 2 or not np.all(np.isfinite(pose)):
        raise ParameterError(f"pose must be a finite pair (phi, beta); got {pose!r}")
    law = linear_law(model, inner, pose)
    dt = law.dt
    if sample_time is not None:
        sample_time = check_positive("sample_time", sample_time)
        if dt is not None and not np.isclose(sample_time, dt, rtol=1e-12, atol=0.0):
            raise ParameterError(f"sample_time {sample_time:g} s contradicts the controller's "
                                 f"{dt:g} s")
        dt = sample_time
    if delay and dt is None:
        raise ParameterError("delay needs a sampled loop: give sample_time or a sampled "
                             "controller")
    if law.dt is None and dt is not None:  # emulate a continuous law at dt
        Kc = law.closed(0)
        Kc = ct.ss(Kc.D) if Kc.nstates == 0 else ct.c2d(Kc, dt, method="zoh")
        law = LinearLaw(np.asarray(Kc.A), np.asarray(Kc.B), np.zeros((Kc.nstates, 2)),
                        np.asarray(Kc.C), np.asarray(Kc.D), np.zeros((2, 2)), dt, law.measured)
    P = plant_model(model, pose, law, dt)
    K = law.closed(delay)
    p = len(law.measured)
    tag = 0 if dt is None else dt
    Pn = ct.ss(P.A, P.B, P.C, P.D, dt=tag, name="plant", inputs=[f"u[{i}]" for i in range(2)],
               outputs=[f"y[{i}]" for i in range(p)])
    Kn = ct.ss(K.A, K.B, K.C, K.D, dt=tag, name="controller",
               inputs=[f"ym[{i}]" for i in range(p)], outputs=[f"uc[{i}]" for i in range(2)])
    cl = close_loop(Pn, Kn)
    poles = np.asarray(np.linalg.eigvals(np.asarray(cl.A, dtype=float)))
    _, zeta = pole_damping(poles, dt)
    Acl = np.asarray(cl.A, dtype=float)
    stable = bool(np.all(zeta > undamped_tolerance(poles, Acl, dt)))
    lam, vec = np.linalg.eig(np.asarray(cl.A, dtype=float))
    keep = lam.imag >= -1e-12 * np.maximum(np.abs(lam), 1.0)  # one of each complex pair
    lam, vec = lam[keep], vec[:, keep]
    modes = _modes_table(arm, pose, law, lam, vec, dt,
                         _label(lam, law, delay + designed, dt))
    words = _sentences(arm, pose, law, modes, undamped_tolerance(
        2 * np.pi * modes.frequency_hz.to_numpy(), Acl, None) if dt is None else
        undamped_tolerance(np.exp(2j * np.pi * modes.frequency_hz.to_numpy() * dt), Acl, dt),
        dt)
    an = LoopAnalysis(arm=arm, controller=controller, pose=pose, sample_time=dt,
                      delay=delay + designed,
                      closed_loop=cl, measured=law.measured, poles=poles, stable=stable,
                      modes=modes, warnings=(), _law=law, _plant=Pn, _controller=Kn,
                      pose_source=source)
    if source == "default":  # a PD carries no pose: say which one the numbers are for
        words.insert(0, f"no pose given and the {type(inner).__name__} carries none: analysed "
                        f"at pose ({pose[0]:g}, {pose[1]:g}) rad; pass pose=(phi, beta) for "
                        "another")
    for lm in an.loop_margins("input"):
        if lm.unstable_poles:
            words.append(f"with the other loop closed, the loop transfer of {lm.signal} has "
                         f"{lm.unstable_poles} unstable pole(s): its classical gain and phase "
                         "margins do not apply (stability needs encirclements of -1); use "
                         "the disk margin")
    object.__setattr__(an, "warnings", tuple(words))
    return an
