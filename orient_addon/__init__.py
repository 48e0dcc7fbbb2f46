"""Orient Blender add-on (the thin bpy layer)."""
