r"""Measured frequency responses as calibration data: :class:`FrequencyExperiment`.

A frequency response (FRF) is a complex gain per frequency from one input to one measured
signal, from a swept sine or a Welch/CSD estimate (:func:`flexctl.identify.identification.
frequency_experiment`). The model's prediction is the linearisation of the arm at the
experiment's pose (:func:`flexctl.linearize`); what the record means is set by each channel's
**input**:

``tau1``, ``tau2`` (open loop)
    The plant's response to the joint torque in N m, however it was measured (free joints,
    or the ratio of two closed-loop spectra): :math:`G(j\omega) = C (j\omega I - A)^{-1} B + D`,
    or with ``sample_time`` the zero-order-hold sampled plant at :math:`z = e^{j\omega T}`
    (what a Welch estimate from data sampled every T s measures).
``d1``, ``d2`` (closed loop)
    An excitation torque added to the command of the recorded ``controller``
    (``tau = F r - K x + d``): the loop's response from ``d`` to the output.
``phi_ref``, ``beta_ref`` (closed loop)
    The controller's reference angle in rad (its rate reference held at zero, or its
    derivative with ``reference_rates=True``): the loop's response from the reference.

A closed-loop channel needs the controller that ran the arm (a static state feedback: PD,
LQR); a digital controller sets the sample time. Outputs are names from the output catalogue
(``phi``, ``gamma``, ``tip_y``, ``tip_acceleration``, ...) and, in closed loop, ``tau1`` and
``tau2`` (the torque the loop applied).

:func:`frf_residual` compares model and measurement by the complex logarithm of their ratio,

.. math:: r(\omega) = \sqrt{w(\omega)}\,\log\frac{G_{model}(j\omega)}{G_{meas}(j\omega)}
          = \sqrt{w}\,\bigl(\Delta \ln|G| + j\,\Delta\angle G\bigr),

the log-magnitude error (nepers) and the phase error (rad, wrapped to :math:`(-\pi, \pi]`)
with equal weight: for small errors, the complex relative error. It treats a resonance and an
anti-resonance alike, whatever the FRF's level. With a coherence :math:`\gamma^2` per
frequency the weight is :math:`w = \gamma^2 / (1 - \gamma^2)`, the inverse of the relative
variance of a Welch estimate (up to the number of averages), clipped to ``1e4`` and
normalised to a mean of 1; without one every frequency weighs the same.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize, output_names, zoh
from ..model.parameters import ArmParameters, check_positive
from ..sim.controllers import Controller, OpenLoop

__all__ = [
    "FrequencyExperiment",
    "FRF_INPUTS",
    "OPEN_LOOP_INPUTS",
    "model_frequency_response",
    "frf_residual",
    "channel_label",
]

#: Inputs of a plant FRF (N m).
OPEN_LOOP_INPUTS = ("tau1", "tau2")
#: Every input an FRF channel may have: plant torques, loop torque excitations (N m),
#: loop references (rad).
FRF_INPUTS = OPEN_LOOP_INPUTS + ("d1", "d2", "phi_ref", "beta_ref")
_WEIGHT_CAP = 1e4


def channel_label(output: str, input: str) -> str:
    """``"output/input"``: how reports and figures name an FRF channel."""
    return f"{output}/{input}"


def finite_column(src: str, label: str, values: Any, n: int | None, *, per: str = "value",
                   against: str = "f", complex_: bool = False) -> np.ndarray:
    """A read-only 1-D array of finite numbers, ``n`` long unless None.

    The one check of a record's columns (here and in :mod:`flexctl.identify.calibration`):
    errors name the source, ``label`` and the first bad row; ``per`` is what one entry
    is (a value, a sample), ``against`` the column whose length ``n`` is.
    """
    try:
        arr = np.asarray(values, dtype=complex if complex_ else float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{src}: {label} must be numbers") from exc
    if n is not None and arr.size != n:
        raise ParameterError(f"{src}: {label} has {arr.size} {per}s; {against} has {n}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ParameterError(f"{src}: {label} has {bad.size} NaN or infinite {per}(s), the "
                             f"first at row {bad[0]}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class FrequencyExperiment:
    """A measured frequency response of the arm at a pose.

    Parameters
    ----------
    frequency : array_like, shape (k,)
        Frequencies in Hz, positive and increasing (at least 3).
    responses : mapping of (str, str) to array_like, each shape (k,), complex
        ``{(output, input): G}``: the output's complex amplitude per unit input, in the
        output's SI unit per N m (per rad for a reference input). Inputs from
        :data:`FRF_INPUTS` (see the module docstring for what each means); outputs from the
        output catalogue, or ``tau1`` / ``tau2`` in closed loop.
    pose : (float, float)
        (phi, beta) in rad at which the response was measured.
    sample_time : float, optional
        Sample time in s if the FRF is of the sampled system (zero-order hold; a Welch
        estimate from sampled data, or a loop closed by a digital controller); ``None``: the
        continuous response (a swept sine on an analyser). A digital controller sets it.
    controller : Controller, optional
        The law that closed the loop, for closed-loop inputs (``d1``, ``d2``, ``phi_ref``,
        ``beta_ref``); a static state feedback (PD, LQR).
    coherence : mapping of (str, str) to array_like, optional
        Magnitude-squared coherence (0 .. 1) per channel; it weights the frequencies.
    reference_rates : bool
        For a reference input: whether the rate reference followed the angle's derivative
        (``dphi_ref = d phi_ref / dt``); by default it was held at zero.
    source : str
        Where the data came from (a file name); errors and reports name it.
    """

    frequency: np.ndarray
    responses: Mapping[tuple[str, str], np.ndarray]
    pose: tuple[float, float]
    sample_time: float | None = None
    controller: Controller | None = None
    coherence: Mapping[tuple[str, str], np.ndarray] | None = None
    reference_rates: bool = False
    source: str = "frequency response"

    def __post_init__(self) -> None:
        src = str(self.source)
        object.__setattr__(self, "source", src)
        f = finite_column(src, "column 'f'", self.frequency, None)
        if f.size < 3:
            raise ParameterError(f"{src}: column 'f' needs at least 3 frequencies; got {f.size}")
        if f[0] <= 0 or np.any(np.diff(f) <= 0):
            raise ParameterError(f"{src}: column 'f' must be positive and increasing (Hz)")
        if self.controller is not None and isinstance(self.controller, OpenLoop):
            object.__setattr__(self, "controller", None)
        ctrl = self.controller
        if ctrl is not None and not isinstance(ctrl, Controller):
            raise ParameterError(f"{src}: controller must be a flexctl Controller; got "
                                 f"{type(ctrl).__name__}")
        ts = None if self.sample_time is None else check_positive("sample_time",
                                                                  self.sample_time)
        if ctrl is not None and ctrl.sample_time is not None:
            if ts is None:
                ts = float(ctrl.sample_time)
            elif abs(ts - ctrl.sample_time) > 1e-9 * ts:
                raise ParameterError(f"{src}: sample time {ts:g} s disagrees with the "
                                     f"controller's {ctrl.sample_time:g} s")
        if ts is not None and f[-1] >= 0.5 / ts:
            raise ParameterError(f"{src}: column 'f' reaches {f[-1]:g} Hz, at or above the "
                                 f"Nyquist frequency {0.5 / ts:g} Hz of the sample time {ts:g} s")
        if not isinstance(self.responses, Mapping) or not self.responses:
            raise ParameterError(f"{src}: responses must map (output, input) to complex values")
        resp = {}
        for key, values in self.responses.items():
            if not (isinstance(key, tuple) and len(key) == 2 and all(isinstance(k, str)
                                                                     for k in key)):
                raise ParameterError(f"{src}: a response key must be (output, input); got "
                                     f"{key!r}")
            out, inp = key
            label = channel_label(out, inp)
            if inp not in FRF_INPUTS:
                raise ParameterError(f"{src}: channel {label!r}: input must be one of "
                                     f"{', '.join(FRF_INPUTS)}")
            closed = inp not in OPEN_LOOP_INPUTS
            if closed and ctrl is None:
                raise ParameterError(f"{src}: channel {label!r} is a closed-loop response; "
                                     "give the controller that closed the loop")
            if out in OPEN_LOOP_INPUTS and not closed:
                raise ParameterError(f"{src}: channel {label!r}: a torque is an output only "
                                     "of a closed-loop response (input d1, d2, phi_ref or "
                                     "beta_ref)")
            G = finite_column(src, f"channel {label!r}", values, f.size, complex_=True)
            zero = np.flatnonzero(G == 0)
            if zero.size:
                raise ParameterError(f"{src}: channel {label!r} is zero at row {zero[0]}; "
                                     "the fit compares logarithms")
            resp[(out, inp)] = G
        coh = {}
        for key, values in dict(self.coherence or {}).items():
            if key not in resp:
                raise ParameterError(f"{src}: coherence for {key!r}, which has no response")
            c = finite_column(src, f"coherence of {channel_label(*key)!r}", values, f.size)
            if np.any((c < 0) | (c > 1)):
                raise ParameterError(f"{src}: coherence of {channel_label(*key)!r} must be "
                                     "within 0 .. 1")
            coh[key] = c
        try:
            phi, beta = (float(v) for v in self.pose)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{src}: pose must be (phi, beta) in rad; got "
                                 f"{self.pose!r}") from exc
        if not (math.isfinite(phi) and math.isfinite(beta)):
            raise ParameterError(f"{src}: pose must be finite; got {self.pose!r}")
        object.__setattr__(self, "frequency", f)
        object.__setattr__(self, "responses", resp)
        object.__setattr__(self, "coherence", coh)
        object.__setattr__(self, "sample_time", ts)
        object.__setattr__(self, "pose", (phi, beta))
        object.__setattr__(self, "reference_rates", bool(self.reference_rates))

    # ------------------------------------------------------------- views
    @property
    def channels(self) -> tuple[tuple[str, str], ...]:
        """(output, input) of each measured response, in order."""
        return tuple(self.responses)

    @property
    def labels(self) -> tuple[str, ...]:
        """``"output/input"`` of each channel."""
        return tuple(channel_label(*c) for c in self.channels)

    @property
    def outputs(self) -> tuple[str, ...]:
        """Measured outputs from the catalogue (torques excluded), each once, in order."""
        seen: dict[str, None] = {}
        for out, _ in self.channels:
            if out not in OPEN_LOOP_INPUTS:
                seen[out] = None
        return tuple(seen)

    @property
    def G(self) -> np.ndarray:
        """Measured responses, shape (k, channels), complex."""
        return np.column_stack([self.responses[c] for c in self.channels])

    @property
    def n_frequencies(self) -> int:
        """Number of frequencies k."""
        return int(self.frequency.size)

    @property
    def closed_loop(self) -> bool:
        """True if any channel is a response of the closed loop."""
        return any(inp not in OPEN_LOOP_INPUTS for _, inp in self.channels)

    def weights(self) -> np.ndarray:
        """Weight of each frequency per channel, shape (k, channels); mean 1 per channel."""
        out = np.ones((self.n_frequencies, len(self.channels)))
        for j, c in enumerate(self.channels):
            coh = self.coherence.get(c) if self.coherence else None
            if coh is not None:
                w = np.clip(coh / np.maximum(1.0 - coh, 1.0 / _WEIGHT_CAP), 0.0, _WEIGHT_CAP)
                out[:, j] = w / w.mean() if w.mean() > 0 else 1.0
        return out

    def check_outputs(self, arm: FlexibleArm) -> None:
        """Raise :class:`ParameterError` naming the channel if an output is not in the catalogue."""
        valid = output_names(arm)
        for out, inp in self.channels:
            if out not in valid and out not in OPEN_LOOP_INPUTS:
                raise ParameterError(f"{self.source}: channel {channel_label(out, inp)!r}: "
                                     f"{out!r} is not an output of the arm; valid names: "
                                     f"{', '.join(valid)}")


# ---------------------------------------------------------------- model
def _resolvent(A: np.ndarray, B: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(p I - A)^{-1} B`` at every point p, shape (k, n, m), by one Hessenberg form.

    ``A = Q H Q^T`` with H upper Hessenberg makes each solve cheap and well conditioned.
    """
    H, Q = scipy.linalg.hessenberg(A, calc_q=True)
    QB = Q.T @ B
    n = A.shape[0]
    M = points[:, None, None] * np.eye(n)[None] - H[None]
    X = np.linalg.solve(M, np.broadcast_to(QB, (points.size,) + QB.shape))
    return np.einsum("ij,kjm->kim", Q, X)


def _state_feedback(exp: FrequencyExperiment, arm: FlexibleArm) -> tuple[np.ndarray, np.ndarray]:
    fb = exp.controller.state_feedback(arm)  # type: ignore[union-attr]
    if fb is None:
        raise ParameterError(
            f"{exp.source}: a closed-loop frequency response is predicted for a static "
            f"state-feedback law (PD, LQR); {exp.controller.kind!r} has its own dynamics. Fit "  # type: ignore[union-attr]
            "the plant's response instead (inputs tau1, tau2: the ratio of the output's and "
            "the torque's cross spectra with the excitation)")
    return np.asarray(fb[0], dtype=float), np.asarray(fb[1], dtype=float)


def model_frequency_response(params: ArmParameters | FlexibleArm,
                             experiment: FrequencyExperiment) -> np.ndarray:
    """The model's frequency response for each channel of ``experiment``.

    Parameters
    ----------
    params : ArmParameters or FlexibleArm
        The model; linearised at the experiment's pose.
    experiment : FrequencyExperiment

    Returns
    -------
    ndarray, shape (k, channels), complex
        In the units of the measurement (output unit per N m or per rad).
    """
    arm = params if isinstance(params, FlexibleArm) else FlexibleArm(params)
    exp = experiment
    exp.check_outputs(arm)
    outs = exp.outputs or ("phi",)
    sys = linearize(arm, *exp.pose, outputs=outs)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    w = 2.0 * np.pi * exp.frequency
    ts = exp.sample_time
    out_row = {name: k for k, name in enumerate(outs)}
    result = np.empty((exp.n_frequencies, len(exp.channels)), dtype=complex)
    open_cols = [j for j, (_, inp) in enumerate(exp.channels) if inp in OPEN_LOOP_INPUTS]
    closed_cols = [j for j in range(len(exp.channels)) if j not in open_cols]
    points = np.exp(1j * w * ts) if ts is not None else 1j * w
    if open_cols:
        Ao, Bo = (A, B) if ts is None else zoh(A, B, ts)
        X = _resolvent(Ao, Bo, points)                 # (k, n, 2)
        Y = np.einsum("pi,kim->kpm", C, X) + D[None]   # G = C (pI - A)^-1 B + D
        for j in open_cols:
            out, inp = exp.channels[j]
            result[:, j] = Y[:, out_row[out], OPEN_LOOP_INPUTS.index(inp)]
    if closed_cols:
        K, F = _state_feedback(exp, arm)
        # input vectors of the loop: e_j for a torque excitation d_j, F_j (+ jw F_rate) for a
        # reference; tau = F r - K x + d
        E = np.zeros((2, 4))
        E[0, 0] = E[1, 1] = 1.0
        digital = exp.controller.sample_time is not None  # type: ignore[union-attr]
        if digital:
            Ad, Bd = zoh(A, B, ts)
            Acl, Bcl = Ad - Bd @ K, Bd                  # x+ = Ad x + Bd (F r - K x + d)
        elif ts is None:
            Acl, Bcl = A - B @ K, B
        else:  # a continuous loop sampled by the data: hold the input
            Acl, Bcl = zoh(A - B @ K, B, ts)
        # per input: the torque it adds (2,) as the loop's input, at each frequency
        U = np.zeros((exp.n_frequencies, 2, 4), dtype=complex)
        U[:, :, 0] = E[:, 0]
        U[:, :, 1] = E[:, 1]
        rate = 1j * w if exp.reference_rates else np.zeros_like(w)
        U[:, :, 2] = F[:, 0][None] + rate[:, None] * F[:, 2][None]
        U[:, :, 3] = F[:, 1][None] + rate[:, None] * F[:, 3][None]
        X = _resolvent(Acl, Bcl, points)                # (k, n, 2) per unit loop torque
        Xu = np.einsum("kim,kmj->kij", X, U)            # (k, n, 4) per unit input
        Cy = np.vstack((C - D @ K, -K))                 # outputs, then the torques
        Dy = np.vstack((D, np.eye(2)))
        Y = np.einsum("pi,kij->kpj", Cy, Xu) + np.einsum("pm,kmj->kpj", Dy, U)
        order = {"d1": 0, "d2": 1, "phi_ref": 2, "beta_ref": 3}
        for j in closed_cols:
            out, inp = exp.channels[j]
            row = len(outs) + OPEN_LOOP_INPUTS.index(out) if out in OPEN_LOOP_INPUTS \
                else out_row[out]
            result[:, j] = Y[:, row, order[inp]]
    return result


def frf_residual(model: np.ndarray, experiment: FrequencyExperiment) -> np.ndarray:
    """Weighted complex-log residual, real and imaginary parts stacked: shape (2 k, channels).

    ``sqrt(w) * log(G_model / G_meas)``: rows 0..k-1 the log-magnitude error in nepers,
    rows k..2k-1 the phase error in rad (see the module docstring).
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.log(model / experiment.G) * np.sqrt(experiment.weights())
    return np.vstack((r.real, r.imag))
