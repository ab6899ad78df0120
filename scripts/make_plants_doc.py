"""Rewrite (or with --check verify) the cross-check table of docs/plants.md from a fresh run of
paper/plant_check.crosscheck_all (needs MuJoCo: pip install 'passivelink[mujoco]'; ~1-2 min)."""

from __future__ import annotations

import sys

from generated_section import ROOT, main, render

from passivelink.paper.plant_check import crosscheck_all, doc_section

DOC = ROOT / "docs" / "plants.md"
BEGIN, END = "<!-- BEGIN crosscheck -->\n", "<!-- END crosscheck -->"

if __name__ == "__main__":
    text = render(DOC, BEGIN, END, BEGIN + doc_section(crosscheck_all()) + END)
    sys.exit(main(sys.argv[1:], DOC, text, "make_plants_doc.py"))
