"""Layer 3 — the engine: the equation of motion dr/dt = H·F, integrators, noise, frozen/rigid kinematics,
and :class:`~openmm_sedim.engine.simulation.SedimentationSimulation`.
"""
