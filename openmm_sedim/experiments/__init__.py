"""Layer 6 — experiments: single-filament sweeps and thresholds, stability, pairs, bundles (in memory).
"""
