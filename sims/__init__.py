"""sims: command line, builds, benchmarks, figures and (later) the co-simulation master."""
