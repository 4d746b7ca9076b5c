"""One UAV's brain: two fuzzy rule bases, the TD(lambda) learner and the policy pair that co-evolves."""
