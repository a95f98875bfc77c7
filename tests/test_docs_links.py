"""Every relative link in README.md and docs/*.md points at a file that exists (issue 43: the
README for users, the rest in docs/; a page moved or renamed must not leave links behind)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)
CODE = re.compile(r"`[^`\n]*`")


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def relative_links(page: Path) -> list[str]:
    text = CODE.sub("", FENCE.sub("", page.read_text(encoding="utf-8")))
    targets = [m.group(1) for m in LINK.finditer(text)]
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:|^#", t)]


def test_relative_links_resolve():
    broken = []
    for page in pages():
        for target in relative_links(page):
            path = target.split("#", 1)[0]
            if not (page.parent / path).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_the_checker_sees_links():
    # the README links the docs index and the pictures; a regex that matched nothing would pass
    links = relative_links(ROOT / "README.md")
    assert {"docs/README.md", "docs/wall.png", "docs/wall-html.png"} <= set(links)


def test_every_docs_page_is_indexed():
    index = set(relative_links(ROOT / "docs" / "README.md"))
    pages_ = {p.name for p in (ROOT / "docs").glob("*.md")} - {"README.md"}
    assert pages_ <= index, f"not in docs/README.md: {sorted(pages_ - index)}"
