"""The documentation: the API reference builds from the docstrings with every reference
resolved (``mkdocs build --strict``), covers every public name, and the README's links
point at files that exist."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _public_names():
    src = (ROOT / "gearjax" / "__init__.py").read_text()
    return sorted(set(re.findall(r"^from \.[\w.]+ import (\w+) as \1\b", src, re.M)))


def test_api_reference_builds_strictly(tmp_path):
    """A broken cross-reference, a missing object or a dead link between pages is a warning,
    and --strict turns every warning into a failed build."""
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    page = (tmp_path / "site" / "api" / "sections" / "index.html").read_text()
    assert "classify" in page and "micro period p" in page  # rendered from the docstring


def test_api_reference_covers_every_public_name():
    text = "\n".join(p.read_text() for p in (ROOT / "docs" / "api").glob("*.md"))
    documented = set(re.findall(r"^::: gearjax\.(\w+)", text, re.M))
    missing = [n for n in _public_names() if n not in documented]
    assert not missing, f"public names without an API entry: {missing}"
    assert len(_public_names()) > 40
    for module in ("gearjax._core.pitch", "gearjax.presets", "gearjax.plot"):
        assert f"::: {module}" in text


def test_cli_page_lists_every_command():
    from gearjax._io import cli as _cli

    src = Path(_cli.__file__).read_text()
    commands = re.findall(r'sub\.add_parser\("(\w+)"', src)
    page = (ROOT / "docs" / "api" / "cli.md").read_text()
    assert commands and all(f"`gearjax {c}`" in page for c in commands)


def test_readme_links_exist():
    text = (ROOT / "README.md").read_text()
    links = [m for m in re.findall(r"\]\(([^)#\s]+)", text) if not m.startswith("http")]
    assert links
    missing = [m for m in links if not (ROOT / m).exists()]
    assert not missing, f"README links to missing files: {missing}"


@pytest.mark.slow
def test_readme_python_runs(tmp_path, monkeypatch):
    """Every ```python block of the README, in order in one namespace, as a new user pastes
    them (about 40 s)."""
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    assert len(blocks) >= 3
    ns = {}
    for i, block in enumerate(blocks):
        exec(compile(block, f"README python block {i}", "exec"), ns)
    assert ns["mo"].label[0] == "N-2"


def test_ci_runs_exactly_the_readme_test_commands():
    """`.ci/run` runs the README's test commands verbatim, the slow set included, so that
    every test runs somewhere."""
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```bash\n(.*?)```", readme, re.S)
    commands = [line.strip() for b in blocks for line in b.splitlines() if "pytest" in line]
    assert any("-m slow" in c for c in commands), commands
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if "pytest" in line and not line.lstrip().startswith("#")]
    assert ci == commands, (ci, commands)
