"""The Qt window: a thin layer over the same functions the CLI calls (top layer; nothing imports it)."""
