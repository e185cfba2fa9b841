"""Operator commands: ``forkfleet goal | mission | cancel | estop | status``, talking to the dispatcher."""
