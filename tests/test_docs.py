"""The documents hold together: every "MODEL.md §n" in the code names a section of docs/MODEL.md,
every relative link in README.md and docs/ reaches a file (and a heading, where it names one),
every test docs/security.md names exists, and README stays a short user's guide. Each checker is
also run on a made-up broken input, so that a check that finds nothing cannot pass by finding
nothing."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "MODEL.md"
README = ROOT / "README.md"
README_MAX_LINES = 250  # a user's guide; the rest lives in docs/

SKIPPED_PARTS = {"build", "dist", "__pycache__", "node_modules"}
# the citation's form, split so that this file's own made-up inputs do not read as citations
CITATION = re.compile("MODEL" + r"\.md §(\d+(?:\.\d+)*)")
NUMBERED_HEADING = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s", re.MULTILINE)
NUMBERED_TITLE = re.compile(r"^#{1,6}\s+(\d+(?:\.\d+)*)\.?\s+(.+?)\s*$", re.MULTILINE)
# a citation that names its section: MODEL.md §4, "Stability of the explicit steps" (or §1 rule (d), "...")
TITLED_CITATION = re.compile("MODEL" + r'\.md §(\d+(?:\.\d+)*)[^"\n§]{0,20}?, "([^"]{1,80})"')
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.MULTILINE)
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
INLINE_CODE = re.compile(r"`[^`\n]*`")


def source_files() -> list[Path]:
    """The repository's .py files, outside hidden folders (the venv, caches) and build outputs."""
    return sorted(p for p in ROOT.rglob("*.py")
                  if not any(part.startswith(".") or part in SKIPPED_PARTS or part.endswith(".egg-info")
                             for part in p.relative_to(ROOT).parts[:-1]))


def citations(text: str) -> set[str]:
    """The section numbers cited as "MODEL.md §n" or "§n.m" in `text`."""
    return set(CITATION.findall(text))


def section_numbers(markdown: str) -> set[str]:
    """The numbers of the numbered headings ("## 1. Water", "### 1.2 Time step") of a markdown text."""
    return set(NUMBERED_HEADING.findall(markdown))


def missing_sections(cited: set[str], sections: set[str]) -> set[str]:
    return cited - sections


def titled_citations(text: str) -> set[tuple[str, str]]:
    """(number, title) of each citation that also names its section in quotes, the title's
    whitespace (a line break in a comment) made single spaces."""
    return {(n, " ".join(t.split())) for n, t in TITLED_CITATION.findall(text)}


def unmatched_titles(cited: set[tuple[str, str]], markdown: str) -> set[tuple[str, str]]:
    """The titled citations with no heading in section n (n itself or n.m) whose title holds the
    quoted words."""
    headings = NUMBERED_TITLE.findall(markdown)
    return {(n, title) for n, title in cited
            if not any((num == n or num.startswith(n + ".")) and title.lower() in head.lower()
                       for num, head in headings)}


def slug(heading: str) -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    return {slug(h) for h in HEADING.findall(FENCE.sub("", markdown))}


def relative_links(markdown: str) -> list[str]:
    """The link and image targets of a markdown text that point into the repository (not a URL,
    not a mail address), outside code blocks and code spans."""
    prose = INLINE_CODE.sub("", FENCE.sub("", markdown))
    return [t for t in LINK.findall(prose) if not re.match(r"^[a-z][a-z0-9+.-]*:", t, re.IGNORECASE)]


def broken_links(markdown: str, folder: Path) -> list[str]:
    """The relative links of a markdown file in `folder` whose file is missing, or whose #anchor
    names no heading of the markdown file it points to."""
    broken = []
    for target in relative_links(markdown):
        path, _, anchor = target.partition("#")
        file = (folder / path).resolve() if path else None
        if file is not None and not file.exists():
            broken.append(target)
            continue
        if anchor:
            text = file.read_text(encoding="utf-8") if file is not None else markdown
            if (file is None or file.suffix == ".md") and anchor.lower() not in anchors(text):
                broken.append(target)
    return broken


def markdown_files() -> list[Path]:
    return [README, *sorted((ROOT / "docs").rglob("*.md"))]


# --------------------------------------------------------------------------------------------------


def cited_in_sources(extract) -> dict:
    """What `extract` finds in each source file, each with the files that cite it."""
    cited: dict = {}
    for path in source_files():
        for item in extract(path.read_text(encoding="utf-8")):
            cited.setdefault(item, []).append(str(path.relative_to(ROOT)))
    return cited


def test_every_model_citation_in_the_code_has_its_section():
    sections = section_numbers(MODEL.read_text(encoding="utf-8"))
    cited = cited_in_sources(citations)
    assert cited, "no citation found: the pattern or the file list is wrong"
    missing = missing_sections(set(cited), sections)
    assert not missing, {n: cited[n] for n in sorted(missing)}


def test_the_citation_check_finds_a_missing_section():
    made_up = "see MODEL" + ".md §9, and " + "MODEL" + ".md §1.7's rule, and MODEL" + ".md §2"
    assert citations(made_up) == {"9", "1.7", "2"}
    sections = section_numbers("# Title\n\n## 1. Water\n\n### 1.2 Time step\n\n## 2. Smoke\n")
    assert sections == {"1", "1.2", "2"}
    assert missing_sections(citations(made_up), sections) == {"9", "1.7"}


def test_a_citation_that_names_its_section_names_a_heading_of_that_section():
    text = MODEL.read_text(encoding="utf-8")
    cited = cited_in_sources(titled_citations)
    assert cited, "no titled citation found: the pattern or the file list is wrong"
    unmatched = unmatched_titles(set(cited), text)
    assert not unmatched, {f"§{n} {t!r}": cited[(n, t)] for n, t in sorted(unmatched)}


def test_the_title_check_finds_a_title_in_the_wrong_section():
    made_up = ("MODEL" + '.md §4, "Measures"; ' + "MODEL" + '.md §1 rule (d), "Collisions"; '
               + "MODEL" + '.md §2, "Sweeps\n  beyond one machine"; ' + 'Spec("str", "' + "MODEL" + '.md §4)", x="y"')
    cited = titled_citations(made_up)
    assert cited == {("4", "Measures"), ("1", "Collisions"), ("2", "Sweeps beyond one machine")}
    markdown = "## 1. Water\n\n### 1.5 Collisions\n\n## 4. Speed\n\n### 4.1 Measures\n\n### 4.5 Sweeps beyond one machine\n"
    assert unmatched_titles(cited, markdown) == {("2", "Sweeps beyond one machine")}


def test_model_md_numbers_its_four_cited_sections():
    """The code cites §1 water, §2 smoke, §3 fire, §4 speed and accuracy (PBF, stability, measures)."""
    text = MODEL.read_text(encoding="utf-8")
    titles = dict(re.findall(r"^## (\d)\. (.+)$", text, re.MULTILINE))
    assert "Water" in titles["1"] and "Smoke" in titles["2"] and "Fire" in titles["3"]
    assert "Position Based Fluids" in titles["4"] and "stability" in titles["4"]


def test_every_relative_link_in_readme_and_docs_reaches_its_file():
    found = 0
    problems = {}
    for path in markdown_files():
        text = path.read_text(encoding="utf-8")
        found += len(relative_links(text))
        bad = broken_links(text, path.parent)
        if bad:
            problems[str(path.relative_to(ROOT))] = bad
    assert found > 10, "hardly any link found: the pattern is wrong"
    assert not problems, problems


def test_the_link_check_finds_a_missing_file_and_anchor(tmp_path):
    (tmp_path / "there.md").write_text("# A title\n\n## Some section, here\n")
    (tmp_path / "there.png").write_bytes(b"")
    made_up = "\n".join([
        "[ok](there.md) ![ok](there.png) [ok](there.md#some-section-here) [ok](#local) [web](https://x.org/a.md)",
        "[gone](missing.md) ![gone](pics/missing.png) [bad anchor](there.md#nowhere) [bad](#nothing)",
        "`[in code](missing-in-code.md)`",
        "```", "[in a block](missing-in-block.md)", "```",
        "# Local",
    ])
    assert sorted(broken_links(made_up, tmp_path)) == sorted(
        ["missing.md", "pics/missing.png", "there.md#nowhere", "#nothing"])


def too_long(text: str, limit: int = README_MAX_LINES) -> str | None:
    """What is wrong with a text's length, or None when it has at most `limit` lines."""
    count = len(text.splitlines())
    return f"{count} lines, over {limit}" if count > limit else None


def test_readme_is_a_short_guide():
    assert too_long(README.read_text(encoding="utf-8")) is None


def test_the_length_check_refuses_one_line_too_many():
    assert too_long("line\n" * README_MAX_LINES) is None
    assert too_long("line\n" * (README_MAX_LINES + 1)) == f"{README_MAX_LINES + 1} lines, over {README_MAX_LINES}"


def named_tests(markdown: str) -> set[str]:
    """The test functions and test files (`test_x`, `test_x.py`) a markdown text names."""
    return set(re.findall(r"\b(test_[a-z0-9_]+)\b", markdown))


def unknown_tests(names: set[str], tests_folder: Path) -> set[str]:
    """The names that are neither a test file's stem nor a function defined in one under `tests_folder`."""
    known = set()
    for path in tests_folder.rglob("test_*.py"):
        known.add(path.stem)
        known.update(re.findall(r"^\s*def (test_[a-z0-9_]+)", path.read_text(encoding="utf-8"), re.MULTILINE))
    return names - known


def test_security_md_names_tests_that_exist():
    """docs/security.md pins each hostile case to its test by name: a renamed or deleted test shows."""
    names = named_tests((ROOT / "docs" / "security.md").read_text(encoding="utf-8"))
    assert len(names) > 30, "hardly any test named: the pattern is wrong"
    assert not unknown_tests(names, ROOT / "tests")


def test_the_test_name_check_finds_a_missing_test(tmp_path):
    (tmp_path / "test_here.py").write_text("def test_that_exists():\n    pass\n")
    names = named_tests("`test_that_exists` in `test_here.py`; `test_that_was_renamed`, `test_nowhere.py`")
    assert names == {"test_that_exists", "test_here", "test_that_was_renamed", "test_nowhere"}
    assert unknown_tests(names, tmp_path) == {"test_that_was_renamed", "test_nowhere"}
