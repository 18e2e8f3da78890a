"""Starting Warp quietly and resolving device names."""

from __future__ import annotations

import os
import sys
import tempfile

__all__ = ["init_warp", "available_devices"]

_native_messages = ""


def init_warp() -> str:
    """Initialise Warp once, without its banner; returns what its native code printed on stderr.

    On a machine without an NVIDIA driver Warp's C++ side prints a warning straight to file
    descriptor 2, which would break the one-line error contract of the CLI and clutter every
    CPU run; it is captured here and only reported when a CUDA device is asked for.
    """
    global _native_messages
    import warp as wp

    if wp.config.log_level < wp.LOG_WARNING:
        wp.config.log_level = wp.LOG_WARNING
    from warp._src import context

    if context.runtime is not None:  # already initialised (by us or by the caller)
        return _native_messages
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as capture:
        os.dup2(capture.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        _native_messages = capture.read().decode(errors="replace").strip()
    return _native_messages


def available_devices() -> list[str]:
    """Names of the Warp devices of this machine, e.g. ['cpu', 'cuda:0']."""
    import warp as wp

    init_warp()
    return [str(d) for d in wp.get_devices()]
