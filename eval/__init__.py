"""Evaluation of safenav policies: rollouts, plots and the command line (harness: issue 5)."""
