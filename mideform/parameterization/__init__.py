"""What the optimiser moves (``--param``): the interface and registry (``parameterization.py``),
one module per kind (``jacobians.py``, ``offsets.py``, ``normals.py``, ``normals_scale.py``) and the
run's constraints (``constraints.py``: region, anchors, symmetry). Importing the package enters the
four kinds."""
# each enters itself in PARAMETERIZATIONS, in this order (the choices of --param)
from . import jacobians  # noqa: F401, I001
from . import offsets  # noqa: F401
from . import normals  # noqa: F401
from . import normals_scale  # noqa: F401
from .parameterization import PARAMETERIZATIONS, ParameterizationKind, build_parameterization, settings_of

__all__ = ["PARAMETERIZATIONS", "ParameterizationKind", "build_parameterization", "settings_of"]
