"""The paper's equations, one module per group: cone friction and the oil film (eqs. 1–2), the chamfers
(eqs. 3–7), the drag (eq. 8), the hydraulics (eqs. 9–11), the excitation tool (eqs. 12–13), the sleeve's
detent and end stops, and the contact blocks the compiled step is made of (``contacts``). Pure compiled
functions of the scalars they are given; the step (:mod:`dctsim.plant.dynamics`) reads and writes the
state."""
