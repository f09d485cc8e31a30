"""The README and docs: short enough to read, every relative link resolves, and README's Results block is
what `artifact summarize` makes of the committed results."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from safenav_artifact.report.summary import README_END, README_START, glance, readme_block, write_readme_block

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def test_the_readme_is_read_in_minutes():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, len(lines)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    targets = [t for t in LINK.findall(page.read_text()) if not re.match(r"[a-z]+:", t) and not t.startswith("#")]
    missing = [t for t in targets if not (page.parent / t.split("#")[0]).exists()]
    assert not missing, f"{page.relative_to(ROOT)}: {missing}"


def test_the_readme_links_every_doc():
    readme = (ROOT / "README.md").read_text()
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"(docs/{page.name})" in readme, page.name


def test_the_results_block_is_what_summarize_writes_from_the_committed_results():
    block = readme_block(ROOT / "README.md")
    assert block is not None and block == glance(ROOT / "results"), (
        "README's Results block differs from the committed results: run `artifact summarize --readme README.md`")


def test_summarize_rewrites_only_the_block(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{README_START}\nold line\n{README_END}\nafter\n")
    assert write_readme_block(readme, ["- new"])
    assert readme.read_text() == f"# x\n\nbefore\n{README_START}\n- new\n{README_END}\nafter\n"
    plain = tmp_path / "OTHER.md"
    plain.write_text("no block\n")
    assert not write_readme_block(plain, ["- new"]) and plain.read_text() == "no block\n"


def test_reproducing_lists_the_verdicts_rules_as_the_code_orders_them():
    from safenav_artifact.verdict import TIERS

    text = (ROOT / "docs" / "reproducing.md").read_text()
    section = text.split("## How the verdict is decided\n", 1)[1].split("\n## ", 1)[0]
    items = re.findall(r"^\d+\. (.*(?:\n   .*)*)", section, flags=re.M)  # an item and its indented lines
    listed = [" ".join(line.strip() for line in item.split("\n")) for item in items]
    assert listed == [f"`{t.name}` ({t.verdict}): {t.condition}." for t in TIERS]
