"""artcg: assisted real-time content generation of stylised virtual hair.

Pipeline stages, one module each, data flowing one way:
mesh -> quads -> loops -> strands -> scalp / selection (generative input) -> dataset
-> kernels / gplvm (GP-LVM) -> model (strands in mesh units, model file) -> evaluate, plots.
"""

__version__ = "0.1.0"

from .config import ConfigError, load_config
from .dataset import Dataset, extract, load_dataset, save_dataset
from .mesh import HairMesh, MeshError, load_mesh
from .quads import recover_quads
from .gplvm import GPLVMError
from .model import HairModel, load_model, save_model, train_model

__all__ = [
    "ConfigError", "Dataset", "GPLVMError", "HairMesh", "HairModel", "MeshError", "extract", "load_config",
    "load_dataset", "load_mesh", "load_model", "recover_quads", "save_dataset", "save_model", "train_model",
    "__version__",
]
