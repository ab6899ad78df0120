"""Rewrite (or with --check verify) the 3-DOF cross-check table of docs/plants.md from a fresh run of
paper/plant_check_ndof.crosscheck (needs MuJoCo: pip install 'passivelink[mujoco]'; ~1-2 min: 5 pairs
of 10 s runs at 5 kHz, the MuJoCo ones in Python)."""

from __future__ import annotations

import sys

from generated_section import ROOT, main, render

from passivelink.paper.plant_check_ndof import crosscheck, doc_section

DOC = ROOT / "docs" / "plants.md"
BEGIN, END = "<!-- BEGIN crosscheck-3dof -->\n", "<!-- END crosscheck-3dof -->"

if __name__ == "__main__":
    text = render(DOC, BEGIN, END, BEGIN + doc_section(crosscheck()) + END)
    sys.exit(main(sys.argv[1:], DOC, text, "make_plants3_doc.py"))
