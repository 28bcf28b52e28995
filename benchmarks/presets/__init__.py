"""Matrix presets (TOML). Installed as gpgpu/presets/ (setup.py); read by gpgpu.harness.matrix."""
