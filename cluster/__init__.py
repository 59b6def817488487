"""Where and how dexray runs: cluster lifecycle, CLI, config, run directories, metrics, the bus."""
