"""artcg: assisted real-time content generation of stylised virtual hair.

Pipeline stages, one module each, data flowing one way:
mesh -> quads -> loops -> strands -> scalp / selection (generative input) -> dataset
-> kernels / gplvm (GP-LVM) -> model (strands in mesh units, model file) -> decoder (ONNX)
-> runtime (numpy + onnxruntime only, for hosts).

Names below are imported on first use, so ``import artcg.runtime`` in a host
application loads neither torch nor trimesh.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "ConfigError": "config", "load_config": "config",
    "Dataset": "dataset", "extract": "dataset", "load_dataset": "dataset", "save_dataset": "dataset",
    "HairMesh": "mesh", "MeshError": "mesh", "load_mesh": "mesh",
    "recover_quads": "quads",
    "GPLVMError": "gp",
    "HairModel": "model", "load_model": "model", "save_model": "model", "train_model": "training",
    "export_decoder": "decoder",
    "Runtime": "runtime",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'artcg' has no attribute {name!r}")
    import importlib
    module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
    value = getattr(module, "export" if name == "export_decoder" else name)
    globals()[name] = value
    return value
