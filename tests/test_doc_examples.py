"""The worked examples of docs/events.md run as written and print what the doc shows.

Their figures went stale once (the rectangles' height changed under them); this keeps the
doc and the tracker in step. Each example is the ```python block before a "```" output
block; the clip they read, ``out/demo.avi``, is rendered here as the doc's comment says.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from jcmm_viz.synth import write_clip

DOC = Path(__file__).resolve().parent.parent / "docs" / "events.md"
#: A python block, then (after a blank line, maybe "prints") the block of what it prints.
BLOCK = re.compile(r"```python\n((?:(?!```).)*)```\n\n(?:prints\n\n)?```\n((?:(?!```).)*)```", re.S)


def _examples() -> dict[str, tuple[str, str]]:
    """The doc's examples that read ``out/demo.avi``, by the heading above them."""
    text = DOC.read_text(encoding="utf-8")
    found = {}
    for match in BLOCK.finditer(text):
        code, output = match.groups()
        if "out/demo.avi" not in code:
            continue
        heading = text.rfind("\n## ", 0, match.start())
        title = text[heading + 4 : text.index("\n", heading + 4)]
        found[f"{title} ({len(found)})"] = (code, output)
    return found


EXAMPLES = _examples()


def test_the_doc_has_the_examples():
    assert len(EXAMPLES) == 2, list(EXAMPLES)
    assert "jcmm-viz synth out --frames 40 --motion frontal --name demo" in DOC.read_text()


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory) -> Path:
    """The folder holding ``out/demo.avi`` (``jcmm-viz synth out --frames 40 --motion
    frontal --name demo``)."""
    root = tmp_path_factory.mktemp("doc")
    write_clip(root / "out", frames=40, motion="frontal", name="demo")
    return root


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_example_prints_what_the_doc_shows(name, demo_dir, monkeypatch):
    code, shown = EXAMPLES[name]
    monkeypatch.chdir(demo_dir)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, f"{DOC.name}: {name}", "exec"), {"__name__": "doc_example"})
    got = [line.rstrip() for line in printed.getvalue().splitlines()]
    want = [line.rstrip() for line in shown.strip("\n").splitlines()]
    if want[-1] == "...":  # the doc shows the first lines only
        want = want[:-1]
        got = got[: len(want)]
    assert got == want
