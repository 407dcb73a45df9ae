"""The guide and the results page speak of what is in the repository, and of no commit.

A newcomer follows README.md and docs/results.md by the names they give: every file, folder and module
they name must exist (or the sentence is stale), and neither may hold a commit hash (history lives in
git and in CHANGELOG.md, not in the guide).
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", REPO / "CHANGELOG.md", *sorted((REPO / "docs").glob("*.md")),
        *sorted((REPO / "src").glob("*/README.md")), *sorted((REPO / "src").glob("*/*.md"))]
DOCS = sorted(set(DOCS))
#: Packages whose dotted names a document may give, and where their code lives.
PACKAGES = {p.name: p for p in (REPO / "src").glob("*/*") if (p / "__init__.py").is_file() and p.parent.name == p.name}
PACKAGES["pipeline"] = REPO / "pipeline"
PACKAGES["run_pipeline"] = REPO / "run_pipeline.py"
#: Path-like words that are not files of the repository: a user's files, run outputs, system paths.
FOREIGN = re.compile(r"^(~|/|\$|<|runs/|run\.|my_|session\.|shot\.|DIR|OUT|http|ws:|lab_|bci-|\.venv|ros_ws/(build|install|log)"
                     r"|[A-Z_]+=|fastdds/|P\d|WS_|HS_|.*\*|.*\.\.\.|.*[<>{}])")
HASH = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")


def _code_spans(text: str) -> list[str]:
    spans = re.findall(r"`([^`\n]+)`", text)
    spans += re.findall(r"\]\(([^)#\s]+)", text)  # Markdown link targets
    return spans


def _paths(text: str) -> set[str]:
    out = set()
    for span in _code_spans(text):
        for word in span.split():
            word = word.strip(".,;:()'\"")
            if "/" in word and re.fullmatch(r"[\w./-]+", word) and not FOREIGN.match(word) and not word.startswith("-"):
                if re.search(r"\.(py|md|yaml|yml|json|png|sh|xml|msg|txt|csv|cfg|toml|mp4)$", word) or word.endswith("/"):
                    out.add(word)
    return out


def _modules(text: str) -> set[str]:
    out = set()
    for span in _code_spans(text):
        for word in re.findall(r"\b([a-z_]+(?:\.[a-z_][A-Za-z_0-9]*)+)\b", span):
            if word.split(".")[0] in PACKAGES and not re.search(r"\.(py|md|yaml|json|png|txt|mcap|csv|npz)$", word):
                out.add(word)
    return out


def _resolves(dotted: str) -> bool:
    """`pkg.mod[.sub...][.attr]`: the longest module prefix exists, and what follows is defined in it."""
    parts = dotted.split(".")
    where = PACKAGES[parts[0]]
    i = 1
    while i < len(parts) and ((where / parts[i]).is_dir() or (where / f"{parts[i]}.py").is_file()):
        where = where / parts[i] if (where / parts[i]).is_dir() else where / f"{parts[i]}.py"
        i += 1
    rest = parts[i:]
    if not rest:
        return True
    src = (where / "__init__.py" if where.is_dir() else where).read_text()
    return bool(re.search(rf"^\s*(def|class|async def)\s+{rest[0]}\b|^\s*{rest[0]}\s*[:=]|\b{rest[0]}\b\s*[,)]?.*import|"
                          rf"[\"']{rest[0]}[\"']", src, re.M))


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_no_commit_hash(doc):
    assert doc.is_file(), f"{doc} is named as a document of the project but is missing"
    hits = [m.group(0) for m in HASH.finditer(doc.read_text())]
    assert not hits, f"{doc.relative_to(REPO)} names commits {hits[:5]}: history belongs in git and CHANGELOG.md"


@pytest.mark.parametrize("doc", [d for d in DOCS if d.name != "CHANGELOG.md"],  # it names what was renamed
                         ids=lambda p: str(p.relative_to(REPO)))
def test_every_file_and_module_named_exists(doc):
    text = doc.read_text()
    missing = []
    for path in sorted(_paths(text)):
        here = [doc.parent / path, REPO / path, doc.parent.parent / path, doc.parent / doc.parent.name / path]
        if not any(p.exists() for p in here):
            missing.append(path)
    bad_modules = sorted(m for m in _modules(text) if not _resolves(m))
    assert not missing, f"{doc.relative_to(REPO)} names files that do not exist: {missing}"
    assert not bad_modules, f"{doc.relative_to(REPO)} names modules or names that do not exist: {bad_modules}"


def _slug(heading: str) -> str:
    """A Markdown heading's anchor as GitHub makes it."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(doc: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", doc.read_text(), re.M)}


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_link_to_a_section_finds_it(doc):
    broken = []
    for target, anchor in re.findall(r"\]\(([^)#\s]*)#([^)\s]+)\)", doc.read_text()):
        page = (doc.parent / target) if target else doc
        if not page.is_file() or anchor not in _anchors(page):
            broken.append(f"{target}#{anchor}")
    assert not broken, f"{doc.relative_to(REPO)} links to sections that do not exist: {broken}"


def test_the_checker_sees_a_stale_name_and_a_hash(tmp_path):
    text = "see `src/bci_data/bci_data/nothing_here.py` and `bci_data.no_such_module`, made in 4f284b8"
    assert "src/bci_data/bci_data/nothing_here.py" in _paths(text)
    assert not _resolves("bci_data.no_such_module") and _resolves("bci_data.standin")
    assert HASH.search(text) and not HASH.search("a 2000-sample window at 500 Hz, deadbeef? no: 1234567")
    assert _slug("Watch it live, and replay your own recordings") == "watch-it-live-and-replay-your-own-recordings"
    assert _slug("What `--network` exposes, and the default") == "what---network-exposes-and-the-default"
