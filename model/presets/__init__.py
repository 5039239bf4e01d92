"""Built-in scene presets (TOML)."""
