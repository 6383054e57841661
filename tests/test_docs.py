"""The documentation's promises that a test can keep: an API entry for every public name,
and user-facing text without dates, scratch paths or references to files users do not have.
(The site itself is built strictly by ``mkdocs build --strict`` in .ci/run.)"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

import jaxmotion as jm

ROOT = Path(__file__).resolve().parents[1]
API = ROOT / "docs" / "api"
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
FORBIDDEN = [(DATE, "a date"), (re.compile(r"/tmp\b"), "a /tmp path"), (re.compile(r"\bNOTES\b"), "NOTES")]


def _api_entries() -> list[str]:
    return re.findall(r"^::: jaxmotion\.(\w+)\s*$", "\n".join(p.read_text() for p in sorted(API.glob("*.md"))), re.M)


def test_every_public_name_has_one_api_entry():
    entries = _api_entries()
    assert sorted(set(entries)) == sorted(entries), "an API entry appears twice"
    public = set(jm.__all__)
    assert public - set(entries) == set(), f"public names without an API entry: {sorted(public - set(entries))}"
    # entries name public objects only (plus the plot module)
    assert set(entries) - public <= {"plot"}


def test_all_lists_every_public_object_once():
    assert len(jm.__all__) == len(set(jm.__all__))
    exported = {n for n, v in vars(jm).items() if not n.startswith("_") and not inspect.ismodule(v)}
    assert exported == set(jm.__all__)


def _user_texts() -> list[Path]:
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    return [p for p in pages if "notebooks" not in p.parts]


@pytest.mark.parametrize("pattern, what", FORBIDDEN, ids=[w for _, w in FORBIDDEN])
def test_user_text_has_no(pattern, what):
    hits = []
    for page in _user_texts():
        for number, line in enumerate(page.read_text().splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{page.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
    assert not hits, f"{what} in the user documentation:\n" + "\n".join(hits)


@pytest.mark.parametrize("pattern, what", FORBIDDEN, ids=[w for _, w in FORBIDDEN])
def test_public_docstrings_have_no(pattern, what):
    hits = []
    for name in jm.__all__:
        obj = getattr(jm, name)
        docs = [inspect.getdoc(obj) or ""]
        if inspect.isclass(obj):
            docs += [inspect.getdoc(m) or "" for k, m in vars(obj).items() if not k.startswith("_")]
        hits += [name for d in docs if pattern.search(d)]
    assert not hits, f"{what} in the docstrings of {sorted(set(hits))}"


def test_readme_gives_the_commands_ci_runs():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    for command in re.findall(r"^(pip install -e .*|python -m pytest.*|mkdocs build.*)$", ci, re.M):
        assert command in readme, f".ci/run runs {command!r}, which the README does not give"


def test_plot_page_lists_the_plot_module_public_functions():
    from jaxmotion import plot

    page = (API / "plot.md").read_text()
    listed = re.findall(r"^\s+- (\w+)\s*$", page, re.M)
    assert sorted(listed) == sorted(plot.__all__)
    assert all(callable(getattr(plot, name)) for name in plot.__all__)


def test_every_notebook_in_the_site_keeps_its_figures():
    """The site renders the notebooks as stored (not executed again): each must hold its
    figures as outputs, and each must be in the navigation."""
    import json

    nav = (ROOT / "mkdocs.yml").read_text()
    notebooks = sorted((ROOT / "notebooks").glob("*.ipynb"))
    assert len(notebooks) == 7
    for path in notebooks:
        assert f"notebooks/{path.name}" in nav, path.name
        cells = json.loads(path.read_text())["cells"]
        images = sum("image/png" in out.get("data", {}) for c in cells for out in c.get("outputs", []))
        assert images >= 1, f"{path.name}: no figure among its stored outputs"
