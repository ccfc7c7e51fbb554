"""Layer 7 — applications: the run job (``openmm-sedim run``), the sweep engine (``openmm-sedim sweep``) and the command line.
"""
