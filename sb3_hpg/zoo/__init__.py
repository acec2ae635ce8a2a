"""rl-zoo3 integration: the ``sb3-hpg`` command line (train / enjoy / record-video / optimize / plot)."""
