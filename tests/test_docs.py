"""The documentation: the site builds with no broken reference, the scenario reference lists
every key the schema has, and the README stays a landing page with its two set-up commands."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from safetrack.config.reference import scenario_reference
from safetrack.config.schema import LidarSensingConfig, Scenario, WorldConfig

ROOT = Path(__file__).resolve().parents[1]


def test_the_scenario_reference_has_every_key():
    text = scenario_reference()
    for model in (Scenario, WorldConfig, LidarSensingConfig):
        for name, field in model.model_fields.items():
            if not field.exclude:
                assert f"| `{name}` |" in text, name
    # The field comments are the meanings: one written once, in the schema.
    assert "the speed bound v̄_o [m/s] the certificate is told" in text


def test_the_readme_is_a_landing_page_with_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    blocks = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    assert blocks[:2] == [
        "pip install . && safetrack run",
        'pip install -e ".[test]" && python -m pytest',
    ]
    ci = (ROOT / ".ci" / "run").read_text()
    assert blocks[1] in ci
    # Every docs page it links to exists.
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / target).exists(), target


def test_the_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra (mkdocs) is not installed")
    pytest.importorskip("mkdocstrings", reason="the docs extra (mkdocstrings) is not installed")
    pytest.importorskip("material", reason="the docs extra (mkdocs-material) is not installed")
    if shutil.which("mkdocs") is None:
        pytest.skip("mkdocs is not on PATH")
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    page = (tmp_path / "site" / "reference" / "scenario" / "index.html").read_text()
    assert "max_obstacle_speed" in page and "forget_after" in page
