"""A plain copy kernel: the memory-bandwidth yardstick of the benchmark (``shrinkwarp bench``)."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def copy_vec4(src: wp.array(dtype=wp.vec4), dst: wp.array(dtype=wp.vec4)):
    """dst[i] = src[i], 16 bytes read and 16 written per thread."""
    i = wp.tid()
    dst[i] = src[i]
