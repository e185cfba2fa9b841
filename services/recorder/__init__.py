"""The recorder process: every topic to MCAP (``writer``: pure, any byte stream; ``service``: the bus side)."""
