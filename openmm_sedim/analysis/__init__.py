"""Layer 5 — analysis: pure observables of trajectories, the ``analyze`` pipeline, its tables and plots.
"""
