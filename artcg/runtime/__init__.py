"""The runtime, numpy + onnxruntime only: the decoder file, the one generator every host makes its hair with, and the writers of its output formats."""

from .decoder import Runtime  # noqa: F401  (hosts: from artcg.runtime.decoder import Runtime)
