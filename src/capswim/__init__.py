"""capswim: an elastic capsule damaged by a squirmer swimming inside it, in Stokes flow."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("capswim")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .mesh import Mesh, Topology, icosphere

__all__ = ["__version__", "Mesh", "Topology", "icosphere"]
