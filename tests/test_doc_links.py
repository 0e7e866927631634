"""Relative links in the README and every page under docs/ point at files that exist.

Re-running a study renames its figures (their names carry a hash of the views), so a committed
page can keep a link to a figure that no longer exists; this test catches such a link.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Markdown links and images: ](target) with an optional "title"; targets with no spaces.
LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
# Every page under docs/, the committed study reports in docs/results/ included.
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def relative_targets(text: str) -> list[str]:
    """The link targets of a Markdown page that name local files (no URL, no bare anchor)."""
    targets = []
    for target in LINK.findall(text):
        if target.startswith(("#", "http://", "https://", "mailto:")):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def test_relative_targets_parses_links_and_skips_urls():
    text = "[a](docs/a.md) ![b](plots/b.png \"t\") [c](https://x.org) [d](#anchor) [e](f.md#sec)"
    assert relative_targets(text) == ["docs/a.md", "plots/b.png", "f.md"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_exists(page):
    missing = [t for t in relative_targets(page.read_text(encoding="utf-8")) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"
