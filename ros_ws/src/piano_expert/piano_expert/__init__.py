"""The scripted pianist: planning from the fingering, IK acting, the forearm model and search,
expert_node."""
