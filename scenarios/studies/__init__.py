"""Studies over many batch engagements: the paper's Table 3, and sweeps (grids, Monte Carlo). Studies make
data; the reports (figures, tables) are made from it by :mod:`scenarios.reports`, never the other way."""
