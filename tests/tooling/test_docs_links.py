"""Every relative link of README.md, CHANGELOG.md and docs/*.md resolves: the file (or
folder) exists, and an anchor (``file.md#heading``, ``#heading``) names a heading of
that file, with GitHub's slugs."""

from __future__ import annotations

import re
from pathlib import Path
from helpers import ROOT

DOCUMENTS = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]

_FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^()\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^#{1,6}[ \t]+(.+?)[ \t]*#*[ \t]*$", re.M)


def _prose(text: str) -> str:
    """``text`` without fenced code blocks (their ``#`` lines are no headings, their
    brackets no links)."""
    return _FENCE.sub("", text)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its rendered text (code spans and links by their
    text), lower case, every character but letters, digits, ``_``, ``-`` and spaces
    dropped, spaces as ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"<[^>]+>", "", text).replace("`", "").replace("*", "")
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file: one per heading, repeated slugs numbered -1, -2, ..."""
    seen: dict[str, int] = {}
    found = set()
    for match in _HEADING.finditer(_prose(path.read_text(encoding="utf-8"))):
        base = slug(match[1])
        count = seen.get(base, 0)
        seen[base] = count + 1
        found.add(base if count == 0 else f"{base}-{count}")
    return found


def broken_links(path: Path, root: Path = ROOT) -> list[str]:
    """One line per relative link of ``path`` that does not resolve: ``file: target: why``."""
    text = _CODE_SPAN.sub("", _prose(path.read_text(encoding="utf-8")))
    problems = []
    for match in _LINK.finditer(text):
        target = match[1]
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):   # http:, https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        linked = (path.parent / file_part).resolve() if file_part else path
        where = f"{path.relative_to(root)}: {target}"
        if not linked.exists():
            problems.append(f"{where}: no such file")
        elif anchor and (linked.suffix != ".md" or anchor not in anchors(linked)):
            problems.append(f"{where}: no heading with the anchor #{anchor}")
    return problems


def test_every_relative_link_and_anchor_of_the_docs_resolves():
    assert (ROOT / "CHANGELOG.md").exists() and len(DOCUMENTS) > 3
    problems = [line for path in DOCUMENTS for line in broken_links(path)]
    assert problems == []


def test_the_docs_link_to_each_other():
    """The checker reads real links: the README's map links every file of docs/."""
    readme = _CODE_SPAN.sub("", _prose((ROOT / "README.md").read_text(encoding="utf-8")))
    linked = {m[1].partition("#")[0] for m in _LINK.finditer(readme)}
    assert {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")} <= linked


def test_slugs_are_githubs():
    assert slug("`xu_sobol`: how much of each criterion's variance") == \
        "xu_sobol-how-much-of-each-criterions-variance"
    assert slug("HypersonicVehicle (`plant`, default step 0.01 s)") == \
        "hypersonicvehicle-plant-default-step-001-s"
    assert slug("The binary: `fmu_common/native/fmi2_python.c`") == \
        "the-binary-fmu_commonnativefmi2_pythonc"


def test_the_checker_finds_a_missing_file_a_missing_anchor_and_skips_code(tmp_path):
    (tmp_path / "other.md").write_text("# Other\n\n## A section: here\n\n## A section: here\n")
    doc = tmp_path / "doc.md"
    doc.write_text("# Doc\n\n[ok](other.md#a-section-here) [ok2](other.md#a-section-here-1)\n"
                   "[self](#doc) [web](https://example.org/x.md) ![img](other.md)\n"
                   "[gone](missing.md) [bad anchor](other.md#nowhere) [bad self](#nope)\n"
                   "`[in code](missing.md)`\n\n```\n[fenced](missing.md)\n# not a heading\n```\n")
    assert broken_links(doc, tmp_path) == [
        "doc.md: missing.md: no such file",
        "doc.md: other.md#nowhere: no heading with the anchor #nowhere",
        "doc.md: #nope: no heading with the anchor #nope"]
