"""Embodied agents: a controller network wired to a registered body, its files, training by
critical learning (resumable) and rollouts ([the protocol: embodied agents][embodied-agents])."""
