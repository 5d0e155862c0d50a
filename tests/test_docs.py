"""The front door: the README is a short guide, its tables and the docs' are generated from their
sources and current, and every link leads somewhere."""
import re
import sys
from dataclasses import fields
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import docs_tables  # noqa: E402

from mideform.config import DeformConfig  # noqa: E402

DOC_FILES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("name", DOC_FILES)
def test_every_generated_table_is_current(name):
    text = (ROOT / name).read_text()
    assert text == docs_tables.updated(text), f"{name} has a stale table: run python scripts/docs_tables.py"


def test_the_option_tables_are_generated_from_the_config():
    text = (ROOT / "docs" / "options.md").read_text()
    blocks = {m.group(2): m.group(3) for m in docs_tables.BLOCK.finditer(text)}
    assert {"options", "presets"} <= set(blocks) and blocks["options"] == docs_tables.options()
    for f in fields(DeformConfig):  # every setting has its row, with its help
        assert f"| `--{f.name.replace('_', '-')}" in blocks["options"] and f.metadata["help"] in blocks["options"]
    assert "quality" in {m.group(2) for m in docs_tables.BLOCK.finditer((ROOT / "docs" / "quality.md").read_text())}


def test_a_stale_table_is_found_and_an_unknown_one_refused():
    options = (ROOT / "docs" / "options.md").read_text()
    stale = options.replace("| `--seed` |", "| `--sead` |", 1)
    assert stale != options and docs_tables.updated(stale) == options
    with pytest.raises(KeyError, match="unknown generated table 'nope'"):
        docs_tables.updated("<!-- generated: nope (python scripts/docs_tables.py) -->\nx\n<!-- end: nope -->")


def test_the_readme_is_a_short_guide_without_history():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 100  # one or two screens
    for pattern in (r"\bissue \d+", r"\bstage \d+", r"\btrial [A-Z]\b", r"\b20\d\d-\d\d-\d\d\b", r"\b[0-9a-f]{7,40}\b",
                    r"\bbefore (issue|stage)\b", r"not shipped"):
        assert not re.search(pattern, readme, re.I), pattern


@pytest.mark.parametrize("name", DOC_FILES + ["CHANGELOG.md"])
def test_every_relative_link_leads_to_a_file(name):
    path = ROOT / name
    for target in re.findall(r"\]\(([^)#]+)\)", path.read_text()):
        if "://" in target:
            continue
        assert (path.parent / target).exists(), f"{name} links to {target}, which is not there"


def test_the_changelog_has_dated_releases_and_one_line_entries():
    text = (ROOT / "CHANGELOG.md").read_text()
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - (\d{4}-\d\d-\d\d)$", text, re.M)
    assert [v for v, _ in releases][:2] == ["0.2.0", "0.1.0"]
    import mideform

    assert mideform.__version__ == releases[0][0]
    headings = set(re.findall(r"^### (.+)$", text, re.M))
    assert headings <= {"Added", "Changed", "Fixed", "Removed", "Deprecated", "Security"}
    assert "not shipped" not in text
    entries = [line for line in text.splitlines() if line.startswith("- ")]
    assert entries and not [line for line in text.splitlines() if line.startswith("  ")]  # no entry runs on
    assert text.count("## [Unreleased]") <= 1 and text.find("## [Unreleased]") <= text.find("## [0.2.0]")
