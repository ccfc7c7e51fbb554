"""Layer 1 — configuration: frozen, validated dataclasses loaded from TOML, presets, the generated reference.
"""
