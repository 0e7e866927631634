"""Relative links in the README and every page under docs/ point at files and headings that exist.

Re-running a study renames its figures (their names carry a hash of the views), so a committed
page can keep a link to a figure that no longer exists; moving a section from one page to another
leaves links to its old anchor. These tests catch both.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Markdown links and images: ](target) with an optional "title"; targets with no spaces.
LINK = re.compile(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE = re.compile(r"^\s*(```|~~~)")
# Every page under docs/, the committed study reports in docs/results/ included.
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: The README is the five-minute page; results, benchmarks and study logs live under docs/.
README_MAX_LINES = 220


def relative_targets(text: str) -> list[str]:
    """The link targets of a Markdown page that name local files (no URL, no bare anchor)."""
    targets = []
    for target in LINK.findall(text):
        if target.startswith(("#", "http://", "https://", "mailto:")):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def heading_slug(heading: str) -> str:
    """GitHub's anchor of a heading: inline markup dropped, lower case, punctuation removed,
    spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = re.sub(r"[`*_]", "", text).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """The anchors of a page's headings (outside code fences); repeats get -1, -2, … as on GitHub."""
    seen: dict[str, int] = {}
    found = set()
    in_fence = False
    for line in text.splitlines():
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        match = None if in_fence else HEADING.match(line)
        if match:
            slug = heading_slug(match.group(2))
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            found.add(slug if count == 0 else f"{slug}-{count}")
    return found


def broken_anchors(page: Path) -> list[str]:
    """Links of ``page`` to ``file.md#anchor`` or ``#anchor`` whose heading does not exist."""
    broken = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if target.startswith(("http://", "https://", "mailto:")) or "#" not in target:
            continue
        path, anchor = target.split("#", 1)
        linked = page if not path else page.parent / path
        if linked.suffix != ".md" or not linked.exists():
            continue  # a missing file is test_every_relative_link_exists's to report
        if anchor not in anchors(linked.read_text(encoding="utf-8")):
            broken.append(target)
    return broken


def test_relative_targets_parses_links_and_skips_urls():
    text = "[a](docs/a.md) ![b](plots/b.png \"t\") [c](https://x.org) [d](#anchor) [e](f.md#sec)"
    assert relative_targets(text) == ["docs/a.md", "plots/b.png", "f.md"]


def test_heading_slugs_follow_github():
    assert heading_slug("Seen categories (paper Tables 2–3)") == "seen-categories-paper-tables-23"
    assert heading_slug("The `3d43d` command") == "the-3d43d-command"
    assert heading_slug("Differentiable rendering: what refinement adds") == "differentiable-rendering-what-refinement-adds"
    assert heading_slug("See [the docs](docs/x.md)") == "see-the-docs"
    text = "# A\n```bash\n# not a heading\n```\n## A\n### B b\n"
    assert anchors(text) == {"a", "a-1", "b-b"}


def test_broken_anchor_is_reported(tmp_path):
    (tmp_path / "a.md").write_text("# Title\n\n[ok](b.md#here) [bad](b.md#gone) [self](#title) [no](#none)\n")
    (tmp_path / "b.md").write_text("## Here\n")
    assert broken_anchors(tmp_path / "a.md") == ["b.md#gone", "#none"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_exists(page):
    missing = [t for t in relative_targets(page.read_text(encoding="utf-8")) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_anchor_exists(page):
    broken = broken_anchors(page)
    assert not broken, f"{page.relative_to(ROOT)} links to missing headings: {broken}"


def test_readme_stays_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines <= README_MAX_LINES, (
        f"README.md has {lines} lines (at most {README_MAX_LINES}): move results to docs/results.md "
        "and timings to docs/benchmarks.md")
