"""Viewers of the gateway's Zenoh diagnostics: ``fsgw dash`` (web) and ``fsgw top`` (terminal)."""
