"""The PLC actuation process: the register map (``registers``), the Modbus RTU link (``link``), the service."""
