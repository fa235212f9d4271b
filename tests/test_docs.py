"""The documentation: the site builds, the generated field reference is current, the README stays short and
for users, and the example controller runs as the docs say."""

import json
import re
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT, SCENARIOS


def test_the_field_reference_is_generated_from_the_declarations():
    from boomsim.reference import field_reference
    page = ROOT / "docs" / "reference" / "fields.md"
    assert page.read_text() == field_reference(), \
        "docs/reference/fields.md is stale: uv run python -m boomsim.reference > docs/reference/fields.md"


def test_every_declared_field_is_in_the_reference():
    """Every field a scenario accepts appears (the property tests' list of declared fields, and the gains)."""
    from controllers.arc import GAINS, MODES
    from test_properties import FIELDS
    page = (ROOT / "docs" / "reference" / "fields.md").read_text()
    for key, _, _ in FIELDS:
        assert f"| `{key.rsplit('.', 1)[1]}` |" in page, key
    for key in (*GAINS, *MODES):
        assert f"| `{key}` |" in page, key


@pytest.mark.slow
def test_the_site_builds_strict(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra (mkdocs, mkdocs-material) is not installed")
    mkdocs = shutil.which("mkdocs", path=str(__import__("pathlib").Path(sys.executable).parent))
    out = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                         capture_output=True, text=True, env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "site" / "reference" / "fields" / "index.html").is_file()


def test_the_readme_is_short_and_for_users():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert not re.search(r"\bissue \d+", text, re.I), "issue numbers belong in commit messages"
    assert "../shared" not in text
    for link in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (ROOT / link).exists(), link
    # the two set-up commands, as .ci/run runs the second
    assert "python -m pip install uv && uv run --locked --extra report boomsim compare scenarios/paper_boom_50lb.toml" in text
    assert "python -m pip install uv && uv run --locked --extra test pytest" in text
    assert "uv run --locked --extra test pytest" in (ROOT / ".ci" / "run").read_text()


def test_no_user_page_names_an_issue():
    for page in (ROOT / "docs").rglob("*.md"):
        assert not re.search(r"\bissue \d+", page.read_text(), re.I), page


def test_the_example_controller_runs_from_its_file(tmp_path, capsys, monkeypatch):
    """docs/examples/p_controller.py by file path, as docs/controllers.md shows it: it follows the paper's
    boom move within a few centimetres of stroke, and its folder is named by its `name`."""
    from boomsim.cli import main
    monkeypatch.chdir(ROOT)                                # the docs' commands run from the repository root
    ctl = "docs/examples/p_controller.py:ProportionalValves"
    code = main(["compare", str(SCENARIOS / "paper_boom_50lb.toml"), "--controllers", f"{ctl},pid",
                 "--out", str(tmp_path), "--quiet", "--no-recording", "--set", "run.duration=4.0"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "proportional" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["controller"] == "proportional"
    assert summary["joints"]["boom"]["max_abs_error_rad"] < 0.05            # measured 0.029 on the full cycle
    assert not (tmp_path / "proportional" / "recording.rrd").exists()        # --no-recording
    assert not (tmp_path / "proportional" / ".boomsim.lock").exists()        # a finished folder keeps no lock
