"""Headless renders (matplotlib Agg): shaded meshes, contact sheets, videos."""

from .mesh import draw_mesh, render_panels  # noqa: F401
