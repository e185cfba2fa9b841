"""A NAV200 that answers with real bytes: the protocol state machine (``emulator``) behind a pty or TCP port."""
