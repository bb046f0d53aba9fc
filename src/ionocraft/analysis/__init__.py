"""Nonholonomic analysis of the ionocraft: Lie brackets, accessibility, linear controllability.

* :mod:`ionocraft.analysis.lie` -- brackets, iterated brackets and the Lie algebra rank
  condition of any control-affine system given symbolically; the paper's yaw bracket.
* :mod:`ionocraft.analysis.controllability` -- the hover linearisation of the simulator's own
  dynamics, its Kalman and Hautus controllability, and the 12-state model's accessibility.
* :mod:`ionocraft.analysis.symbolic` -- the simulator's ``rhs_into`` evaluated on SymPy
  symbols (the single source of every symbolic result here).

Everything is imported lazily by the caller; SymPy is a core dependency.
"""
