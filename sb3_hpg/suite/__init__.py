"""
``sb3-hpg suite`` / ``sb3-hpg report``: a grid of rl-zoo3 training runs executed as Ray tasks (resumable,
retried), and the rliable report of a results folder.
"""
