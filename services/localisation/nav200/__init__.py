"""SICK NAV200 protocol: tables (``tables``), pure codec (``codec``), serial driver (``driver``)."""
