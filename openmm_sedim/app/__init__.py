"""Layer 7 — applications: the run job (``openmm-sedim run``) and the command line.
"""
