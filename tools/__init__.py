"""forkfleet tools: the ``forkfleet`` CLI, paper reproduction, Monte Carlo and benchmarks."""
