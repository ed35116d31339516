"""Agents: action-category memories, DTW categorisation and the paper's update rules."""
