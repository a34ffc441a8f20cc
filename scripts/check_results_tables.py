"""Check that no measured table row was lost when docs/results.md was split into the results
page and docs/studies/: every table row of an old results page (a file, or ``REV:PATH`` read
with ``git show``) must appear, character for character, in docs/results.md or a page of
docs/studies/.

    python scripts/check_results_tables.py f55998e:docs/results.md
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"


def table_rows(text: str) -> list[str]:
    """The rows of every Markdown table in ``text`` (separator lines ``|---|`` left out)."""
    rows = [line.strip() for line in text.splitlines() if line.lstrip().startswith("|")]
    return [r for r in rows if set(r) - set("|-: ")]


def read(source: str) -> str:
    if Path(source).is_file():
        return Path(source).read_text(encoding="utf-8")
    shown = subprocess.run(["git", "show", source], check=True, capture_output=True, text=True)
    return shown.stdout


def missing(old: str, pages: list[Path]) -> list[str]:
    """The rows of ``old`` that none of ``pages`` holds."""
    kept = {row for page in pages for row in table_rows(page.read_text(encoding="utf-8"))}
    return [row for row in table_rows(old) if row not in kept]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", help="the old results page: a file or REV:PATH")
    args = parser.parse_args()
    pages = [DOCS / "results.md", *sorted((DOCS / "studies").glob("*.md"))]
    rows, lost = table_rows(read(args.old)), missing(read(args.old), pages)
    for row in lost:
        print(f"missing: {row}")
    print(f"{len(rows) - len(lost)} of {len(rows)} table rows kept in {len(pages)} pages")
    return 1 if lost else 0


if __name__ == "__main__":
    sys.exit(main())
