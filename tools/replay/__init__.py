"""MCAP → Rerun: reading recordings (``read``, ``frames``, ``fast``), the view (``view``), the CLI (``main``)."""
