"""artcg: assisted real-time content generation of stylised virtual hair.

One sub-package per pipeline stage, data flowing one way (tests/test_layers.py holds it):

- ``geometry``: mesh -> quads -> loops -> strands, the scalp and its repair, hair cards, material
- ``extraction``: selection onto the root grid (generative input), datasets, synthetic truth, fidelity
- ``model``: kernels, GP-LVM / Bayesian GP-LVM, training, representation, manifold, model files, ONNX export
- ``runtime``: the decoder file, the one generator behind every host, the output writers (numpy +
  onnxruntime only)
- ``hosts``: the ``artcg`` command, the browser explorer, the experiment, the activity log, previews

over ``config`` and ``files``. The names below are imported on first use, so ``import artcg`` in a
host application loads neither torch nor trimesh.
"""

__version__ = "0.1.0"

_EXPORTS = {
    "ConfigError": "config", "load_config": "config",
    "Dataset": "extraction.dataset", "extract": "extraction.dataset", "load_dataset": "extraction.dataset",
    "save_dataset": "extraction.dataset",
    "HairMesh": "geometry.mesh", "MeshError": "geometry.mesh", "load_mesh": "geometry.mesh",
    "recover_quads": "geometry.quads",
    "GPLVMError": "model.gp",
    "HairModel": "model.hair_model", "load_model": "model.hair_model", "save_model": "model.hair_model",
    "train_model": "model.training",
    "export_decoder": "model.export",
    "Runtime": "runtime.decoder",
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
