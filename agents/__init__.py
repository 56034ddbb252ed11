"""Policies for safenav tasks: scripted baselines now; SB3 training and policy files later."""

from safenav.agents.scripted import GoalSeeker, RandomPolicy, make_scripted

__all__ = ["GoalSeeker", "RandomPolicy", "make_scripted"]
