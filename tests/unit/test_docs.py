"""The documentation stays inside the repository: every relative link of every Markdown file resolves to a file or
folder of the checkout (never outside it) and to a heading of it when it names one, and no file names a path above
the checkout."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
OUTSIDE = re.compile(r"\.\./shared|\.\./\.\./")
TEXT = (".md", ".py", ".toml", ".json5", ".json", ".sh", ".txt")


def repository_files(suffixes: tuple[str, ...]) -> list[Path]:
    skip = {".git", ".venv", "logs", "build", ".hypothesis", ".pytest_cache"}
    return [p for p in ROOT.rglob("*") if p.suffix in suffixes and p.is_file()
            and not skip & set(p.relative_to(ROOT).parts) and "egg-info" not in str(p)]


def anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives the headings of `markdown`: lower case, punctuation dropped, spaces as hyphens."""
    return {re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
            for line in markdown.splitlines() if line.startswith("#")}


def broken_links(text: str, where: Path) -> list[str]:
    """The relative links of Markdown `text` (in file `where`) that leave the checkout, name nothing, or name a
    heading their file does not have."""
    wrong = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z]+:", target):
            continue
        name, _, anchor = target.partition("#")
        path = (where.parent / name).resolve() if name else where
        if not path.is_relative_to(ROOT) or not path.exists():
            wrong.append(target)
        elif anchor and path.suffix == ".md" and anchor not in anchors(path.read_text()):
            wrong.append(target)
    return wrong


def test_every_relative_link_resolves_inside_the_checkout():
    wrong = {str(p.relative_to(ROOT)): links for p in repository_files((".md",))
             if (links := broken_links(p.read_text(), p))}
    assert wrong == {}, wrong


def test_no_file_names_a_path_above_the_checkout():
    wrong = [str(p.relative_to(ROOT)) for p in repository_files(TEXT) if p != Path(__file__).resolve()
             and OUTSIDE.search(p.read_text(errors="replace"))]
    assert wrong == [], wrong


def test_the_link_check_finds_a_link_outside_and_a_missing_file():
    here = ROOT / "README.md"
    assert broken_links("[m](../shared/MODEL.md) [x](docs/nothing.md) [ok](docs/model.md) [w](https://x.org) "
                        "[h](docs/cli.md#exit-status) [n](docs/cli.md#no-such-heading)", here) == \
        ["../shared/MODEL.md", "docs/nothing.md", "docs/cli.md#no-such-heading"]
