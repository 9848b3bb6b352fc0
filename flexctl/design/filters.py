r"""Measurement filters on named signals, composable in series with any linear law.

:func:`lowpass` and :func:`notch` build a ``control.StateSpace`` that filters each of the
named signals the same way (one SISO filter per signal, inputs and outputs carry the
signal's name), continuous or discretised at a sample time. :func:`in_series` puts such
a filter in front of a law in :class:`~flexctl.LTIController` form: the law then reads the
filtered signals, and the result is again one law, so it simulates compiled, is analysed,
saved and exported to C like any other.

The notch is the standard second-order band-stop

.. math::

    N(s) = \frac{s^2 + 2 d \zeta \omega_n s + \omega_n^2}{s^2 + 2 \zeta \omega_n s + \omega_n^2},
    \qquad \zeta = \frac{w}{2 f}, \quad d = 10^{-\mathrm{depth}/20},

with ``depth`` in dB at the centre frequency ``f`` and ``w`` the -3 dB width in Hz; the
low-pass a Butterworth of the given order. Sampled filters use the Tustin transform
prewarped at the filter's frequency, so the notch sits exactly at ``f``.
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np
import scipy.signal

from ..errors import ParameterError
from ..model.parameters import check_positive
from .lti import TORQUES, LTIController

__all__ = ["lowpass", "notch", "in_series", "FILTERED"]

#: The signals filtered by default: the two hub encoders.
FILTERED = ("phi", "gamma")


def _diagonal(num, den, signals: Sequence[str], sample_time: float | None, f_warp: float,
              name: str) -> ct.StateSpace:
    signals = tuple(signals)
    if not signals or not all(isinstance(s, str) and s for s in signals):
        raise ParameterError(f"signals must be a non-empty sequence of signal names; got "
                             f"{signals!r}")
    A, B, C, D = scipy.signal.tf2ss(num, den)
    siso = ct.ss(A, B, C, D)
    if sample_time is not None:
        T = check_positive("sample_time", sample_time)
        if f_warp >= 0.5 / T:
            raise ParameterError(f"{name}: {f_warp:g} Hz is at or above the Nyquist frequency "
                                 f"{0.5 / T:g} Hz of the {T:g} s sample time")
        siso = ct.c2d(siso, T, method="tustin", prewarp_frequency=2 * np.pi * f_warp)
    k = siso.nstates
    m = len(signals)
    Ab, Bb, Cb, Db = (np.kron(np.eye(m), np.asarray(M, dtype=float)) for M in
                      (siso.A, siso.B, siso.C, siso.D))
    states = [f"{name}_{s}_{i + 1}" for s in signals for i in range(k)]
    return ct.ss(Ab, Bb, Cb, Db, dt=0 if sample_time is None else sample_time,
                 inputs=list(signals), outputs=list(signals), states=states, name=name)


def lowpass(frequency: float, order: int = 2, *, signals: Sequence[str] = FILTERED,
            sample_time: float | None = None) -> ct.StateSpace:
    """A Butterworth low-pass on each named signal.

    Parameters
    ----------
    frequency : float
        Cut-off (-3 dB) in Hz.
    order : int
        Filter order per signal (1 to 8).
    signals : sequence of str
        Names filtered (inputs and outputs of the filter).
    sample_time : float, optional
        Discretise (Tustin, prewarped at the cut-off) at this sample time in s.

    Returns
    -------
    control.StateSpace
        Unit DC gain, ``order * len(signals)`` states.

    Examples
    --------
    >>> import flexctl
    >>> f = flexctl.lowpass(80.0, 2, sample_time=1e-3)
    >>> f.input_labels, f.nstates
    (['phi', 'gamma'], 4)
    """
    f = check_positive("frequency", frequency)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 8:
        raise ParameterError(f"order must be an integer in [1, 8]; got {order!r}")
    num, den = scipy.signal.butter(int(order), 2 * np.pi * f, analog=True)
    return _diagonal(num, den, signals, sample_time, f, "lowpass")


def notch(frequency: float, depth: float = 20.0, width: float | None = None, *,
          signals: Sequence[str] = FILTERED, sample_time: float | None = None) -> ct.StateSpace:
    """A second-order notch (band-stop) on each named signal.

    Parameters
    ----------
    frequency : float
        Centre frequency in Hz.
    depth : float
        Attenuation at the centre in dB (> 0).
    width : float, optional
        Width of the stop band in Hz (between the -3 dB points of the undamped notch);
        ``frequency / 5`` by default.
    signals : sequence of str
        Names filtered.
    sample_time : float, optional
        Discretise (Tustin, prewarped at the centre) at this sample time in s.

    Returns
    -------
    control.StateSpace
        Unit gain far from ``frequency``, ``2 * len(signals)`` states.
    """
    f = check_positive("frequency", frequency)
    depth = check_positive("depth", depth)
    w = f / 5.0 if width is None else check_positive("width", width)
    wn, zeta = 2 * np.pi * f, w / (2 * f)
    d = 10.0 ** (-depth / 20.0)
    return _diagonal([1.0, 2 * d * zeta * wn, wn**2], [1.0, 2 * zeta * wn, wn**2], signals,
                     sample_time, f, "notch")


def in_series(filt: ct.StateSpace, law: LTIController | object) -> LTIController:
    r"""The law reading its measured signals through a filter: one :class:`LTIController`.

    With the filter ``x_f^+ = A_f x_f + B_f y``, ``y_f = C_f x_f + D_f y`` on some of the
    law's measured signals (by name; others pass unfiltered) and the law on ``y_f``, the
    result has the state ``(x_f, xi)``.

    Parameters
    ----------
    filt : control.StateSpace
        Inputs and outputs named alike (:func:`lowpass`, :func:`notch`, or a product of
        them with ``control.series``); the same sample time as the law.
    law : LTIController or a controller with ``lti()``
        The law, e.g. :meth:`flexctl.LQGController.lti`.

    Returns
    -------
    LTIController
    """
    if not isinstance(law, LTIController):
        to_lti = getattr(law, "lti", None)
        if not callable(to_lti):
            raise ParameterError(f"law must be an LTIController or have lti(); got "
                                 f"{type(law).__name__}")
        law = to_lti()
    if not isinstance(filt, ct.StateSpace):
        raise ParameterError(f"filt must be a control.StateSpace; got {type(filt).__name__}")
    fin, fout = tuple(filt.input_labels), tuple(filt.output_labels)
    if fin != fout:
        raise ParameterError(f"a filter's outputs must be its inputs, named alike; got inputs "
                             f"{fin}, outputs {fout}")
    missing = [s for s in fin if s not in law.measured]
    if missing:
        raise ParameterError(f"the filter reads {', '.join(missing)}, which the law does not "
                             f"measure ({', '.join(law.measured)})")
    fdt = None if filt.dt in (0, None) else float(filt.dt)
    if (fdt is None) != (law.sample_time is None) or (
            fdt is not None and not np.isclose(fdt, law.sample_time, rtol=1e-12, atol=0)):
        raise ParameterError(f"the filter's sample time {fdt} s differs from the law's "
                             f"{law.sample_time} s")
    Af, Bf, Cf, Df = (np.asarray(M, dtype=float) for M in (filt.A, filt.B, filt.C, filt.D))
    A, B, C, D = law.matrices
    ins = law.inputs
    nf, k, nv = Af.shape[0], A.shape[0], len(ins)
    # the law's input vector v, with its filtered entries y_f = Cf xf + Df y_sel
    sel = np.zeros((len(fin), nv))  # y_sel = sel v
    for i, s in enumerate(fin):
        sel[i, ins.index(s)] = 1.0
    put = np.eye(nv) - sel.T @ sel  # the unfiltered entries of v kept
    Vx = sel.T @ Cf                  # v_law = Vx xf + Vv v
    Vv = put + sel.T @ Df @ sel
    As = np.block([[Af, np.zeros((nf, k))], [B @ Vx, A]])
    Bs = np.vstack((Bf @ sel, B @ Vv))
    Cs = np.hstack((D @ Vx, C))
    Ds = D @ Vv
    if np.any(Ds[:, [i for i, s in enumerate(ins) if s in TORQUES]]):  # pragma: no cover
        raise ParameterError("the filtered law would feed the applied torque through")
    states = list(filt.state_labels) + [f"xi_{i + 1}" for i in range(k)]
    sys = ct.ss(As, Bs, Cs, Ds, dt=0 if fdt is None else fdt, inputs=list(ins),
                outputs=list(TORQUES), states=states)
    # the filter starts at rest at the first reading: its state is the DC steady state
    X0 = np.zeros((nf + k, len(law.measured)))
    X0[nf:] = law.initial_map
    Iy = np.zeros((len(fin), len(law.measured)))
    for i, s in enumerate(fin):
        Iy[i, law.measured.index(s)] = 1.0
    M = (np.eye(nf) - Af) if fdt is not None else -Af
    X0[:nf] = np.linalg.solve(M, Bf @ Iy)  # x_f = A_f x_f + B_f y: at rest at the first reading
    return LTIController(sys, y0=law.y0, r0=law.r0, u0=law.u0, torque_limit=law.torque_limit,
                         sensors=law.sensors, pose=law.pose,
                         name=f"{filt.name or 'filter'}+{law.name}", initial_map=X0)
