"""Adapters: each owns one resource (MAVLink link, camera, detector runtime,
Zenoh session, MCAP file) as an async context manager, and holds no
mathematics; that lives in :mod:`onboard.core`.
"""
