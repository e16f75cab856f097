"""Reports built on the renderer and the core: comparison, chi-square, figures, sheets, convergence, stability."""
