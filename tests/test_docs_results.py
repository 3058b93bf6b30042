"""docs/ holds one current page per topic (issue 31): every page is in the site's nav, every result folder is
cited by a page, and no result folder is named by a version (a result measured by an older version is
re-run or removed, not kept beside the new one under another name)."""

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
VERSION_NAMED = re.compile(r"(^|[_-])v\d+([_.-]|$)")


def _nav_pages(entries: list) -> set[str]:
    pages = set()
    for entry in entries:
        for value in (entry.values() if isinstance(entry, dict) else [entry]):
            pages |= _nav_pages(value) if isinstance(value, list) else {value}
    return pages


def test_every_page_of_docs_is_in_the_nav_and_every_nav_entry_exists():
    nav = _nav_pages(yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"])
    pages = {p.name for p in DOCS.glob("*.md")}
    assert pages - nav == set(), "pages of docs/ that mkdocs.yml's nav does not list"
    assert {p for p in nav if not (DOCS / p).is_file()} == set(), "nav entries without a page"


def test_no_result_folder_is_named_by_a_version():
    named = [str(p.relative_to(DOCS)) for p in DOCS.rglob("*") if p.is_dir() and VERSION_NAMED.search(p.name)]
    assert named == [], "a result folder named by a version: re-run it under the plain name or remove it"
    assert VERSION_NAMED.search("power_v4_zoo") and VERSION_NAMED.search("v2") and not VERSION_NAMED.search("dev2")


def test_every_result_folder_is_cited_by_a_page():
    texts = "\n".join(p.read_text() for p in [ROOT / "README.md", ROOT / "mkdocs.yml", *DOCS.rglob("*.md")])
    folders = [d.name for d in sorted(DOCS.iterdir()) if d.is_dir()]
    uncited = [name for name in folders if not re.search(rf"\b{re.escape(name)}/", texts)]
    assert uncited == [], "folders of docs/ that no page cites: remove them or say on a page what they hold"
