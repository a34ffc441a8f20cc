"""autoint: fast neural volume rendering by automatic integration (AutoInt, CVPR 2021)."""

__version__ = "0.1.0"
