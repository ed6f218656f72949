"""Run lavl-runtime model blobs from Python.

``lavl.Policy.load("models/antmaze-medium.bin")`` validates a blob exactly as the Rust runtime
does (the same checks, errors and messages) and computes with the same kernels, so its actions
are the runtime's bit for bit. ``python -m lavl.ogbench_eval`` evaluates a blob in OGBench's own
environments. See python/README.md.
"""

from ._lavl import FORMAT_VERSION, LoadError, Policy, StepError

__all__ = ["FORMAT_VERSION", "LoadError", "Policy", "StepError"]
