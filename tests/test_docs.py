"""Documentation checks: every cited document exists, every citation of the notes
resolves in the numbering that docs/references.md lists, and docs/models.md covers
every failure name and every public model class.

The checks read the repository's own text (its ``*.py`` and ``*.md`` files, tracked or
new) and compare it with the documents it cites, so they fail when a citation points at
nothing: a renamed page, a section the notes do not have, an equation number beyond the
notes' count, a failure added to the code but not described.
"""
from __future__ import annotations

import inspect
import re
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS_FILE = Path(__file__).resolve()
MODELS_DOC = ROOT / "docs" / "models.md"
REFERENCES_DOC = ROOT / "docs" / "references.md"

#: files the programs write at run time (train.py's report): named in the docs, not in the repo
GENERATED_OUTPUTS = frozenset({"report.md"})
#: the internal contract's file name, which nothing may cite (built from two parts so
#: that this file does not cite it itself)
KNOWN_BAD_CITATION = "MODELS" + ".md"
#: citation keys docs/references.md must define
REQUIRED_KEYS = ("the notes", "the source code", "the source")

# --- patterns -------------------------------------------------------------------------
_URL = re.compile(r"https?://\S+")
#: a Markdown file path: README.md, docs/models.md, tests/x/y.md
_MD_PATH = re.compile(r"(?<![\w./-])((?:[\w.-]+/)*[\w-]+\.md)(?![\w/-])")
#: any path under docs/
_DOCS_PATH = re.compile(r"(?<![\w./-])(docs/[\w./-]*[\w-])")
#: a path inside the notes' MATLAB repository: "(walkerModels, SLIP/README.md)"
_SOURCE_CONTEXT = re.compile(r"walkerModels(?:,\s*|/)$")
#: a section number of the notes: 2, 2.2, 2.2.4
_SEC = r"\d+(?:\.\d+)*"
#: one or more section numbers: "§2.2", "§2, §4.1", "§2.1/§4.1", "§2.2-2.3", "§2.1 and §4.1"
_SECLIST = rf"§\s*{_SEC}(?:\s*[-–]\s*§?\s*{_SEC}|\s*(?:,|;|/|\band\b)\s*§\s*{_SEC})*"
_NOTES = r"\bnotes(?:'|’)?\s*\(?\s*"
#: "notes §2.2", "the notes' §4.1", "the notes (§2, after Cham)", "notes §2.2-2.3"
_CITE_SECTIONS = re.compile(rf"{_NOTES}({_SECLIST})", re.IGNORECASE)
#: "notes eq. 8", "notes eqs. 12-14", "notes §2.2, eq. 19", "notes §3.2, eq. (6)"
_CITE_EQUATIONS = re.compile(
    rf"{_NOTES}(?:({_SECLIST})\s*,?\s*)?eqs?\.\s*"
    r"(\(?\d+\)?(?:\s*(?:[-–]|,|\band\b)\s*\(?\d+\)?)*)", re.IGNORECASE)
#: 'docs/models.md, "SLIPPER"' or 'docs/references.md "Citation keys"'
_CITE_HEADING = re.compile(r'\b(docs/(?:models|references)\.md)(?:,\s*|\s+)\(?"([^"]+)"')
#: a row of the notes' numbering table in docs/references.md: "| §2.2.2 | heading | eqs. 11–18 |"
_SECTION_ROW = re.compile(r"^\|\s*§(\d+(?:\.\d+)*)\s*\|(.*)\|\s*$", re.MULTILINE)
#: a row of the citation-key table: '| "the notes" | ... |'
_KEY_ROW = re.compile(r'^\|\s*"([^"]+)"\s*\|', re.MULTILINE)


# --- the repository's text ------------------------------------------------------------
@lru_cache(maxsize=1)
def _text_files() -> tuple[Path, ...]:
    """The repository's *.py and *.md files (tracked or new, not ignored), this file excluded."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py", "*.md"],
            cwd=ROOT, capture_output=True, text=True, check=True, timeout=60).stdout
        files = [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.SubprocessError):  # not a git checkout: walk the tree
        files = [p for p in ROOT.rglob("*") if p.suffix in (".py", ".md") and not any(
            part.startswith(".") or part in ("build", "runs")
            for part in p.relative_to(ROOT).parts)]
    return tuple(sorted(p for p in files if p.is_file() and p.resolve() != THIS_FILE))


@lru_cache(maxsize=None)
def _read(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _where(path: Path, text: str, pos: int) -> str:
    return f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, pos) + 1}"


@dataclass(frozen=True)
class PathCitation:
    path: str
    where: str
    file: Path


def _path_citations() -> list[PathCitation]:
    """Every Markdown path and docs/ path mentioned in the repository's text, except
    URLs and paths inside the notes' MATLAB repository."""
    found = []
    for f in _text_files():
        text = _URL.sub(lambda m: " " * len(m.group()), _read(f))
        for pattern in (_MD_PATH, _DOCS_PATH):
            for m in pattern.finditer(text):
                if _SOURCE_CONTEXT.search(text[max(0, m.start() - 20):m.start()]):
                    continue
                found.append(PathCitation(m.group(1), _where(f, text, m.start()), f))
    return list(dict.fromkeys(found))  # a path both patterns see counts once


def _exists(c: PathCitation) -> bool:
    return (ROOT / c.path).exists() or (c.file.parent / c.path).exists()


# --- the notes' numbering, as docs/references.md lists it -------------------------------
@dataclass(frozen=True)
class NotesSection:
    number: str
    equations: frozenset[int]
    local: bool  #: the section restarts the equation count


def _numbers(spec: str) -> list[int]:
    """'20–26' -> 20..26; '11, 19, 27–33' -> 11, 19, 27..33; '(6)' -> 6."""
    out: list[int] = []
    for m in re.finditer(r"([-–])?\s*\(?(\d+)\)?", spec):
        n = int(m.group(2))
        if m.group(1) and out:
            out.extend(range(out[-1] + 1, n + 1))
        else:
            out.append(n)
    return out


@lru_cache(maxsize=1)
def _notes_sections() -> tuple[NotesSection, ...]:
    rows = []
    for m in _SECTION_ROW.finditer(_read(REFERENCES_DOC)):
        eq_column = m.group(2).split("|")[-1]
        spec = eq_column.split("eq", 1)[1].lstrip("s.") if "eq" in eq_column else ""
        spec = spec.split("(local)")[0]
        rows.append(NotesSection(m.group(1), frozenset(_numbers(spec)), "local" in eq_column))
    return tuple(rows)


def _section_numbers() -> list[str]:
    return [s.number for s in _notes_sections()]


def _expand_sections(seclist: str) -> list[str]:
    """Section numbers of a citation, ranges expanded in the table's order
    ('§2.2.1–§2.2.3' -> 2.2.1, 2.2.2, 2.2.3)."""
    order = _section_numbers()
    out: list[str] = []
    for m in re.finditer(rf"([-–])?\s*§?\s*({_SEC})", seclist):
        number = m.group(2)
        if m.group(1) and out and out[-1] in order and number in order:
            i, j = order.index(out[-1]), order.index(number)
            out.extend(order[i + 1:j + 1])
        else:
            out.append(number)
    return out


def _equations_of(numbers: list[str]) -> set[int]:
    """Equations of the cited sections and their subsections."""
    eqs: set[int] = set()
    for s in _notes_sections():
        if any(s.number == n or s.number.startswith(n + ".") for n in numbers):
            eqs |= s.equations
    return eqs


def _global_equations() -> set[int]:
    """The running equation numbers (chapter 2): every non-local section's equations."""
    return set().union(*(s.equations for s in _notes_sections() if not s.local))


def _headings(path: Path) -> list[str]:
    return [h.strip() for h in re.findall(r"^#+\s+(.+)$", _read(path), re.MULTILINE)]


# --- (a) cited documents exist -------------------------------------------------------------
def test_the_scan_sees_the_repository():
    """Guard against a scan that silently finds nothing (a broken file list or pattern)."""
    names = {str(f.relative_to(ROOT)) for f in _text_files()}
    assert {"README.md", "slip_envs/models/base.py", "docs/models.md"} <= names
    cited = {c.path for c in _path_citations()}
    assert "docs/models.md" in cited  # slip_envs/models/base.py cites it


def _generated(path: str) -> bool:
    """A run-time output: a report the trainer writes, or anything under runs/ (the
    trainer's and the fuzz's output folder, users' results)."""
    return path in GENERATED_OUTPUTS or Path(path).parts[:1] == ("runs",)


def test_every_cited_document_exists():
    """Every *.md and docs/ path the code and docs mention is a file of the repository
    (relative to the root or to the citing file). Run-time outputs and the known-bad
    citation below are the only exceptions."""
    missing = [f"{c.where}: {c.path}" for c in _path_citations()
               if not _generated(c.path) and Path(c.path).name != KNOWN_BAD_CITATION
               and not _exists(c)]
    assert not missing, "cited documents that do not exist:\n" + "\n".join(missing)


def test_nothing_cites_the_internal_contract():
    hits = [_where(f, _read(f), m.start()) for f in _text_files()
            for m in re.finditer(re.escape(KNOWN_BAD_CITATION), _read(f))]
    assert not hits, f"{len(hits)} citations of {KNOWN_BAD_CITATION}:\n" + "\n".join(hits)


def test_cited_headings_exist():
    """'docs/models.md, "SLIP"' names a heading of docs/models.md."""
    bad = []
    for f in _text_files():
        text = _read(f)
        for m in _CITE_HEADING.finditer(text):
            doc, heading = ROOT / m.group(1), m.group(2)
            if doc.exists() and heading not in _headings(doc):
                bad.append(f"{_where(f, text, m.start())}: {m.group(1)} has no heading {heading!r}")
    assert not bad, "\n".join(bad)


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_markdown_links_resolve():
    """Links between the Markdown documents point at existing files and headings."""
    bad = []
    for f in _text_files():
        if f.suffix != ".md":
            continue
        text = _read(f)
        for m in re.finditer(r"\]\(([^)\s]+)\)", text):
            target = m.group(1)
            if re.match(r"[a-z]+:", target):  # https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            doc = (f.parent / path) if path else f
            where = _where(f, text, m.start())
            if not doc.exists():
                bad.append(f"{where}: no file {path}")
            elif anchor and doc.suffix == ".md" and anchor not in {_slug(h) for h in _headings(doc)}:
                bad.append(f"{where}: {doc.name} has no heading #{anchor}")
    assert not bad, "\n".join(bad)


# --- (b) citation keys and the notes' numbering ----------------------------------------------
def test_references_define_the_citation_keys():
    text = _read(REFERENCES_DOC)
    keys = set(_KEY_ROW.findall(text))
    assert set(REQUIRED_KEYS) <= keys, f"undefined citation keys: {set(REQUIRED_KEYS) - keys}"
    assert "Stability Analysis of Simple Running Models" in text
    assert "KennethChao/walkerModels" in text


def test_notes_numbering_table_is_consistent():
    """The table lists each section once, with its parent, and chapter 2's running
    equation numbers 1..37 each exactly once."""
    numbers = _section_numbers()
    assert len(numbers) == len(set(numbers)), "a section is listed twice"
    for n in numbers:
        if "." in n:
            assert n.rsplit(".", 1)[0] in numbers, f"§{n} is listed without its parent"
    running = [e for s in _notes_sections() if not s.local for e in sorted(s.equations)]
    assert sorted(running) == list(range(1, 38)), running
    assert {"2.2", "2.2.3", "2.3.3", "3.1", "3.2", "4.1", "6.1"} <= set(numbers)


def test_every_cited_notes_section_exists():
    known = set(_section_numbers())
    bad, seen = [], 0
    for f in _text_files():
        text = _read(f)
        for m in _CITE_SECTIONS.finditer(text):
            for number in _expand_sections(m.group(1)):
                seen += 1
                if number not in known:
                    bad.append(f"{_where(f, text, m.start())}: notes §{number}")
    assert seen > 20, "the scan found too few notes citations: is the pattern broken?"
    assert not bad, "notes sections not in docs/references.md:\n" + "\n".join(bad)


def test_every_cited_notes_equation_exists():
    """'notes eq. N' is one of the running numbers; 'notes §S, eq. N' is in section S."""
    bad, seen = [], 0
    running = _global_equations()
    for f in _text_files():
        text = _read(f)
        for m in _CITE_EQUATIONS.finditer(text):
            sections = _expand_sections(m.group(1)) if m.group(1) else []
            allowed = _equations_of(sections) if sections else running
            for n in _numbers(m.group(2)):
                seen += 1
                if n not in allowed:
                    where = f"§{', §'.join(sections)}" if sections else "the running numbers"
                    bad.append(f"{_where(f, text, m.start())}: eq. {n} is not in {where}")
    assert seen > 10, "the scan found too few equation citations: is the pattern broken?"
    assert not bad, "\n".join(bad)


def test_citation_patterns():
    """The patterns read the forms the project writes (and nothing else)."""
    def sections(s: str) -> list[str]:
        return [n for m in _CITE_SECTIONS.finditer(s) for n in _expand_sections(m.group(1))]

    assert sections("(notes §2, §4.1; the contract)") == ["2", "4.1"]
    assert sections("the notes (§2, after Cham)") == ["2"]
    assert sections("notes §2.2.2-2.2.3") == ["2.2.2", "2.2.3"]
    assert sections("notes §2.1/§4.1 and §2.3") == ["2.1", "4.1", "2.3"]
    assert sections("Hairer, Nørsett & Wanner, §II.9; Ogata, §4-3") == []
    m = _CITE_EQUATIONS.search("the notes' closed forms: notes §2.3.1–§2.3.2, eqs. 27–33, 37.")
    assert m and _expand_sections(m.group(1)) == ["2.3.1", "2.3.2"]
    assert _numbers(m.group(2)) == [27, 28, 29, 30, 31, 32, 33, 37]
    assert _numbers("(3)–(6)") == [3, 4, 5, 6]
    assert _slug("Strides, sections and the return map") == "strides-sections-and-the-return-map"
    assert _slug("The source code (walkerModels)") == "the-source-code-walkermodels"
    assert _equations_of(["3.2"]) == {3, 4, 5, 6}
    assert _CITE_HEADING.search('see docs/models.md, "SLIP"').group(2) == "SLIP"
    assert not _CITE_HEADING.search('| "docs/models.md" | the contract | x "y" |')
    # a path inside the source repository is not a path of this one
    assert _SOURCE_CONTEXT.search("(walkerModels, ")


# --- (c) docs/models.md covers the code's names ------------------------------------------------
def test_models_doc_names_every_failure():
    from slip_envs.models.base import FAILURES

    text = _read(MODELS_DOC)
    missing = [name for name in FAILURES if f"`{name}`" not in text]
    assert not missing, f"failure names not described in docs/models.md: {missing}"


def test_models_doc_names_every_public_model_class():
    import slip_envs.models as models

    classes = [name for name in models.__all__ if inspect.isclass(getattr(models, name))]
    assert {"SLIP", "Hopper", "SLIPPER"} <= set(classes)
    text = _read(MODELS_DOC)
    missing = [name for name in classes if f"`{name}`" not in text]
    assert not missing, f"public classes not described in docs/models.md: {missing}"
