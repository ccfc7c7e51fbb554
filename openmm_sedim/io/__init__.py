"""Layer 4 — input/output: atomic files, checkpoints, the H5MD writer and reader, reporters, run directories.
"""
