"""The graph's plumbing: topic names and types, QoS, GoalWindow and parameter conversions,
player topics, the logged process runner and launch files. No package imports another for these."""
