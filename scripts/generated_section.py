"""The shared part of the doc generators: a section between BEGIN/END markers, rewritten or checked.

    render(doc, begin, end, section)   the doc's text with that section replaced
    main(argv, doc, begin, end, section, script)   rewrite the doc, or with --check exit 1 if stale
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def render(doc: Path, begin: str, end: str, section: str, text: str | None = None) -> str:
    text = doc.read_text() if text is None else text
    try:
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
    except ValueError:
        raise SystemExit(f"{doc.relative_to(ROOT)}: the BEGIN/END markers of the generated section are missing")
    return head + section + tail


def main(argv, doc: Path, text: str, script: str) -> int:
    if "--check" in argv:
        if doc.read_text() != text:
            print(f"{doc.relative_to(ROOT)} is stale: run scripts/{script}", file=sys.stderr)
            return 1
        return 0
    doc.write_text(text)
    print(f"wrote {doc.relative_to(ROOT)}")
    return 0
