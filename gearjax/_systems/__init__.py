"""The systems layer: `base.AbstractSystem`, the interface every analysis speaks to, and its
implementations (`gear.GearSystem`, `forced.ForcedSystem`). Imports only `_core`.
"""
