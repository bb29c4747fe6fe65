"""Identification: measured transmission-error records and fitting a gear pair to them.
"""
