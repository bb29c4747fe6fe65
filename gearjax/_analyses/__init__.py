"""The analyses: sections and motions, stability, bifurcation diagrams and sweeps, basins,
continuation, tracking, spectra. They reach a system only through `_systems.base`.
"""
