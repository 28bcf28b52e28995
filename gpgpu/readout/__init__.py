"""Reading results: ceilings and fractions, text tables, the noise-aware compare and the HTML /
Markdown report. Everything here reads a stored run; nothing measures."""
