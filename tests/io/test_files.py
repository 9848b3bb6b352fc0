import json
import os

import pytest

from flexctl import ArmParameters, ParameterError
from flexctl.errors import FileWriteError
from flexctl.io.files import atomic_write_folder, atomic_write_text, load_arm_parameters


def test_json_and_toml_arm_files(tmp_path):
    p = ArmParameters(n_elements=(3, 5), payload_mass=0.01)
    (tmp_path / "arm.json").write_text(json.dumps(p.to_dict()))
    assert load_arm_parameters(tmp_path / "arm.json") == p
    (tmp_path / "arm.toml").write_text("n_elements = [3, 5]\npayload_mass = 0.01\n")
    assert load_arm_parameters(tmp_path / "arm.toml") == p
    (tmp_path / "gains.json").write_text(json.dumps({"kind": "pd", "arm": p.to_dict()}))
    assert load_arm_parameters(tmp_path / "gains.json") == p


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("a.json", "{not json", "is not valid JSON"),
        ("a.toml", "length = = 3", "is not valid TOML"),
        ("a.json", '{"length": [0.3, -1]}', r"length\[link 2\] must be > 0"),
        ("a.json", '{"magnetic_field": 1.0}', "unknown arm parameter"),
        ("a.json", "[1, 2]", "must be a mapping"),
        ("a.json", '{"hub_inertia": 0}', r"hub_inertia \(J1\) must be > 0"),
    ],
)
def test_bad_arm_files_are_refused_with_the_file_named(tmp_path, name, text, match):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ParameterError, match=match) as info:
        load_arm_parameters(path)
    assert name in str(info.value)


def test_missing_arm_file(tmp_path):
    with pytest.raises(ParameterError, match="cannot read arm file"):
        load_arm_parameters(tmp_path / "nope.json")


def test_atomic_write_leaves_old_file_on_error(tmp_path):
    target = tmp_path / "out.json"
    atomic_write_text(target, "old")

    with pytest.raises(TypeError):
        atomic_write_text(target, 12345)  # not text: fails inside the write
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_written_files_get_the_usual_mode_and_missing_folders_are_named(tmp_path):
    import os

    umask = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "a.json", "{}")
    finally:
        os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o644
    with pytest.raises(ParameterError, match="folder .*nope does not exist"):
        atomic_write_text(tmp_path / "nope" / "a.json", "{}")


def test_endless_sources_are_cut_off_at_the_cap(capsys):
    from flexctl.cli import main

    for argv in (["modes", "--arm", "/dev/zero"],
                 ["simulate", "--gains", "/dev/zero"],
                 ["simulate", "--elements", "2", "--shaper", "/dev/zero"]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "/dev/zero is larger than" in err, err


def test_a_pair_replaced_without_hard_links_still_rolls_back(tmp_path, monkeypatch):
    from flexctl.errors import FileWriteError
    from flexctl.io import files

    a, b = tmp_path / "x.h", tmp_path / "x.c"
    files.atomic_write_texts({a: "old h", b: "old c"})
    real_replace, calls = os.replace, []

    def no_link(src, dst):
        raise OSError(1, "Operation not permitted")

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(files.os, "link", no_link)
    monkeypatch.setattr(files.os, "replace", second_fails)
    with pytest.raises(FileWriteError, match="x.c: No space left"):
        files.atomic_write_texts({a: "new h", b: "new c"})
    monkeypatch.undo()
    assert (a.read_text(), b.read_text()) == ("old h", "old c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.c", "x.h"]
    files.atomic_write_texts({a: "new h", b: "new c"})
    assert (a.read_text(), b.read_text()) == ("new h", "new c")


def test_a_folder_is_written_whole_or_not_at_all(tmp_path):
    def fill(text):
        def write(tmp):
            (tmp / "sub").mkdir()
            (tmp / "a.c").write_text(text)
            (tmp / "sub" / "b.c").write_text(text)
            if text == "fail":
                raise RuntimeError("midway")
            return len(text)
        return write

    dest = tmp_path / "code"
    assert atomic_write_folder(dest, fill("one")) == 3
    assert (dest / "sub" / "b.c").read_text() == "one"
    with pytest.raises(FileWriteError, match="it exists"):
        atomic_write_folder(dest, fill("two"))
    with pytest.raises(RuntimeError, match="midway"):
        atomic_write_folder(dest, fill("fail"), overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["code"]  # no temporary left
    assert (dest / "a.c").read_text() == "one"
    atomic_write_folder(dest, fill("two"), overwrite=True)
    assert (dest / "a.c").read_text() == "two" and sorted(p.name for p in tmp_path.iterdir()) \
        == ["code"]
    with pytest.raises(FileWriteError, match="does not exist"):
        atomic_write_folder(tmp_path / "none" / "code", fill("x"))
