"""Tables and figures for the reports (pandas -> Markdown/LaTeX/HTML, matplotlib)."""
