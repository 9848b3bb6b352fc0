"""Experiment records as CSV files: named columns, checked on load with the file and column named.

**Time series** (:func:`load_experiment`). Columns: ``t`` (s), ``tau1`` and ``tau2`` (N m,
the torques actually applied), optionally the controller's reference ``phi_ref``,
``beta_ref`` (rad) and ``dphi_ref``, ``dbeta_ref`` (rad/s), and one column per measured
signal named as in the output catalogue of :mod:`flexctl.model.linearization` (``phi``,
``gamma``, ``tip_y``, ``U1_3``, ...). A CSV written by ``flexctl simulate --csv`` (or
``SimulationResult.to_pandas().to_csv()``) loads as it is; choose the measured signals with
``outputs``.

**Frequency responses** (:func:`load_frequency_experiment`). Column ``f`` (Hz) and per
channel ``OUTPUT_INPUT_re`` and ``OUTPUT_INPUT_im`` (the complex response), or
``OUTPUT_INPUT_mag`` (linear, the output's unit per N m, or per rad for a reference input)
and ``OUTPUT_INPUT_phase`` (degrees), and optionally ``OUTPUT_INPUT_coh`` (coherence,
0 .. 1). ``INPUT`` is ``tau1`` or ``tau2`` (the plant's response), ``d1``, ``d2`` (a torque
added to the controller's command) or ``phi_ref``, ``beta_ref`` (the loop's reference); see
:mod:`flexctl.identify.frf`. For example ``tip_acceleration_tau1_mag``. Comment lines before
the header give the record's settings, ``key = value``::

    # pose = 0.3, 0.5          (phi, beta) in rad; required unless given on load
    # sample_time = 0.001      s, if the response is of the sampled system (optional)
    # reference_rates = false  for a reference input (optional)
    f,phi_tau1_re,phi_tau1_im,tip_acceleration_tau1_mag,tip_acceleration_tau1_phase
    2.0,-0.61,0.004,0.58,-3.1
    ...

:func:`load_any_experiment` reads either kind (a file with an ``f`` column and no ``t`` is a
frequency response).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..identify.calibration import REFERENCE_COLUMNS, Experiment
from ..identify.frf import FRF_INPUTS, FrequencyExperiment
from ..model.linearization import DERIVED_OUTPUTS
from ..sim.controllers import Controller
from ..sim.maneuver import MAX_ANGLE
from .files import DATA_MAX_BYTES, atomic_write_text, read_capped

__all__ = ["load_experiment", "save_experiment", "load_frequency_experiment",
           "save_frequency_experiment", "load_any_experiment", "REQUIRED_COLUMNS",
           "MAX_LINE_CHARS", "MAX_FIELDS"]

#: Longest line of an experiment file, in characters.
MAX_LINE_CHARS = 1 << 16
#: Most columns of an experiment file.
MAX_FIELDS = 1000
#: Largest |phi|, |beta| in rad of a pose setting (as of a maneuver's angles).
MAX_POSE = MAX_ANGLE
#: Smallest (and inverse of the largest) magnitude of a measured response: normal doubles
#: whose logarithm the fit compares.
_TINY = 1e-150
#: Columns every experiment file has.
REQUIRED_COLUMNS = ("t", "tau1", "tau2")
_JOINTS = ("phi", "beta", "dphi", "dbeta")
_FEM = re.compile(r"^d?U[12]_[1-9][0-9]*$")


def _is_output(name: str) -> bool:
    return name in DERIVED_OUTPUTS or name in _JOINTS or bool(_FEM.match(name))


def _text(path: Path) -> str:
    """The file's text, read within the caps (bytes, line length), UTF-8 without a BOM."""
    raw = read_capped(path, DATA_MAX_BYTES, "experiment file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"cannot read experiment file {path}: not UTF-8 text "
                             f"({exc.reason} at byte {exc.start})") from None
    if text.startswith("\ufeff"):  # as arm and gains files: plain UTF-8
        raise ParameterError(f"experiment file {path} starts with a UTF-8 byte-order mark; "
                             "save it as plain UTF-8")
    return text


def _check_fields(path: Path, text: str) -> list[str]:
    """The header's column names, stripped; every line within the caps, every row as wide."""
    import csv

    header: list[str] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        if len(line) > MAX_LINE_CHARS:
            raise ParameterError(f"{path}: line {number} has {len(line)} characters; at most "
                                 f"{MAX_LINE_CHARS}")
        body = line.split("#", 1)[0]
        if not body.strip():
            continue
        fields = next(csv.reader([body]))
        if header is None:
            if len(fields) > MAX_FIELDS:
                raise ParameterError(f"{path}: the header has {len(fields)} columns; at most "
                                     f"{MAX_FIELDS}")
            header = [f.strip() for f in fields]
            seen: set[str] = set()
            for name in header:
                if name in seen:
                    raise ParameterError(f"{path}: column {name!r} appears twice")
                seen.add(name)
        elif len(fields) != len(header):
            raise ParameterError(f"{path}: line {number} has {len(fields)} fields, the header "
                                 f"{len(header)}")
    if header is None:
        raise ParameterError(f"cannot read experiment file {path}: no header line")
    return header


def _read(path: Path):
    """The CSV as a DataFrame with stripped column names (comment lines skipped).

    Refused before pandas parses it: a file beyond :data:`DATA_MAX_BYTES`, a line
    beyond :data:`MAX_LINE_CHARS`, a header beyond :data:`MAX_FIELDS` columns or
    with a repeated name, a row with another number of fields than the header.
    """
    import io

    import pandas as pd

    text = _text(path)
    header = _check_fields(path, text)
    try:
        df = pd.read_csv(io.StringIO(text), comment="#", index_col=False, dtype=str,
                         keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        raise ParameterError(f"cannot read experiment file {path}: "
                             f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                             ) from None
    df.columns = header
    return df


def _numbers(path: Path, df, name: str) -> np.ndarray:
    import pandas as pd

    values = pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ParameterError(f"{path}: column {name!r} has {bad.size} missing, NaN or "
                             f"non-numeric sample(s), the first at data row {bad[0] + 1}")
    return values


def _without_units(columns: list[str]) -> dict[str, str]:
    """Column names with their SI unit appended (``t_s``, ``phi_rad``, ``tau1_Nm``, as
    ``flexctl simulate --csv`` writes them) -> the plain names, where the unit is the
    signal's own (:func:`flexctl.sim.results.signal_unit`)."""
    from ..sim.results import signal_unit

    out = {}
    for c in columns:
        for unit in ("rad_per_s", "m_per_s", "Nm", "rad", "m", "s"):
            base = c[: -len(unit) - 1]
            if c.endswith("_" + unit) and base:
                try:
                    if signal_unit(base) == unit:
                        out[c] = base
                        break
                except ParameterError:  # not a signal name: the column stays as it is
                    continue
    return out


def load_experiment(
    path: str | os.PathLike,
    *,
    outputs: Sequence[str] | None = None,
    controller: Controller | None = None,
    sample_time: float | None = None,
    pose: tuple[float, float] | None = None,
    initial_state: dict[str, float] | None = None,
) -> Experiment:
    """Read an :class:`~flexctl.identify.calibration.Experiment` from a CSV file.

    Parameters
    ----------
    path : str or path-like
        The CSV file (header row with the column names above).
    outputs : sequence of str, optional
        Measured columns to keep; by default every output column of the file.
    controller : Controller, optional
        The law that ran the arm when the file holds a closed-loop record (reference columns).
    sample_time : float, optional
        Sample time in s; checked against the ``t`` column.
    pose : (float, float), optional
        (phi, beta) in rad at ``t[0]`` if the measured columns do not give it.
    initial_state : mapping of str to float, optional
        States at ``t[0]`` other than rest at the pose (``dphi``, ``dU1_3``, ...); see
        :class:`~flexctl.identify.calibration.Experiment`. By default the arm starts at rest.

    Returns
    -------
    Experiment
        With ``source`` the file name.

    Raises
    ------
    ParameterError
        For an unreadable file, a missing, unknown or repeated column, NaN samples, a sample
        time that disagrees with ``t``, a file beyond the caps (``DATA_MAX_BYTES``, 128 MiB;
        :data:`MAX_LINE_CHARS` per line; :data:`MAX_FIELDS` columns) or a row of another
        width than the header; the message names the file and the column.
    """
    path = Path(path)
    df = _read(path)
    df = df.rename(columns=_without_units(list(df.columns)))
    cols = list(df.columns)
    for name in REQUIRED_COLUMNS:
        if name not in cols:
            raise ParameterError(f"{path}: no column {name!r}; an experiment file has columns t, "
                                 "tau1, tau2 and one per measured output")
    seen = set()
    for name in cols:
        if name in seen:
            raise ParameterError(f"{path}: column {name!r} appears twice")
        seen.add(name)
        if name not in REQUIRED_COLUMNS and name not in REFERENCE_COLUMNS and not _is_output(
                name):
            raise ParameterError(
                f"{path}: unknown column {name!r}; columns are t, tau1, tau2, the reference "
                f"({', '.join(REFERENCE_COLUMNS)}) and outputs named as in the catalogue "
                f"({', '.join(_JOINTS + DERIVED_OUTPUTS)}, U1_1, dU2_3, ...)")
    available = [c for c in cols if _is_output(c)]
    if outputs is None:
        chosen = available
    else:
        chosen = [outputs] if isinstance(outputs, str) else list(outputs)
        for name in chosen:
            if name not in available:
                raise ParameterError(f"{path}: no measured column {name!r}; the file has "
                                     f"{', '.join(available) or 'none'}")
    if not chosen:
        raise ParameterError(f"{path}: no measured column; name each one as in the output "
                             "catalogue (phi, gamma, tip_y, ...)")

    def col(name: str) -> np.ndarray:
        return _numbers(path, df, name)

    ref_cols = [c for c in REFERENCE_COLUMNS if c in cols]
    reference: Any = None
    if ref_cols:
        if ref_cols[:2] != ["phi_ref", "beta_ref"] or len(ref_cols) == 3:
            raise ParameterError(f"{path}: the reference needs columns phi_ref and beta_ref "
                                 "(and both rates or neither); got " + ", ".join(ref_cols))
        reference = np.column_stack([col(c) for c in ref_cols])
    return Experiment(t=col("t"), tau=np.column_stack((col("tau1"), col("tau2"))),
                      measurements={c: col(c) for c in chosen}, sample_time=sample_time,
                      pose=pose, controller=controller, reference=reference, source=str(path),
                      initial_state=initial_state)


def save_experiment(path: str | os.PathLike, experiment: Experiment) -> Path:
    """Write ``experiment`` as CSV (atomically), in the columns :func:`load_experiment` reads.

    The controller and the initial state are not stored: keep the gains file beside the data
    and give ``initial_state`` again on load.
    """
    import pandas as pd

    if not isinstance(experiment, Experiment):
        raise ParameterError(f"experiment must be an Experiment; got "
                             f"{type(experiment).__name__}")
    cols: dict[str, np.ndarray] = {"t": experiment.t, "tau1": experiment.tau[:, 0],
                                   "tau2": experiment.tau[:, 1]}
    if experiment.reference is not None:
        ref = experiment.reference_samples()
        cols.update({name: ref[:, k] for k, name in enumerate(REFERENCE_COLUMNS)})
    cols.update(experiment.measurements)
    text = pd.DataFrame(cols).to_csv(index=False, float_format="%.17g")
    return atomic_write_text(path, text)


# ------------------------------------------------------- frequency responses
_FRF_COLUMN = re.compile(r"^(?P<out>.+)_(?P<inp>" + "|".join(FRF_INPUTS)
                         + r")_(?P<part>re|im|mag|phase|coh)$")
_SETTINGS = ("pose", "sample_time", "reference_rates")


def _settings(path: Path) -> dict[str, str]:
    """``# key = value`` comment lines before the header."""
    out: dict[str, str] = {}
    try:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                if not line.startswith("#"):
                    break
                key, sep, value = line[1:].partition("=")
                key = key.strip()
                if sep and key in _SETTINGS:
                    out[key] = value.split("(")[0].strip()
    except (OSError, UnicodeDecodeError):
        pass  # _read reports it
    return out


def _setting_pose(path: Path, text: str) -> tuple[float, float]:
    try:
        phi, beta = (float(v) for v in text.replace(",", " ").split())
    except ValueError as exc:
        raise ParameterError(f"{path}: setting 'pose' must be two numbers (phi, beta in rad); "
                             f"got {text!r}") from exc
    if not (abs(phi) <= MAX_POSE and abs(beta) <= MAX_POSE):  # NaN fails too
        raise ParameterError(f"{path}: setting 'pose' must be two angles within +-{MAX_POSE:g} "
                             f"rad; got {phi!r}, {beta!r}")
    return phi, beta


def load_frequency_experiment(
    path: str | os.PathLike,
    *,
    controller: Controller | None = None,
    pose: tuple[float, float] | None = None,
    sample_time: float | None = None,
) -> FrequencyExperiment:
    """Read a :class:`~flexctl.identify.frf.FrequencyExperiment` from a CSV file.

    Parameters
    ----------
    path : str or path-like
        The CSV file (format in the module docstring).
    controller : Controller, optional
        The law that closed the loop, for closed-loop channels (inputs ``d1``, ``d2``,
        ``phi_ref``, ``beta_ref``).
    pose : (float, float), optional
        (phi, beta) in rad; by default the file's ``# pose =`` setting.
    sample_time : float, optional
        In s, if the response is of the sampled system; by default the file's setting (or
        the digital controller's).

    Returns
    -------
    FrequencyExperiment
        With ``source`` the file name.

    Raises
    ------
    ParameterError
        For an unreadable file, a missing, unknown or incomplete column, NaN values, a
        setting that disagrees with the arguments; the message names the file and the column.
    """
    path = Path(path)
    df = _read(path)
    settings = _settings(path)
    cols = list(df.columns)
    if "f" not in cols:
        raise ParameterError(f"{path}: no column 'f'; a frequency-response file has columns f "
                             "(Hz) and OUTPUT_INPUT_re/_im or _mag/_phase per channel")
    parts: dict[tuple[str, str], dict[str, str]] = {}
    seen = set()
    for name in cols:
        if name in seen:
            raise ParameterError(f"{path}: column {name!r} appears twice")
        seen.add(name)
        if name == "f":
            continue
        m = _FRF_COLUMN.match(name)
        if m is None or not _is_output(m["out"]) and m["out"] not in ("tau1", "tau2"):
            raise ParameterError(
                f"{path}: unknown column {name!r}; columns are f and OUTPUT_INPUT_PART with "
                f"OUTPUT from the output catalogue ({', '.join(_JOINTS + DERIVED_OUTPUTS)}, "
                f"U1_1, ...), INPUT one of {', '.join(FRF_INPUTS)} and PART re, im, mag, "
                "phase (degrees) or coh")
        parts.setdefault((m["out"], m["inp"]), {})[m["part"]] = name
    if not parts:
        raise ParameterError(f"{path}: no response column; name them OUTPUT_INPUT_re and "
                             "OUTPUT_INPUT_im, or OUTPUT_INPUT_mag and OUTPUT_INPUT_phase")
    responses, coherence = {}, {}
    for key, p in parts.items():
        stem = f"{key[0]}_{key[1]}"
        if {"re", "im"} <= p.keys() and not {"mag", "phase"} & p.keys():
            G = _numbers(path, df, p["re"]) + 1j * _numbers(path, df, p["im"])
        elif {"mag", "phase"} <= p.keys() and not {"re", "im"} & p.keys():
            mag = _numbers(path, df, p["mag"])
            neg = np.flatnonzero(mag < 0)
            if neg.size:
                raise ParameterError(f"{path}: column {p['mag']!r} has a negative magnitude "
                                     f"({float(mag[neg[0]])!r}) at data row {neg[0] + 1}; a "
                                     "magnitude is >= 0 (a sign belongs in the phase)")
            G = mag * np.exp(1j * np.deg2rad(_numbers(path, df, p["phase"])))
        else:
            have = ", ".join(p[k] for k in ("re", "im", "mag", "phase") if k in p) or "only coh"
            raise ParameterError(f"{path}: channel {stem!r} needs columns {stem}_re and "
                                 f"{stem}_im, or {stem}_mag and {stem}_phase; got {have}")
        col = p.get("mag", p.get("re"))
        bad = np.flatnonzero(G == 0)
        if bad.size:
            raise ParameterError(f"{path}: column {col!r} is a zero response at data row "
                                 f"{bad[0] + 1}; the fit compares logarithms")
        with np.errstate(over="ignore", invalid="ignore"):
            size = np.abs(G)
        bad = np.flatnonzero(~np.isfinite(size) | (size < _TINY) | (size > 1.0 / _TINY))
        if bad.size:
            raise ParameterError(f"{path}: channel {stem!r} has a response of magnitude "
                                 f"{float(size[bad[0]]):.3g} at data row {bad[0] + 1}, outside "
                                 f"[{_TINY:.3g}, {1.0 / _TINY:.3g}]: not a measured response")
        responses[key] = G
        if "coh" in p:
            coh = _numbers(path, df, p["coh"])
            bad = np.flatnonzero((coh < 0) | (coh > 1))
            if bad.size:
                raise ParameterError(f"{path}: column {p['coh']!r} is a coherence, from 0 to "
                                     f"1; data row {bad[0] + 1} holds {float(coh[bad[0]])!r}")
            coherence[key] = coh
    if pose is None:
        if "pose" not in settings:
            raise ParameterError(f"{path}: no pose; give pose=(phi, beta) or a '# pose = phi, "
                                 "beta' line before the header")
        pose = _setting_pose(path, settings["pose"])
    elif "pose" in settings:
        filed = _setting_pose(path, settings["pose"])
        given = tuple(float(v) for v in pose)
        if not np.allclose(filed, given, rtol=0, atol=1e-12):
            raise ParameterError(f"{path}: pose {given} disagrees with the file's "
                                 f"setting {filed}")
    if "sample_time" in settings:
        try:
            filed_ts = float(settings["sample_time"])
        except ValueError as exc:
            raise ParameterError(f"{path}: setting 'sample_time' must be a number in s; got "
                                 f"{settings['sample_time']!r}") from exc
        if sample_time is not None and abs(filed_ts - sample_time) > 1e-9 * filed_ts:
            raise ParameterError(f"{path}: sample time {sample_time:g} s disagrees with the "
                                 f"file's setting {filed_ts:g} s")
        sample_time = filed_ts
    rates = settings.get("reference_rates", "false").lower()
    if rates not in ("true", "false"):
        raise ParameterError(f"{path}: setting 'reference_rates' must be true or false; got "
                             f"{rates!r}")
    freq = _numbers(path, df, "f")
    bad = np.flatnonzero(np.diff(freq) <= 0)
    if freq.size and (freq[0] <= 0 or bad.size):
        row = 1 if freq[0] <= 0 else int(bad[0]) + 2
        raise ParameterError(f"{path}: column 'f' must be positive and increasing (Hz); data "
                             f"row {row} is not")
    return FrequencyExperiment(frequency=freq, responses=responses, coherence=coherence,
                               pose=pose, sample_time=sample_time, controller=controller,
                               reference_rates=rates == "true", source=str(path))


def save_frequency_experiment(path: str | os.PathLike, experiment: FrequencyExperiment) -> Path:
    """Write ``experiment`` as CSV (atomically): settings as comments, then ``f``, ``_re``,
    ``_im`` and ``_coh`` columns. The controller is not stored: keep its gains file beside it.
    """
    import pandas as pd

    if not isinstance(experiment, FrequencyExperiment):
        raise ParameterError(f"experiment must be a FrequencyExperiment; got "
                             f"{type(experiment).__name__}")
    cols: dict[str, np.ndarray] = {"f": experiment.frequency}
    for (out, inp), G in experiment.responses.items():
        cols[f"{out}_{inp}_re"], cols[f"{out}_{inp}_im"] = G.real, G.imag
        if (out, inp) in experiment.coherence:
            cols[f"{out}_{inp}_coh"] = experiment.coherence[(out, inp)]
    head = [f"# pose = {experiment.pose[0]!r}, {experiment.pose[1]!r}"]
    if experiment.sample_time is not None:
        head.append(f"# sample_time = {experiment.sample_time!r}")
    if experiment.reference_rates:
        head.append("# reference_rates = true")
    text = "\n".join(head) + "\n" + pd.DataFrame(cols).to_csv(index=False, float_format="%.17g")
    return atomic_write_text(path, text)


def load_any_experiment(path: str | os.PathLike, *, outputs: Sequence[str] | None = None,
                        controller: Controller | None = None, sample_time: float | None = None,
                        pose: tuple[float, float] | None = None,
                        initial_state: dict[str, float] | None = None,
                        ) -> Experiment | FrequencyExperiment:
    """A time-series or a frequency-response experiment, by the file's columns.

    A file with a column ``f`` and no ``t`` is a frequency response
    (:func:`load_frequency_experiment`; every channel it has is kept, ``outputs`` and
    ``initial_state`` apply to time series), any other a time series (:func:`load_experiment`).
    """
    path = Path(path)
    df = _read(path)
    if "f" in df.columns and "t" not in df.columns:
        return load_frequency_experiment(path, controller=controller, pose=pose,
                                         sample_time=sample_time)
    return load_experiment(path, outputs=outputs, controller=controller,
                           sample_time=sample_time, pose=pose, initial_state=initial_state)
