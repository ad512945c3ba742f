"""The training engine: image pool, schedules, checkpoints, the trainer."""
