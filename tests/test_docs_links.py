"""Every relative link in README.md and docs/**/*.md leads to something git tracks: a tracked
file, or a folder holding tracked files (a link into an ignored or uncommitted path is lost
data for every other reader of the repository)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

import pytest

REPO = Path(__file__).resolve().parents[1]
#: ``[text](target)`` and ``![alt](target "title")`` (inline links) and ``[label]: target`` (references).
INLINE = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*[\"'])?\s*\)")
REFERENCE = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.MULTILINE)
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)


def _tracked() -> set[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return {name for name in out.split("\0") if name}


TRACKED = _tracked()
DOCUMENTS = sorted(name for name in TRACKED
                   if name == "README.md" or (name.startswith("docs/") and name.endswith(".md")))


def _relative_links(text: str) -> list[str]:
    text = FENCE.sub("", text)
    links = INLINE.findall(text) + REFERENCE.findall(text)
    return [link for link in links if not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^#|^/", link)]


def _resolve(document: str, link: str) -> str:
    target = unquote(link.split("#", 1)[0].split("?", 1)[0])
    parts = []
    for part in (PurePosixPath(document).parent / target).parts:
        if part == "..":
            if not parts:
                return "<outside the repository>"
            parts.pop()
        elif part != ".":
            parts.append(part)
    return "/".join(parts)


def test_the_documents_are_found():
    assert "README.md" in DOCUMENTS and "docs/methods.md" in DOCUMENTS


@pytest.mark.parametrize("document", DOCUMENTS)
def test_every_relative_link_resolves_to_a_tracked_file(document):
    broken = []
    for link in _relative_links((REPO / document).read_text()):
        path = _resolve(document, link)
        if path not in TRACKED and not any(name.startswith(path.rstrip("/") + "/") for name in TRACKED):
            broken.append(f"{link} -> {path}")
    assert not broken, f"{document} links to what git does not track: {broken}"
