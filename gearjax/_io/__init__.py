"""The top layer: the command line (`cli`) and the demo (`demo`).
"""
