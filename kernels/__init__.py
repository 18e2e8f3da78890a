"""Warp kernels of shrinkwarp (installed as ``shrinkwarp.kernels``; imports only warp)."""
