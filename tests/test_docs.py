"""The documentation as a front door: the README's size and set-up commands, links that resolve,
no development history on user-facing pages, and a site that builds with ``mkdocs build --strict``."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
MAX_README_LINES = 150
INSTALL_AND_RUN = "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && sdsef demo"
TEST_COMMAND = 'pip install -e ".[test]" && ruff format --check && ruff check && pyright && pytest'
HISTORY = re.compile(r"\b[Ss]ession \d+|\b[Ii]ssue \d+")
# [text](target) and ![alt](target); the target ends at the first space or closing parenthesis.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"(`+)(?!`).+?(?<!`)\1(?!`)", re.DOTALL)


def markdown_files() -> list[Path]:
    """README.md, the other top-level pages and every page under docs/."""
    top = [ROOT / name for name in ("README.md", "CHANGELOG.md", "CONTRIBUTING.md", "NOTES.md")]
    return [path for path in top if path.exists()] + sorted(DOCS.rglob("*.md"))


def user_facing_pages() -> list[Path]:
    """The pages a user reads: the README, the guide and the API reference."""
    return [README, *sorted((DOCS / "guide").rglob("*.md")), *sorted((DOCS / "reference").rglob("*.md"))]


def relative_links(text: str) -> list[str]:
    """The relative link targets of a markdown text, outside code blocks and code spans, without anchors."""
    prose = CODE_SPAN.sub("", FENCE.sub("", text))
    targets = []
    for target in LINK.findall(prose):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE) or target.startswith(("#", "/")):
            continue  # an address (https:, mailto:), an anchor on the same page, an absolute path
        targets.append(target.split("#", 1)[0])
    return targets


def test_readme_is_short_and_has_both_set_up_commands():
    text = README.read_text(encoding="utf-8")
    lines = text.count("\n") + (not text.endswith("\n"))
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines; at most {MAX_README_LINES}"
    assert INSTALL_AND_RUN in text, "README.md lost the install-and-run command"
    assert TEST_COMMAND in text, "README.md lost the test command"
    assert "pytest -m slow" in text, "README.md does not say how the slow suites run"


DOC_PATH = re.compile(r"(?<![\w/])docs/[\w/.-]+\.md")


def test_every_docs_page_the_code_names_exists():
    # Docstrings, help texts and error messages send users to docs/...: a moved page must take them along.
    missing = []
    for base in ("src", "tests", "benchmarks", "examples"):
        for path in sorted((ROOT / base).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            for line, row in enumerate(text.splitlines(), 1):
                missing += [
                    f"{path.relative_to(ROOT)}:{line}: {name}"
                    for name in DOC_PATH.findall(row)
                    if not (ROOT / name).is_file()
                ]
    assert missing == [], "pages named in the code that do not exist:\n" + "\n".join(missing)


def test_every_relative_link_points_at_a_file():
    broken = []
    for page in markdown_files():
        for target in relative_links(page.read_text(encoding="utf-8")):
            if target and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, "links to missing files:\n" + "\n".join(broken)


def test_link_finder_sees_links_and_skips_code():
    text = "[a](x.md#part) ![f](figures/f.png) [web](https://e.org) [here](#top)\n`[no](code.md)`\n```\n[no](block.md)\n```\n"
    assert relative_links(text) == ["x.md", "figures/f.png"]


def test_user_facing_pages_hold_no_development_history():
    found = []
    for page in user_facing_pages():
        for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            if match := HISTORY.search(line):
                found.append(f"{page.relative_to(ROOT)}:{number}: {match[0]!r}")
    assert not found, "history belongs in CHANGELOG.md:\n" + "\n".join(found)


@pytest.mark.slow
def test_the_site_builds_without_a_warning(tmp_path):
    missing = [name for name in ("mkdocs", "mkdocstrings", "mkdocstrings_handlers.python") if not _importable(name)]
    if missing:
        pytest.skip(f"the docs tools are not installed ({', '.join(missing)}): pip install -e '.[docs]'")
    site = tmp_path / "site"
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, f"mkdocs build --strict failed:\n{run.stdout}\n{run.stderr}"
    assert (site / "index.html").exists()
    assert (site / "reference" / "sdsef.runtime" / "index.html").exists()


def _importable(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # a parent package is missing
        return False
