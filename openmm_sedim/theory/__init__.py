"""Layer 5 — theory: the paper's continuum (mode-space) theory of the relative velocity.
"""
