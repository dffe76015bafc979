"""Bundled autopilot: guidance and control only, no sockets (see its own issue)."""
