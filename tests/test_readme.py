"""The README and the pages it points to, as Python: what a newcomer copies must run."""

import re
from pathlib import Path

ROOT = Path(__file__).parent.parent
README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"
#: The README and the docs pages it moved its long sections into.
DOCUMENTATION = "\n".join([README, *(p.read_text() for p in sorted(DOCS.glob("*.md")))])


def test_quick_start_is_two_shell_lines_and_ci_runs_the_second():
    assert README.split("\n## ")[1].startswith("Quick start\n")  # the first section
    block = re.search(r"## Quick start\n\n```bash\n(.*?)```", README, re.S).group(1)
    lines = block.strip().splitlines()
    assert len(lines) == 2
    assert "flexctl demo" in lines[0] and "pytest" in lines[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert lines[1] in ci.splitlines()


def test_readme_is_short_and_its_links_resolve():
    assert README.count("\n") < 250
    for target in re.findall(r"\]\(((?:docs|notebooks)/[^)#]+)", README):
        assert (ROOT / target).exists(), target
    index = (DOCS / "index.md").read_text()
    for page in re.findall(r"\]\(docs/([^)#]+)\.md", README):  # every page is in the site
        assert page in index, page


def test_organisation_section_names_every_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("code_layout", DOCS / "code_layout.py")
    layout = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(layout)
    section = re.search(r"## How the code is organised\n\n(.*?)\n## ", README, re.S).group(1)
    assert section == layout.section(), "run python docs/code_layout.py and paste its output"
    package = ROOT / "flexctl"
    for folder in [package, *(package / s for s in layout.STAGES)]:
        for module in layout.modules(folder):
            assert f"`{module}`" in section, module
    stages = {p.name for p in package.iterdir() if (p / "__init__.py").exists()}
    assert stages == set(layout.STAGES)  # a new subpackage needs its line
    assert "undescribed" not in section


def test_organisation_check_fails_for_a_missing_module(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("code_layout", DOCS / "code_layout.py")
    layout = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(layout)
    (tmp_path / "model").mkdir()
    for name in ("__init__", "arm", "new_module"):
        (tmp_path / "model" / f"{name}.py").write_text("")
    assert layout.modules(tmp_path / "model") == ["arm", "new_module"]
    layout.PACKAGE = tmp_path
    layout.STAGES = {"model": "the arm"}
    assert "`new_module`" in layout.section()  # so the README's copy, without it, differs


def _run_python_block(code, tmp_path, monkeypatch):
    assert "n_elements=(4, 4)" in code
    code = code.replace("n_elements=(4, 4)", "n_elements=(2, 2)")  # same path, faster
    monkeypatch.chdir(tmp_path)
    env: dict = {}
    exec(compile(code, "README.md", "exec"), env)
    return env


def test_first_ten_minutes_python_runs(tmp_path, monkeypatch):
    code = re.search(r"## The first ten minutes\n\n.*?```python\n(.*?)```", README,
                     re.S).group(1)
    env = _run_python_block(code, tmp_path, monkeypatch)
    residual = env["cmp"].table["residual_tip_rms_m"]
    assert residual["LQR"] < residual["PD"]
    assert (tmp_path / "lqr.json").exists() and (tmp_path / "comparison.png").exists()
    assert (tmp_path / "firmware" / "flexctl_ctrl.h").exists()


def test_api_tour_runs(tmp_path, monkeypatch):
    page = (DOCS / "api_tour.md").read_text()
    code = re.search(r"# A short API tour\n\n```python\n(.*?)```", page, re.S).group(1)
    code = code.replace("np.linspace(0.0, 0.02, 16)", "np.linspace(0.0, 0.02, 2)")
    env = _run_python_block(code, tmp_path, monkeypatch)
    table = env["cmp"].table
    assert list(table.index) == ["PD", "LQR", "LQG"]
    residual = table["residual_tip_rms_m"]
    assert residual["LQR"] < residual["PD"]
    assert (tmp_path / "lqr.json").exists() and len(env["runs"]) == 2


def test_stability_numbers_of_the_command_line_section(capsys):
    """The verdicts the command-line page quotes, recomputed by the commands it names."""
    import json

    from flexctl.cli import main

    text = " ".join(DOCUMENTATION.split())
    assert main(["design", "pd", "--json"]) == 0
    pd = json.loads(capsys.readouterr().out)["stability"]
    assert pd["stable"] is False
    f, z = pd["least_damped"]["frequency_hz"], pd["least_damped"]["damping"]
    assert f"a mode at {f:.1f} Hz grows at {-z * 2 * 3.141592653589793 * f:.3g} 1/s" in text
    assert main(["design", "lqg", "--preset", "textbook", "--json"]) == 0
    lqg = json.loads(capsys.readouterr().out)["stability"]
    pk = lqg["sensitivity_peak"]
    assert lqg["stable"] is True
    assert (f"input sensitivity peak is {pk['value']:.3g} at {pk['frequency_hz']:.1f} Hz "
            f"(disk margin {lqg['disk_margin']:.3g})") in text
    alias = next(w for w in lqg["warnings"] if "Nyquist" in w)
    assert "321.3 Hz -> 178.7 Hz, 324.9 Hz -> 175.1 Hz" in alias
    assert any(w.startswith("weakly observable from (phi, gamma): the flexible mode(s) 186.2 Hz")
               for w in lqg["warnings"])
    assert "an estimator pole at 186.2 Hz is lightly damped" in " ".join(lqg["warnings"])
    import flexctl

    arm = flexctl.FlexibleArm()
    lqr = flexctl.analyze(arm, flexctl.design_lqr(arm, pose=(0.768, 0.384)))
    assert f"the LQR's peak is {lqr.sensitivity_peak().value:.3f}" in text


def test_stale_statements_stay_fixed():
    text = " ".join(DOCUMENTATION.split())
    assert "schema version 1)" not in text and "`1`; other versions are refused" not in text
    assert "about a minute per update" not in text
    assert "The notebooks add a structural damping" not in text
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):  # every notebook is listed
        assert f"`{nb.stem}`" in text, nb.stem
