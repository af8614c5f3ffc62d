"""Every link and picture in README.md and docs/ points at something that exists.

Pages get split and headings renamed (docs/real-footage.md became a guide and a lab notebook);
a link into a section that moved fails quietly in a browser. This reads each relative link
``[text](path#anchor)`` and picture ``![alt](path)``, and checks the file exists and, where an
anchor is given, that the page has a heading whose GitHub slug it is (or an ``<a id>``).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The page's heading slugs and its explicit ``<a id="...">`` anchors."""
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    headings = {slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}
    return headings | set(re.findall(r'<a id="([^"]+)">', text))


def links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    return [m.group(1) for m in LINK.finditer(text)]


def test_slug_follows_github():
    assert slug("What still fails, and why") == "what-still-fails-and-why"
    assert slug("Several views: what each camera adds") == "several-views-what-each-camera-adds"
    assert slug("Following the torso: `--root-flow-moving-px`") == (
        "following-the-torso---root-flow-moving-px"
    )


def test_the_pages_have_links():
    found = {page.name: len(links(page)) for page in PAGES}
    assert found["README.md"] >= 10, found
    assert found["real-footage.md"] >= 5, found


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    broken = []
    for target in links(page):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if not resolved.exists():
            broken.append(f"{target}: no such file")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{target}: no heading with that anchor")
    assert not broken, broken


@pytest.mark.parametrize("name", ["ONE_VIEW_DEPTH_DOCS", "ROOT_MOTION_DOCS"])
def test_the_cli_points_at_a_heading_that_exists(name):
    from jcmm_viz.cli import options

    path, _, anchor = getattr(options, name).partition("#")
    assert anchor in anchors(ROOT / path)
