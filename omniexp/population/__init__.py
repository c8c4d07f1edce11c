"""Population training: K compatible runs (seeds, reward coefficients, noise, learning rates)
trained in one process, in lockstep, with stacked weights; each writes its own run directory."""
