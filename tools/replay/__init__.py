"""MCAP → Rerun: reading recordings (``read``), building columns and the blueprint (``rerun_out``), the CLI."""
