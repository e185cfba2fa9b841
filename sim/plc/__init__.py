"""A PLC emulator: the 10 ms cycle with motors and watchdog (``model``) behind a pymodbus RTU server (``server``)."""
