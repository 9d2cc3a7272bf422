"""Validation and benchmark reports (HTML and figures) built from saved runs.

Layer: reports <- calib <- datasets <- forward; nothing below imports it.
"""
