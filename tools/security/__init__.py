"""Identities, certificates and the router's access control for a fleet (``forkfleet security``)."""
