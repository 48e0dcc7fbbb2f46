"""Position trackers: posture + pelvis acceleration → pelvis world path."""
