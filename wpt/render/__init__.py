"""The renderer: the path-tracing kernel (:mod:`wpt.render.kernel`) and the host side that uploads a
scene and runs it (:mod:`wpt.render.renderer`: :class:`Renderer`, :func:`render`)."""

from wpt.render.renderer import Renderer, RenderResult, render

__all__ = ["Renderer", "RenderResult", "render"]
