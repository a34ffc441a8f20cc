"""List the function-level imports of autoint's own modules (``from ..x import y`` inside a
function), with the reason on the line before or after each, and count them.

    python scripts/lazy_imports.py            # one line per import, then the count
    python scripts/lazy_imports.py --count    # the count only
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "autoint_cli"


def lazy_imports(root: Path = ROOT) -> list[tuple[Path, int, str]]:
    """(file, line, module) of every import of a package module inside a function body."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (
                    node.level or (node.module or "").startswith("autoint_cli")
                ):
                    found.append((path, node.lineno, "." * node.level + (node.module or "")))
                elif isinstance(node, ast.Import):
                    found += [
                        (path, node.lineno, a.name)
                        for a in node.names
                        if a.name.startswith("autoint_cli")
                    ]
    return sorted(set(found))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", action="store_true", help="print the count only")
    parser.add_argument("--root", type=Path, default=ROOT, help="the package folder")
    args = parser.parse_args()
    found = lazy_imports(args.root)
    if not args.count:
        for path, line, module in found:
            print(f"{path.relative_to(args.root.parent)}:{line}: {module}")
    files = len({p for p, _, _ in found})
    print(f"{len(found)} function-level imports of package modules in {files} files")


if __name__ == "__main__":
    main()
