"""Every relative link in the README and docs/ resolves inside the repository (files and headings)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    h = re.sub(r"[`*]", "", heading.strip().lower())
    h = re.sub(r"[^\w\- ]", "", h)
    return h.replace(" ", "-")


def _text(f: Path) -> str:
    return re.sub(r"```.*?```", "", f.read_text(), flags=re.S)


def test_relative_links_resolve():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    anchors = {f: {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", _text(f), flags=re.M)} for f in files}
    bad = []
    for f in files:
        for m in re.finditer(r"\]\(([^)\s]+)\)", _text(f)):
            link = m.group(1)
            if re.match(r"[a-z]+:", link):
                continue  # http:, https:, mailto:
            path, _, frag = link.partition("#")
            target = (f.parent / path).resolve() if path else f
            if not target.exists() or not target.is_relative_to(ROOT):
                bad.append(f"{f.relative_to(ROOT)}: {link} does not exist")
            elif frag and target.suffix == ".md" and frag not in anchors.get(target, set()):
                bad.append(f"{f.relative_to(ROOT)}: {link}: no such heading")
    assert not bad, "\n".join(bad)


def test_docs_do_not_cite_the_project_notes():
    """The README, docs/ and the code's docstrings and comments stand alone: no reference to the
    team's DESIGN.md, which a user does not have (issue 16; reviews: docs/navigation.md cited 'DESIGN
    section 4', then 34 docstrings in gins/ cited DESIGN sections)."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "gins").rglob("*.py"))]
    bad = [f"{f.relative_to(ROOT)}:{i}" for f in files for i, line in enumerate(f.read_text().splitlines(), 1)
           if re.search(r"\bDESIGN\b", line)]
    assert not bad, bad


def test_code_citations_of_docs_resolve():
    """Where a docstring or comment in gins/ points at a page of docs/ (docs/PAGE.md#heading), the
    page and its heading exist."""
    pages = {p.name: {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", _text(p), flags=re.M)}
             for p in (ROOT / "docs").glob("*.md")}
    bad, n = [], 0
    for f in sorted((ROOT / "gins").rglob("*.py")):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            for m in re.finditer(r"docs/([\w-]+\.md)(?:#([\w-]+))?", line):
                n += 1
                page, frag = m.group(1), m.group(2)
                if page not in pages or (frag and frag not in pages[page]):
                    bad.append(f"{f.relative_to(ROOT)}:{i}: {m.group(0)}")
    assert n >= 34 and not bad, bad


def test_the_profile_schema_page_is_the_schema():
    """docs/profiles.md holds gins.profile.schema_table() as it is (one home: the schema)."""
    from gins.profile import schema_table

    assert schema_table() in (ROOT / "docs" / "profiles.md").read_text()


def test_docs_math_has_no_escape_eaten_by_a_string():
    """No tab or other control character inside the README's and docs' text (outside code blocks):
    a backslash escape turned into one where the text went through a string (``\\text`` written as
    tab + "ext": docs/navigation.md's tilt allowance formula rendered broken)."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = [f"{f.relative_to(ROOT)}: {line.strip()[:80]!r}" for f in files for line in _text(f).splitlines()
           if re.search(r"[\x00-\x09\x0b-\x1f]", line)]
    assert not bad, "\n".join(bad)
