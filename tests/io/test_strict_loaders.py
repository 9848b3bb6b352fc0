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
