"""Layer 2 — the physical model: OpenMM forces and their NumPy twins, beam modes, imposed shapes,
initial positions, and :class:`~openmm_sedim.model.build.Model` (System + Topology + positions).
"""
