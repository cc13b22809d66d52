"""artcg: assisted real-time content generation of stylised virtual hair.

Pipeline stages, one module each, data flowing one way:
mesh -> quads -> loops -> strands -> scalp / selection (generative input) -> dataset.
"""

__version__ = "0.1.0"

from .config import ConfigError, load_config
from .dataset import Dataset, extract, load_dataset, save_dataset
from .mesh import HairMesh, MeshError, load_mesh
from .quads import recover_quads

__all__ = [
    "ConfigError", "Dataset", "HairMesh", "MeshError", "extract", "load_config",
    "load_dataset", "load_mesh", "recover_quads", "save_dataset", "__version__",
]
