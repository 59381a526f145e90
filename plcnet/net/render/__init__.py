"""Pictures of nets: SVG drawn with our own layered layout, and Graphviz DOT text.

Both renderers take a `Net` and no file format: `highlight` maps transition names to a tag drawn
on them (the design layer marks global transitions G1..G9 with it).
"""

from plcnet.net.render.dot import render_dot
from plcnet.net.render.svg import render_svg

__all__ = ["render_dot", "render_svg"]
