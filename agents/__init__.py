"""Policies (analytic baselines and PPO), training and evaluation."""
