"""forkfleet services: one package per process."""
