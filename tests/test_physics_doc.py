"""docs/physics.md is the document the code cites: every cited section exists, and nothing
cites a document outside the repository."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "physics.md"
SOURCES = [p for d in ("src", "tests", "studies") for p in (ROOT / d).rglob("*")
           if p.suffix in (".py", ".toml") and p.is_file()]


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_cited_section_of_physics_md_exists():
    anchors = {_anchor(h) for h in re.findall(r"^#+ (.+)$", DOC.read_text(), re.M)}
    cited = {}
    for p in SOURCES:
        for a in re.findall(r"docs/physics\.md#([\w\-]+)", p.read_text(errors="replace")):
            cited.setdefault(a, p.relative_to(ROOT).as_posix())
    # Links inside the document itself too.
    for a in re.findall(r"\]\(#([\w\-]+)\)", DOC.read_text()):
        cited.setdefault(a, "docs/physics.md")
    assert len(cited) >= 8
    missing = {a: where for a, where in cited.items() if a not in anchors}
    assert not missing, missing


def test_no_citation_of_documents_outside_the_repository():
    # The design notes and reference sheets the project grew from are not in the repository.
    pattern = re.compile(r"\bREFERENCE(\.md)?\b")
    offenders = [p.relative_to(ROOT).as_posix() for p in SOURCES
                 if p.name != Path(__file__).name and pattern.search(p.read_text(errors="replace"))]
    assert offenders == []


def test_readme_links_the_docs():
    readme = (ROOT / "README.md").read_text()
    assert "](docs/)" in readme and "](docs/physics.md)" in readme
