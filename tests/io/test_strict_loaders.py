"""Shaper, frequency-response and experiment files read strictly, with limits; fuzzed."""

import json

import numpy as np
import pytest

import flexctl as fc
from flexctl.errors import FlexctlError, GainsFileError, ParameterError
from flexctl.io import files
from flexctl.io.experiments import load_experiment, load_frequency_experiment
from flexctl.io.shapers import MAX_IMPULSES, load_shaper, save_shaper


@pytest.fixture(scope="module")
def shaper_doc(tmp_path_factory):
    path = tmp_path_factory.mktemp("s") / "zv.json"
    save_shaper(path, fc.shaper("zvd", 3.0, 0.02))
    return json.loads(path.read_text())


def _write(tmp_path, text, name="s.json"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ shapers
@pytest.mark.parametrize("text, match", [
    ('{"kind": "shaper", "kind": "shaper"}', "duplicate key 'kind'"),
    (None, "NaN"),
    ("true_version", "schema_version must be an integer; got True"),
    ("", "file is empty"),
    ('{"a": ', "truncated"),
])
def test_shaper_files_are_read_as_strictly_as_gains_files(tmp_path, shaper_doc, text, match):
    if text is None:
        text = json.dumps(shaper_doc).replace('"amplitudes": [', '"amplitudes": [NaN, ', 1)
    elif text == "true_version":
        text = json.dumps({**shaper_doc, "schema_version": True})
    path = _write(tmp_path, text)
    with pytest.raises(GainsFileError, match=match) as err:
        load_shaper(path)
    assert str(err.value).startswith(str(path)) or str(path) in str(err.value)


def test_a_shaper_with_too_many_impulses_is_refused_before_it_is_built(tmp_path, shaper_doc):
    doc = json.loads(json.dumps(shaper_doc))
    n = MAX_IMPULSES + 1
    doc["shaper"]["times"] = [k * 1e-3 for k in range(n)]
    doc["shaper"]["amplitudes"] = [1.0 / n] * n
    with pytest.raises(GainsFileError, match=f"{n} entries; at most {MAX_IMPULSES}"):
        load_shaper(_write(tmp_path, json.dumps(doc)))


def test_an_endless_file_is_refused_at_the_cap(tmp_path):
    path = _write(tmp_path, " " * 1001)
    with pytest.raises(ParameterError, match="larger than"):
        files.read_capped(path, 1000, "shaper file")
    with pytest.raises(GainsFileError, match="cannot read gains file /dev/zero|larger than"):
        files.read_capped("/dev/zero", 1 << 16, "gains file", GainsFileError)


# ------------------------------------------------------------- experiments
TS_HEAD = "t,tau1,tau2,phi,gamma\n"
ROWS = "0,0,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0\n"


@pytest.mark.parametrize("text, match", [
    ("t,tau1,tau2,phi,phi\n" + ROWS, "column 'phi' appears twice"),
    (TS_HEAD + "9,0,0,0,0,0\n" + ROWS, "line 2 has 6 fields, the header 5"),
    ("\ufeff" + TS_HEAD + ROWS, "byte-order mark"),
    (",".join(f"c{k}" for k in range(1001)) + "\n", "1001 columns; at most 1000"),
    (TS_HEAD + "0," * 40000 + "0\n", "line 2 has 80001 characters"),
    ("# only a comment\n", "no header line"),
])
def test_csv_files_are_checked_before_pandas_parses_them(tmp_path, text, match):
    path = _write(tmp_path, text, "lab.csv")
    with pytest.raises(ParameterError, match=match) as err:
        load_experiment(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


FRF_HEAD = "# pose = 0.1, 0.2\nf,phi_tau1_mag,phi_tau1_phase\n"


@pytest.mark.parametrize("rows, match", [
    ("1,-0.5,10\n2,0.4,20\n", r"negative magnitude \(-0.5\) at data row 1"),
    ("1,1e-320,10\n2,0.4,20\n", "magnitude 1e-320 at data row 1"),
    ("1,0.5,10\n2,inf,20\n", "NaN or non-numeric|missing"),
])
def test_frequency_responses_refuse_impossible_values(tmp_path, rows, match):
    path = _write(tmp_path, FRF_HEAD + rows, "frf.csv")
    with pytest.raises(ParameterError, match=match) as err:
        load_frequency_experiment(path)
    assert str(path) in str(err.value)


def test_frequency_response_pose_and_coherence_are_checked(tmp_path):
    path = _write(tmp_path, "# pose = 1e300, 0\nf,phi_tau1_re,phi_tau1_im\n1,0.5,0.1\n",
                  "frf.csv")
    with pytest.raises(ParameterError, match=r"setting 'pose' must be two angles within"):
        load_frequency_experiment(path)
    path = _write(tmp_path, "# pose = 0, 0\nf,phi_tau1_re,phi_tau1_im,phi_tau1_coh\n"
                  "1,0.5,0.1,1.5\n", "frf.csv")
    with pytest.raises(ParameterError, match=r"'phi_tau1_coh' is a coherence.*holds 1.5"):
        load_frequency_experiment(path)
    path = _write(tmp_path, "# pose = 0, 0\nf,phi_tau1_re,phi_tau1_im\n1,0.5,0.1\n", "frf.csv")
    with pytest.raises(ParameterError, match=r"pose \(0.5, 0.0\) disagrees"):
        load_frequency_experiment(path, pose=(np.float64(0.5), np.float64(0.0)))


# ------------------------------------------------------------------- fuzz
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.function_scoped_fixture])
_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3), max_leaves=8)


def _only_our_errors(call):
    try:
        call()
    except FlexctlError as exc:
        assert "\n" not in str(exc) and "np.float64(" not in str(exc), str(exc)


@_FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(
    ["schema_version", "kind", "shaper", "arm", "flexctl_version", "shaper.times",
     "shaper.amplitudes", "shaper.kind", "shaper.frequencies_hz", "shaper.damping",
     "shaper.vibration_tolerance", "shaper.metadata", "shaper.type", "shaper.bogus"]),
    _json_values), max_size=3), cut=st.integers(0, 400))
def test_fuzz_shaper_files_raise_only_flexctl_errors(tmp_path, shaper_doc, edits, cut):
    doc = json.loads(json.dumps(shaper_doc))
    for key, value in edits:
        if key.startswith("shaper.") and isinstance(doc.get("shaper"), dict):
            doc["shaper"][key[7:]] = value
        else:
            doc[key] = value
    text = json.dumps(doc)  # NaN and Infinity too, which the reader refuses
    path = _write(tmp_path, text[: len(text) - cut % max(len(text), 1)])
    _only_our_errors(lambda: load_shaper(path))


_cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.sampled_from(["", "x", "1e-320", "-1", "0", "1e308", '"', "#"]),
                   st.integers(-5, 5).map(str))
_frf_columns = st.sampled_from(["f", "phi_tau1_re", "phi_tau1_im", "phi_tau1_mag",
                                "phi_tau1_phase", "phi_tau1_coh", "tip_y_tau2_mag",
                                "tip_y_tau2_phase", "bogus", "phi_tau1_re"])


@_FUZZ
@given(columns=st.lists(_frf_columns, min_size=1, max_size=5),
       rows=st.lists(st.lists(_cells, min_size=1, max_size=6), max_size=5),
       pose=st.sampled_from(["0.1, 0.2", "nan, 0", "1e300, 0", "x", "0.1", ""]))
def test_fuzz_frequency_response_files_raise_only_flexctl_errors(tmp_path, columns, rows, pose):
    text = f"# pose = {pose}\n" + ",".join(columns) + "\n" + "".join(
        ",".join(r) + "\n" for r in rows)
    path = _write(tmp_path, text, "frf.csv")
    _only_our_errors(lambda: load_frequency_experiment(path))
