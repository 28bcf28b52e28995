"""The path a GLSL device times: image -> GL texture -> host (its own context)."""

from __future__ import annotations

from gpgpu.workloads.interop.pictures import gl_texture_launch

IMPLEMENTATIONS = {"image-gl-texture": gl_texture_launch}
UNSUPPORTED: dict[str, str] = {}
