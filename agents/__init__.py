"""Policies for safenav tasks: scripted baselines now; SB3 training and policy files later."""

from safenav.agents.scripted import GoalSeeker, RandomPolicy, WallHugger, make_scripted

__all__ = ["GoalSeeker", "RandomPolicy", "WallHugger", "make_scripted"]
