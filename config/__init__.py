"""Shipped YAML: airframes, ``scenarios/``, example ``missions/``.

This directory is the editable source; it is installed as the package ``autopilot.data``
(see setup.py) and read through :func:`autopilot.config.packaged_path`.
"""
