"""Layer 2 — hydrodynamics: mobility tensors (dense reference), matrix-free numba and FMM products,
the dispatcher, and the Lanczos square root for thermal noise.  Depends only on units and errors.
"""
