"""Mocap readers: files → :class:`core.clip.Clip` (truth motion)."""
