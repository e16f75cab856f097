"""wpt: a microfacet path tracer written with NVIDIA Warp kernels.

Public modules: :mod:`wpt.core.ndf` (the normal distribution functions), :mod:`wpt.core.bsdf`
(conductor and plastic BRDFs), :mod:`wpt.render.renderer` (the path tracer), :mod:`wpt.scene`
(scene files and the default roughness ladder), :mod:`wpt.io.images` (EXR/PNG).
"""

__version__ = "0.1.0"
