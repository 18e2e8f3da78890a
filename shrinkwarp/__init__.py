"""shrinkwarp: shrinkage-induced fragmentation of thin layers, simulated with NVIDIA Warp."""

__version__ = "0.1.0"
__all__ = ["__version__"]
