"""The dispatcher process: fleet state from liveliness and status (``fleet``), goals and missions (``service``)."""
