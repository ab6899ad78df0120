"""Rewrite (or with --check verify) the measured table of docs/ndof.md from a fresh run of
paper/ndof_study.run_study (16 runs of 10 s on 3 axes; about half a minute)."""

from __future__ import annotations

import sys

from generated_section import ROOT, main, render

from passivelink.paper.ndof_study import doc_section, run_study

DOC = ROOT / "docs" / "ndof.md"
BEGIN, END = "<!-- BEGIN ndof-table -->\n", "<!-- END ndof-table -->"

FIGURE = ROOT / "docs" / "figures" / "ndof-oblique-30.png"

if __name__ == "__main__":
    text = render(DOC, BEGIN, END, BEGIN + doc_section(run_study()) + END)
    if "--check" not in sys.argv[1:]:
        from passivelink.analysis.plots import ndof_figure
        from passivelink.engine.simulate import simulate
        from passivelink.paper.ndof_study import scenario_at

        ndof_figure(simulate(scenario_at(30.0, "vector"), "proposed"), FIGURE,
                    title="oblique-wall-200ms (30 deg) - proposed, vector mode")
        print(f"wrote {FIGURE.relative_to(ROOT)}")
    sys.exit(main(sys.argv[1:], DOC, text, "make_ndof_doc.py"))
