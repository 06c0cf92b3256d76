"""oslecs: animate and render crowds of skeleton-animated characters."""

from .errors import ApiError, FormatError, FormatWarning, OslecsError
from .evaluate import Pose, evaluate
from .formats import load
from .humanoid import humanoid
from .layers import blend1d
from .masks import JointMask
from .model import Clip, Material, Model, Primitive, Skeleton, SkinnedMesh, Texture
from .world import World

__version__ = "0.1.0"

__all__ = [
    "ApiError", "Clip", "FormatError", "FormatWarning", "Material", "Model", "OslecsError", "Primitive", "Skeleton",
    "SkinnedMesh", "Texture", "World", "Pose", "evaluate", "load", "JointMask", "blend1d", "humanoid",
]
