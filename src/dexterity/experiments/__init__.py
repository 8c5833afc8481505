"""The paper's experiments and ours, each one resumable function built on planning, rl and cluster."""
