"""Pieces every service shares: Zenoh configuration and runtime, health counters, the loop timer."""
