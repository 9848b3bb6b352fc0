r"""A first look at measured data, and excitation signals to measure with.

Non-parametric tools that need no model, to check data before :func:`flexctl.calibrate`:

* :func:`frequency_response`: the frequency response from a torque to a measured signal,
  estimated from time data by Welch's averaged (cross) spectra (:func:`scipy.signal.csd`):
  :math:`\hat G = \hat S_{u y} / \hat S_{u u}` (the H1 estimator) with its coherence.
  :func:`frequency_experiment` makes such estimates a
  :class:`~flexctl.identify.frf.FrequencyExperiment` that :func:`flexctl.calibrate` fits: from
  a torque in an open-loop record, or from the reference of a closed-loop record (the loop's
  response: the reference is noise-free and uncorrelated with the sensor noise, so the H1
  estimate is unbiased).
* :func:`measured_modes`: natural frequencies and damping ratios from the data, by the
  eigensystem realisation algorithm (python-control's :func:`~control.markov` and
  :func:`~control.eigensys_realization`) or by peak picking with half-power bandwidths on the
  frequency response; :func:`mode_table` places them beside the model's modes at the
  experiment's pose.

And :func:`design_excitation`: a logarithmic chirp or a Schroeder-phased multisine torque over
a band, scaled so the linear model's link deflections stay within the small-deflection range
(:data:`SMALL_DEFLECTION` of each link's length), with the open-loop
:class:`~flexctl.OpenLoop` input that plays it through :func:`flexctl.simulate`.

In closed loop the torque is correlated with the sensor noise through the controller, so the
H1 estimate is biased where the coherence is low; the peaks and the ERA modes of lightly damped
modes are robust to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np
import scipy.signal

from ..errors import DesignError, ParameterError
from ..model.arm import FlexibleArm
from ..model.linearization import linearize
from ..model.modal import system_modes
from ..model.parameters import ArmParameters, check_positive
from ..sim.controllers import OpenLoop
from ..sim.maneuver import Maneuver
from .experiment import Experiment, closed_loop_matrix, dlsim, f64, zoh
from .frf import FrequencyExperiment

__all__ = [
    "FrequencyResponseEstimate",
    "ModalEstimate",
    "Excitation",
    "frequency_response",
    "frequency_experiment",
    "measured_modes",
    "mode_table",
    "peak_frequencies",
    "model_peak_frequencies",
    "modal_start",
    "design_excitation",
    "SMALL_DEFLECTION",
]

#: Stabilisation diagram tolerances: relative frequency and damping-ratio change of a mode
#: between ERA orders that still counts as the same mode.
FREQUENCY_TOLERANCE = 0.01
DAMPING_TOLERANCE = 0.3

#: Largest link deflection an excitation may cause, as a fraction of the link's length: the
#: beam model neglects foreshortening, good to a fraction of a percent at 2 % of the length.
SMALL_DEFLECTION = 0.02


def _band(source: str, band: Any, fs: float, n: int, segments: int) -> tuple[float, float, int]:
    """Validate a band (Hz) against the record; returns (f_lo, f_hi, samples per segment)."""
    try:
        f_lo, f_hi = (float(b) for b in band)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"band must be (f_low, f_high) in Hz; got {band!r}") from exc
    if not (0 < f_lo < f_hi) or not math.isfinite(f_hi):
        raise ParameterError(f"band must satisfy 0 < f_low < f_high; got {band!r}")
    if f_hi > 0.5 * fs:
        raise ParameterError(f"{source}: the band ends at {f_hi:g} Hz, above the Nyquist "
                             f"frequency {0.5 * fs:g} Hz of column 't'")
    nperseg = int(math.ceil(2.0 * fs / f_lo))  # resolution f_lo / 2 at least
    need = nperseg * (segments + 1) // 2      # half-overlapping segments
    nperseg = max(nperseg, 2 * n // (segments + 1))  # as fine as the record allows
    if n < need:
        raise ParameterError(f"{source}: {n} samples ({n / fs:.3g} s) are too few for the band "
                             f"{f_lo:g}-{f_hi:g} Hz: resolving {f_lo:g} Hz with {segments} "
                             f"averaged segments takes {need} samples ({need / fs:.3g} s)")
    return f_lo, f_hi, nperseg


# --------------------------------------------------------- frequency response
@dataclass(frozen=True, eq=False)
class FrequencyResponseEstimate:
    """A measured frequency response.

    Attributes
    ----------
    frequency : ndarray, shape (k,)
        Frequencies in Hz, inside the band.
    response : ndarray, shape (k,), complex
        Output over input, in the output's unit per N m.
    coherence : ndarray, shape (k,)
        Magnitude-squared coherence (0 .. 1): how much of the output the input explains.
    input, output, source : str
    """

    frequency: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    input: str
    output: str
    source: str

    @property
    def magnitude_db(self) -> np.ndarray:
        """20 log10 |G| in dB."""
        return 20.0 * np.log10(np.abs(self.response))


def frequency_response(
    experiment: Experiment,
    output: str,
    *,
    input: str = "tau1",
    band: tuple[float, float] = (1.0, 100.0),
    segments: int = 8,
) -> FrequencyResponseEstimate:
    """Welch/CSD estimate of the frequency response from a torque to a measured signal.

    Parameters
    ----------
    experiment : Experiment
    output : str
        A measured signal of the experiment.
    input : {"tau1", "tau2"}
        The torque.
    band : (float, float)
        Frequencies in Hz to return; the record must resolve the lower end with ``segments``
        half-overlapping averages, and the upper end must lie below the Nyquist frequency.
    segments : int
        Number of half-overlapping averaged segments (more: less noise, coarser resolution
        ``(segments + 1) / (2 T)`` Hz for a record of T s).

    Returns
    -------
    FrequencyResponseEstimate

    Raises
    ------
    ParameterError
        For an unknown signal, or a record too short (too few samples) for the band.
    """
    if input not in ("tau1", "tau2"):
        raise ParameterError(f"input must be 'tau1' or 'tau2'; got {input!r}")
    if output not in experiment.measurements:
        raise ParameterError(f"{experiment.source}: no measured column {output!r}; it has "
                             f"{', '.join(experiment.outputs)}")
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise ParameterError(f"segments must be an integer >= 1; got {segments!r}")
    fs = 1.0 / float(experiment.sample_time)
    u = experiment.tau[:, 0 if input == "tau1" else 1]
    y = experiment.measurements[output]
    f_lo, f_hi, nperseg = _band(experiment.source, band, fs, experiment.n_samples, segments)
    if not np.any(u - u.mean()):
        raise ParameterError(f"{experiment.source}: column {input!r} is constant; it excites "
                             "nothing")
    f, Puy = scipy.signal.csd(u, y, fs=fs, nperseg=nperseg, detrend="linear")
    _, Puu = scipy.signal.welch(u, fs=fs, nperseg=nperseg, detrend="linear")
    _, Pyy = scipy.signal.welch(y, fs=fs, nperseg=nperseg, detrend="linear")
    keep = (f >= f_lo) & (f <= f_hi) & (Puu > 0)
    G = Puy[keep] / Puu[keep]                                   # H1 = S_uy / S_uu
    coh = np.abs(Puy[keep]) ** 2 / (Puu[keep] * np.maximum(Pyy[keep], 1e-300))
    return FrequencyResponseEstimate(frequency=f[keep], response=G, coherence=np.clip(coh, 0, 1),
                                     input=input, output=output, source=experiment.source)


def frequency_experiment(
    experiment: Experiment,
    outputs: tuple[str, ...] | str | None = None,
    *,
    input: str | None = None,
    band: tuple[float, float] = (1.0, 100.0),
    segments: int = 8,
    min_coherence: float = 0.0,
) -> FrequencyExperiment:
    """Welch/CSD estimates of a time record's frequency responses, as calibration data.

    Parameters
    ----------
    experiment : Experiment
        An open-loop record (torque excitation), or a closed-loop record whose reference
        was the excitation (a random or multisine set-point sequence).
    outputs : str or tuple of str, optional
        Measured signals; all by default.
    input : {"tau1", "tau2", "phi_ref", "beta_ref"}, optional
        The excitation: by default the torque that varies most (open loop) or the reference
        that varies most (closed loop). A closed-loop record's responses are those of the
        loop from the reference; the torques are then outputs too.
    band : (float, float)
        Frequencies in Hz to keep (see :func:`frequency_response` for what the record must
        resolve).
    segments : int
        Number of half-overlapping averaged segments.
    min_coherence : float
        Drop frequencies where any channel's coherence is below this (0 .. 1).

    Returns
    -------
    FrequencyExperiment
        Of the sampled system (``sample_time`` of the record), at the record's pose, with
        the coherence per channel (it weights the fit).

    Raises
    ------
    ParameterError
        For a torque input of a closed-loop record: in closed loop both torques follow the
        sensor noise through the controller, so a torque-to-output ratio is neither the
        plant's response nor unbiased. Excite the reference (or add a torque excitation to
        the controller's command and fit the ``d1``/``d2`` response).
    """
    src = experiment.source
    outs = experiment.outputs if outputs is None else (
        (outputs,) if isinstance(outputs, str) else tuple(outputs))
    for o in outs:
        if o not in experiment.measurements:
            raise ParameterError(f"{src}: no measured column {o!r}; it has "
                                 f"{', '.join(experiment.outputs)}")
    if isinstance(segments, bool) or not isinstance(segments, int) or segments < 1:
        raise ParameterError(f"segments must be an integer >= 1; got {segments!r}")
    if not 0.0 <= float(min_coherence) < 1.0:
        raise ParameterError(f"min_coherence must be within 0 .. 1; got {min_coherence!r}")
    closed = experiment.closed_loop
    if closed:
        ref = experiment.reference_samples()[:, :2]
        inputs = {"phi_ref": ref[:, 0], "beta_ref": ref[:, 1]}
        signals = dict(experiment.measurements)
        signals.update(tau1=experiment.tau[:, 0], tau2=experiment.tau[:, 1])
        outs = outs + ("tau1", "tau2")
    else:
        inputs = {"tau1": experiment.tau[:, 0], "tau2": experiment.tau[:, 1]}
        signals = dict(experiment.measurements)
    if input is None:
        input = max(inputs, key=lambda k: float(np.std(inputs[k])))
    if input not in inputs:
        if closed and input in ("tau1", "tau2"):
            raise ParameterError(
                f"{src}: a closed-loop record gives the loop's response from its reference "
                "(input phi_ref or beta_ref), not a torque-to-output response: in closed loop "
                "the torques follow the sensor noise through the controller, and both move")
        raise ParameterError(f"input must be one of {', '.join(inputs)} for this record; got "
                             f"{input!r}")
    u = inputs[input]
    if not np.any(u - u.mean()):
        raise ParameterError(f"{src}: column {input!r} is constant; it excites nothing")
    fs = 1.0 / float(experiment.sample_time)
    f_lo, f_hi, nperseg = _band(src, band, fs, experiment.n_samples, segments)
    _, Puu = scipy.signal.welch(u, fs=fs, nperseg=nperseg, detrend="linear")
    resp, coh = {}, {}
    for o in outs:
        y = signals[o]
        f, Puy = scipy.signal.csd(u, y, fs=fs, nperseg=nperseg, detrend="linear")
        _, Pyy = scipy.signal.welch(y, fs=fs, nperseg=nperseg, detrend="linear")
        keep = (f >= f_lo) & (f <= f_hi) & (Puu > 0)
        resp[(o, input)] = Puy[keep] / Puu[keep]                      # H1 = S_uy / S_uu
        coh[(o, input)] = np.clip(np.abs(Puy[keep]) ** 2 / (
            Puu[keep] * np.maximum(Pyy[keep], 1e-300)), 0.0, 1.0)
    freq = f[keep]
    good = np.ones(freq.size, dtype=bool)
    for key in resp:
        good &= (coh[key] >= min_coherence) & (resp[key] != 0)
    if good.sum() < 3:
        raise ParameterError(f"{src}: fewer than 3 frequencies in {f_lo:g}-{f_hi:g} Hz have a "
                             f"coherence of {min_coherence:g} or more")
    rates = closed and bool(np.any(experiment.reference_samples()[:, 2:] != 0.0))
    return FrequencyExperiment(
        frequency=freq[good], responses={k: v[good] for k, v in resp.items()},
        coherence={k: v[good] for k, v in coh.items()}, pose=experiment.pose,
        sample_time=float(f"{float(experiment.sample_time):.12g}"),  # spacing of t, rounded
        controller=experiment.controller if closed else None, reference_rates=rates,
        source=src)


# ------------------------------------------------------------------ modes
@dataclass(frozen=True, eq=False)
class ModalEstimate:
    """Modes found in measured data, ascending in frequency.

    Attributes
    ----------
    frequencies : ndarray, shape (k,)
        Undamped natural frequencies in Hz.
    damping_ratios : ndarray, shape (k,)
    method : str
        ``"era"`` or ``"peaks"``.
    source : str
    pose : (float, float)
        (phi, beta) of the experiment in rad.
    info : dict
        ``singular_values`` of the ERA Hankel matrix, or the FRF used for peak picking.
    """

    frequencies: np.ndarray
    damping_ratios: np.ndarray
    method: str
    source: str
    pose: tuple[float, float]
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frequencies.size)


def measured_modes(
    experiment: Experiment,
    *,
    method: str = "era",
    outputs: tuple[str, ...] | None = None,
    input: str = "tau1",
    band: tuple[float, float] = (1.0, 100.0),
    order: int = 12,
    markov: int = 150,
    max_damping: float = 0.3,
) -> ModalEstimate:
    """Natural frequencies and damping ratios of the modes the data show.

    Parameters
    ----------
    experiment : Experiment
    method : {"era", "peaks"}
        ``"era"``: :func:`control.eigensys_realization` of ``order`` states on an impulse
        response. For a closed-loop set-point step that is the differenced response after the
        step (exact; the modes are the closed loop's). Otherwise Markov parameters from the
        input-output data (:func:`control.markov`, least squares) of the twice-differenced
        outputs, so the rigid modes leave no growing response; they assume the response has
        decayed within ``markov`` samples, so lightly damped modes need long records.
        ``"peaks"``: maxima of :func:`frequency_response` (first output) with half-power
        damping (open-loop modes).

        What a record gives: a short closed-loop set-point step shows the loop's dominant
        lightly damped mode (the others decay within a few tens of samples, below the
        encoder quantisation); an open-loop record of several seconds under a broadband
        torque gives the flexible modes up to the excitation's band, the higher ones with
        damping ratios biased high by the finite ``markov`` length.
    outputs : tuple of str, optional
        Measured signals to use; all by default.
    input : {"tau1", "tau2"}
    band : (float, float)
        Frequencies in Hz in which modes are kept.
    order : int or sequence of int
        ERA model order (twice the number of modes sought, plus spare states). Several
        orders make a stabilisation diagram (``info["stabilisation"]``: per order the modes
        found); then only the modes of the highest order that reappear at at least half of
        the others are kept, which removes noise and computational modes.
    markov : int
        Number of Markov parameters estimated (impulse-response length in samples).
    max_damping : float
        Modes with a larger damping ratio (computational or noise poles) are dropped.

    Returns
    -------
    ModalEstimate
    """
    outputs = experiment.outputs if outputs is None else tuple(outputs)
    for o in outputs:
        if o not in experiment.measurements:
            raise ParameterError(f"{experiment.source}: no measured column {o!r}")
    if input not in ("tau1", "tau2"):
        raise ParameterError(f"input must be 'tau1' or 'tau2'; got {input!r}")
    fs = 1.0 / float(experiment.sample_time)
    f_lo, f_hi, _ = _band(experiment.source, band, fs, experiment.n_samples, 1)
    if method == "peaks":
        frf = frequency_response(experiment, outputs[0], input=input, band=band, segments=4)
        freq, zeta = _peaks(frf)
        keep = zeta <= max_damping
        return ModalEstimate(freq[keep], zeta[keep], "peaks", experiment.source,
                             experiment.pose, {"frf": frf})
    if method != "era":
        raise ParameterError(f"method must be 'era' or 'peaks'; got {method!r}")
    n = experiment.n_samples
    Y = np.column_stack([experiment.measurements[o] for o in outputs])
    Y = Y / np.maximum(Y.std(axis=0), 1e-300)
    step = experiment.maneuver() if experiment.closed_loop else None
    if step is not None and step.start != step.end:
        # a set-point step: the differenced response after it is the loop's impulse response
        k0 = int(math.ceil(step.t_start / float(experiment.sample_time)))
        H = np.diff(Y[max(k0 - 1, 0):], axis=0).T[:, None, :]   # (outputs, 1 input, samples)
        loop = "closed"
    else:
        if not 4 <= markov < n // 2:
            raise ParameterError(f"{experiment.source}: markov must be from 4 to {n // 2 - 1} "
                                 f"(half the {n} samples); got {markov}")
        u = experiment.tau[:, 0 if input == "tau1" else 1]
        # (1 - z^-1)^2 cancels the rigid double integrators, so the impulse response decays
        Yd = np.diff(Y, n=2, axis=0)
        H = ct.markov(Yd.T, u[None, 2:], markov, dt=True)
        H = H.reshape(len(outputs), 1, -1) if np.ndim(H) != 3 else H
        loop = "open"
    half = (H.shape[-1] - 1) // 2  # eigensys_realization needs m + n < the length
    orders = [order] if isinstance(order, (int, np.integer)) else sorted(int(o) for o in order)
    if not orders or min(orders) < 2:
        raise ParameterError(f"order must be an integer >= 2 or a sequence of them; got {order!r}")
    if 2 * max(orders) > half:
        raise ParameterError(f"{experiment.source}: order {max(orders)} needs at least "
                             f"{4 * max(orders)} impulse-response samples; the record gives "
                             f"{H.shape[-1]}")
    diagram = []
    for n_states in orders:
        sysd, S = ct.eigensys_realization(H, n_states, m=half, n=half, dt=True)
        z = np.linalg.eigvals(np.asarray(sysd.A))
        s = np.log(z.astype(complex)) * fs
        keep = (s.imag > 0) & (np.abs(s) >= 2 * np.pi * f_lo) & (np.abs(s) <= 2 * np.pi * f_hi)
        s = s[keep]
        wn = np.abs(s)
        zeta = -s.real / wn
        good = (zeta > 0) & (zeta <= max_damping)
        idx = np.argsort(wn[good])
        diagram.append((n_states, wn[good][idx] / (2 * np.pi), zeta[good][idx]))
    freq, zeta = diagram[-1][1], diagram[-1][2]
    if len(orders) > 1:
        # stabilisation diagram: keep the modes of the highest order that reappear (within
        # FREQUENCY_TOLERANCE in frequency, DAMPING_TOLERANCE in damping) at at least half of
        # the lower orders; noise and computational modes move from order to order
        hits = np.zeros(freq.size, dtype=int)
        for _, f_o, z_o in diagram[:-1]:
            for k, (f, zz) in enumerate(zip(freq, zeta)):
                close = np.abs(f_o / f - 1) < FREQUENCY_TOLERANCE
                hits[k] += bool(np.any(close & (np.abs(z_o / zz - 1) < DAMPING_TOLERANCE)))
        stable = hits >= math.ceil((len(orders) - 1) / 2)
        freq, zeta = freq[stable], zeta[stable]
    return ModalEstimate(freq, zeta, "era", experiment.source, experiment.pose,
                         {"singular_values": np.asarray(S), "loop": loop,
                          "experiment": experiment, "stabilisation": diagram})


def _peaks(frf: FrequencyResponseEstimate) -> tuple[np.ndarray, np.ndarray]:
    mag = np.abs(frf.response)
    f = frf.frequency
    idx, _ = scipy.signal.find_peaks(np.log(mag), prominence=1.0)
    freq, zeta = [], []
    for i in idx:
        half = mag[i] / math.sqrt(2.0)
        lo = i
        while lo > 0 and mag[lo] > half:
            lo -= 1
        hi = i
        while hi < mag.size - 1 and mag[hi] > half:
            hi += 1
        if mag[lo] > half or mag[hi] > half:
            continue  # the half-power points are outside the band
        # linear interpolation of the half-power frequencies
        fa = f[lo] + (half - mag[lo]) * (f[lo + 1] - f[lo]) / (mag[lo + 1] - mag[lo])
        fb = f[hi - 1] + (half - mag[hi - 1]) * (f[hi] - f[hi - 1]) / (mag[hi] - mag[hi - 1])
        freq.append(f[i])
        zeta.append((fb - fa) / (2.0 * f[i]))   # half-power bandwidth = 2 zeta f_n
    return np.array(freq), np.array(zeta)


def mode_table(estimate: ModalEstimate, params: ArmParameters):
    """The measured modes beside the model's at the experiment's pose.

    The model's modes are the open-loop ones (joints free), or for an ERA estimate from a
    closed-loop step those of the model's loop with the experiment's controller.

    Parameters
    ----------
    estimate : ModalEstimate
    params : ArmParameters
        The model to compare with.

    Returns
    -------
    pandas.DataFrame
        One row per measured mode: ``measured_hz``, ``measured_damping``, the nearest model
        mode's ``model_hz``, ``model_damping`` and the frequency error ``error_percent``
        (model over measured, minus 1).
    """
    import pandas as pd

    arm = FlexibleArm(params)
    exp = estimate.info.get("experiment")
    if estimate.info.get("loop") == "closed" and exp is not None:
        z = np.linalg.eigvals(closed_loop_matrix(arm, exp))
        s = np.log(z.astype(complex)) / float(exp.sample_time)
        s = s[(s.imag > 0) & (np.abs(s) > 1e-2)]
        freq, zeta = np.abs(s) / (2 * np.pi), -s.real / np.abs(s)
    else:
        modes = system_modes(linearize(arm, *estimate.pose, outputs=("phi",)), drop_rigid=True)
        freq, zeta = modes.frequencies, modes.damping_ratios
    rows = []
    for f, z in zip(estimate.frequencies, estimate.damping_ratios):
        k = int(np.argmin(np.abs(freq - f)))
        rows.append({"measured_hz": f, "measured_damping": z, "model_hz": freq[k],
                     "model_damping": zeta[k], "error_percent": 100.0 * (freq[k] / f - 1.0)})
    return pd.DataFrame(rows, columns=["measured_hz", "measured_damping", "model_hz",
                                       "model_damping", "error_percent"])


# ------------------------------------------------ modal start of a calibration
def peak_frequencies(frf: FrequencyExperiment, *, prominence: float = 1.0) -> np.ndarray:
    r"""Frequencies in Hz of the resonance peaks a frequency response shows, ascending.

    The peaks of the mode indicator :math:`\sum_c |G_c|^2 / \operatorname{median}|G_c|^2`
    over the channels (each mode shows in it if it shows in any channel), with a prominence
    of at least ``prominence`` in its natural logarithm, located by a parabola through the
    three highest points in log-frequency.
    """
    G = frf.G
    mag2 = np.abs(G) ** 2
    mif = np.log(np.sum(mag2 / np.median(mag2, axis=0), axis=1))
    idx, _ = scipy.signal.find_peaks(mif, prominence=prominence)
    lf = np.log(frf.frequency)
    out = []
    for i in idx:
        if 0 < i < lf.size - 1:  # vertex of the parabola through (i-1, i, i+1)
            x, y = lf[i - 1:i + 2], mif[i - 1:i + 2]
            a = np.polyfit(x, y, 2)
            out.append(math.exp(-a[1] / (2 * a[0])) if a[0] < 0 else frf.frequency[i])
        else:
            out.append(frf.frequency[i])
    return np.array(out)


def model_peak_frequencies(params: ArmParameters, frf: FrequencyExperiment, *,
                           max_damping: float = 0.3) -> np.ndarray:
    """The model's natural frequencies in Hz that show as peaks in ``frf``, ascending.

    The flexible modes of the free arm at the pose for a plant response (torque inputs), or
    the modes of the loop with the record's controller (damping ratio below
    ``max_damping``) for a closed-loop one.
    """
    arm = FlexibleArm(params)
    if not frf.closed_loop:
        modes = system_modes(linearize(arm, *frf.pose, outputs=("phi",)), drop_rigid=True)
        return np.sort(modes.frequencies)
    sys = linearize(arm, *frf.pose, outputs=("phi",))
    A, B = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    fb = frf.controller.state_feedback(arm)  # type: ignore[union-attr]
    if fb is None:
        raise ParameterError(f"{frf.source}: the loop's modes need a static state-feedback "
                             "law (PD, LQR)")
    K = np.asarray(fb[0], dtype=float)
    if frf.controller.sample_time is None:  # type: ignore[union-attr]
        s = np.linalg.eigvals(A - B @ K)
    else:
        ts = float(frf.sample_time)
        Ad, Bd = zoh(A, B, ts)
        s = np.log(np.linalg.eigvals(Ad - Bd @ K).astype(complex)) / ts
    s = s[s.imag > 0]
    wn = np.abs(s)
    keep = -s.real / wn < max_damping
    return np.sort(wn[keep]) / (2 * np.pi)


def _frequency_records(experiments) -> list[FrequencyExperiment]:
    """The frequency responses a modal start can read: FRF records as they are, open-loop
    time records through a Welch estimate over what the record resolves."""
    out = []
    for e in experiments:
        if isinstance(e, FrequencyExperiment):
            out.append(e)
        elif not e.closed_loop:
            fs = 1.0 / float(e.sample_time)
            k = int(np.argmax(np.std(e.tau, axis=0)))
            nperseg = 2 * e.n_samples // 5                  # 4 half-overlapping segments
            f, Puu = scipy.signal.welch(e.tau[:, k], fs=fs, nperseg=nperseg)
            excited = f[(Puu > 1e-2 * Puu.max()) & (f > 0)]  # the excitation's band
            if excited.size < 3:
                continue
            band = (max(excited[0], 2.0 * fs / nperseg), min(excited[-1], 0.4 * fs))
            try:
                out.append(frequency_experiment(e, band=band, segments=4,
                                                input=("tau1", "tau2")[k]))
            except ParameterError:
                continue  # too short for the band: it gives no modes
    return out


def modal_start(experiments, apply, free: Sequence[int], lo: np.ndarray, hi: np.ndarray
                ) -> tuple[np.ndarray, dict[str, Any]]:
    """Log-factors that put the model's resonances on the measured ones (``calibrate``'s
    ``init="modes"``).

    For each frequency response (or open-loop time record, through Welch) the measured
    peaks (:func:`peak_frequencies`) are matched in order with the model's lowest modes that
    show in it (:func:`model_peak_frequencies`), and the parameters ``free`` (indices into
    the fit; damping and friction do not move frequencies) are fitted by least squares on the
    log-frequency ratios, within the bounds ``lo .. hi``. Matching in order assumes the peaks
    found are the lowest modes, as in a collocated response (a torque to its own joint's
    encoder), which shows every mode.

    Parameters
    ----------
    experiments : sequence of Experiment or FrequencyExperiment
    apply : callable
        ``apply(z) -> ArmParameters`` for log-factors ``z`` of every fitted parameter.
    free : sequence of int
        Which entries of ``z`` move.
    lo, hi : ndarray
        Bounds on ``z``.

    Returns
    -------
    z : ndarray
        Start log-factors (zero except the free entries).
    info : dict
        ``measured``, ``start``, ``matched``: per frequency record the measured peaks and the
        model's modes before and after, in Hz.
    """
    from scipy.optimize import least_squares

    records = _frequency_records(experiments)
    measured = [peak_frequencies(r) for r in records]
    if not any(m.size for m in measured):
        raise ParameterError("init='modes' needs a frequency response or an open-loop record "
                             "that shows at least one resonance peak")
    free = list(free)
    z0 = np.zeros(lo.size)

    def full(zs):
        z = z0.copy()
        z[free] = zs
        return z

    def model(z):
        return [model_peak_frequencies(apply(z), r) for r in records]

    def fun(zs):
        res = []
        for m, mod in zip(measured, model(full(zs))):
            k = min(m.size, mod.size)
            res.append(np.log(mod[:k] / m[:k]))
            res.append(np.full(m.size - k, 10.0))  # peaks beyond the model's modes
        return np.concatenate(res)

    start = model(z0)
    if not free:
        return z0, {"measured": measured, "start": start, "matched": start}
    sol = least_squares(fun, z0[free], bounds=(lo[free], hi[free]), method="trf",
                        diff_step=1e-3, max_nfev=50)
    z = full(sol.x)
    return z, {"measured": measured, "start": start, "matched": model(z)}


# -------------------------------------------------------------- excitation
@dataclass(frozen=True, eq=False)
class Excitation:
    """An excitation torque sequence and what the model predicts it does.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times in s.
    tau : ndarray, shape (N, 2)
        Torques (tau1, tau2) in N m.
    sample_time : float
    band : (float, float)
        Frequencies in Hz.
    kind : str
        ``"chirp"`` or ``"multisine"``.
    joint : int
        The joint driven (1 or 2).
    amplitude : float
        Peak torque in N m.
    pose : (float, float)
        (phi, beta) in rad at which the arm starts at rest.
    peak_deflection : float
        Largest link deflection (joint-2 or tip deflection) of the linear model in m.
    deflection_limit : float
        The bound it was scaled to, m.
    peak_rotation : (float, float)
        Largest rigid excursion of phi and of the joint-2 angle beta - phi in rad (open loop,
        the arm drifts; keep it small for a linear fit at the pose).
    """

    t: np.ndarray
    tau: np.ndarray
    sample_time: float
    band: tuple[float, float]
    kind: str
    joint: int
    amplitude: float
    pose: tuple[float, float]
    peak_deflection: float
    deflection_limit: float
    peak_rotation: tuple[float, float]

    @property
    def duration(self) -> float:
        """Length of the sequence in s."""
        return float(self.t.size * self.sample_time)

    @property
    def controller(self) -> OpenLoop:
        """The open-loop torque input that plays the sequence in :func:`flexctl.simulate`."""
        return OpenLoop(self.tau, sample_time=self.sample_time)

    @property
    def maneuver(self) -> Maneuver:
        """A reference resting at the pose (the replay reads none; it sets the start)."""
        return Maneuver(start=self.pose, end=self.pose, duration=0.0, profile="step")


def _unit_signal(kind: str, t: np.ndarray, band) -> np.ndarray:
    f_lo, f_hi = band
    T = t[-1] + (t[1] - t[0])
    if kind == "chirp":
        # logarithmic sweep with a raised-cosine fade in and out (no torque steps)
        u = scipy.signal.chirp(t, f0=f_lo, t1=t[-1], f1=f_hi, method="logarithmic", phi=-90)
        ramp = np.minimum(1.0, np.minimum(t, T - t) / (0.05 * T))
        u = u * 0.5 * (1 - np.cos(np.pi * ramp))
    elif kind == "multisine":
        df = 1.0 / T
        k = np.arange(max(1, math.ceil(f_lo / df)), math.floor(f_hi / df) + 1)
        if k.size < 2:
            raise ParameterError(f"the multisine band {f_lo:g}-{f_hi:g} Hz holds fewer than two "
                                 f"harmonics of 1/duration = {df:g} Hz; lengthen the duration")
        phases = -np.pi * k * (k - 1) / k.size  # Schroeder phases: a low crest factor
        u = np.sum(np.cos(2 * np.pi * np.outer(t, k * df) + phases), axis=1)
    else:
        raise ParameterError(f"kind must be 'chirp' or 'multisine'; got {kind!r}")
    return u / np.max(np.abs(u))


def design_excitation(
    arm: FlexibleArm,
    band: tuple[float, float],
    *,
    duration: float,
    sample_time: float = 1e-3,
    pose: tuple[float, float] = (0.0, 0.0),
    kind: str = "chirp",
    joint: int = 1,
    max_deflection: float | None = None,
) -> Excitation:
    """A chirp or multisine torque over a band, scaled to keep the deflections small.

    The linear model at ``pose`` (open loop, zero-order hold) predicts the joint-2 and tip
    deflections of the unit sequence; the amplitude makes the larger peak equal
    ``max_deflection``. Play it with ``simulate(arm, exc.controller, exc.maneuver,
    exc.duration, exc.sample_time)`` on the simulator, or send ``exc.tau`` to the drives.

    Parameters
    ----------
    arm : FlexibleArm
        The model (e.g. the start parameters of a calibration).
    band : (float, float)
        Frequencies in Hz; the upper end below 0.4 / sample_time.
    duration : float
        Length in s; at least two periods of the lowest frequency.
    sample_time : float
        Sample spacing in s.
    pose : (float, float)
        (phi, beta) in rad.
    kind : {"chirp", "multisine"}
        Logarithmic sweep (faded in and out) or Schroeder-phased multisine (harmonics of
        1 / duration in the band, periodic over the record).
    joint : {1, 2}
        Which motor is driven.
    max_deflection : float, optional
        Bound on the link deflections in m; default :data:`SMALL_DEFLECTION` times the shorter
        link.

    Returns
    -------
    Excitation

    Raises
    ------
    ParameterError
        For a band beyond the sample rate or a duration too short for it.

    Examples
    --------
    A 0.5 s chirp from 5 to 100 Hz on motor 1, sampled at 1 ms, scaled so the link
    deflections peak at the default 6 mm:

    >>> arm = flexctl.FlexibleArm(flexctl.ArmParameters(n_elements=(2, 2)))
    >>> exc = flexctl.design_excitation(arm, (5.0, 100.0), duration=0.5)
    >>> exc.kind, exc.tau.shape, f"{exc.amplitude:.4f} N m", f"{1e3 * exc.peak_deflection:.1f} mm"
    ('chirp', (500, 2), '0.0116 N m', '6.0 mm')
    >>> res = flexctl.simulate(arm, exc.controller, exc.maneuver, exc.duration, exc.sample_time)
    >>> res.success
    True
    """
    if not isinstance(arm, FlexibleArm):
        raise ParameterError(f"arm must be a FlexibleArm; got {type(arm).__name__}")
    ts = check_positive("sample_time", sample_time)
    duration = check_positive("duration", duration)
    if joint not in (1, 2):
        raise ParameterError(f"joint must be 1 or 2; got {joint!r}")
    try:
        f_lo, f_hi = (float(b) for b in band)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"band must be (f_low, f_high) in Hz; got {band!r}") from exc
    if not (0 < f_lo < f_hi) or not math.isfinite(f_hi):
        raise ParameterError(f"band must satisfy 0 < f_low < f_high; got {band!r}")
    if f_hi > 0.4 / ts:
        raise ParameterError(f"the band ends at {f_hi:g} Hz; at a sample time of {ts:g} s the "
                             f"excitation must stay below {0.4 / ts:g} Hz")
    n = int(round(duration / ts))
    if duration < 2.0 / f_lo or n < 8:
        raise ParameterError(f"a {duration:g} s record ({n} samples) is too short for the band "
                             f"from {f_lo:g} Hz: it needs at least {2.0 / f_lo:g} s")
    limit = (SMALL_DEFLECTION * min(arm.l1, arm.l2) if max_deflection is None
             else check_positive("max_deflection", max_deflection))
    t = np.arange(n) * ts
    u = _unit_signal(kind, t, (f_lo, f_hi))
    U = np.zeros((n, 2))
    U[:, joint - 1] = u
    outs = ("joint2_deflection", "tip_deflection", "phi", "theta2")
    sys = linearize(arm, *pose, outputs=outs)
    Ad, Bd = zoh(np.asarray(sys.A), np.asarray(sys.B), ts)
    Y = dlsim(f64(Ad), f64(Bd), f64(sys.C), f64(sys.D), f64(U))
    peak = float(np.max(np.abs(Y[:, :2])))
    if not np.isfinite(peak) or peak <= 0:
        raise DesignError("the model predicts no deflection from this excitation")
    amp = limit / peak
    rot = (float(np.max(np.abs(Y[:, 2] - Y[0, 2]))) * amp,
           float(np.max(np.abs(Y[:, 3] - Y[0, 3]))) * amp)
    return Excitation(t=t, tau=U * amp, sample_time=ts, band=(f_lo, f_hi), kind=kind,
                      joint=joint, amplitude=amp, pose=(float(pose[0]), float(pose[1])),
                      peak_deflection=limit, deflection_limit=limit, peak_rotation=rot)
