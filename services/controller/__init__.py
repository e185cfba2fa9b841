"""The controller process; its control law lives in ``law`` (pure) and ``params``."""
