"""gearjax: nonlinear dynamics of a spur gear pair with backlash, time-varying mesh
stiffness and pitch deviation, in JAX.

Float64 is switched on when gearjax is imported (``jax_enable_x64``), because the
engine's accuracy target (1e-8) is beyond float32. To opt out, set the environment
variable ``GEARJAX_X64=0`` before importing.
"""

import os as _os

import jax as _jax

if _os.environ.get("GEARJAX_X64", "1") != "0":
    _jax.config.update("jax_enable_x64", True)

from . import _pitch as pitch  # noqa: E402
from . import _system  # noqa: E402,F401  (the one system interface of the analyses)
from . import presets  # noqa: E402
from ._basins import basin_entropy as basin_entropy  # noqa: E402
from ._basins import basin_fractions as basin_fractions  # noqa: E402
from ._basins import basins as basins  # noqa: E402
from ._basins import uncertainty_exponent as uncertainty_exponent  # noqa: E402
from ._bifurcation import bifurcation as bifurcation  # noqa: E402
from ._bifurcation import load as load  # noqa: E402
from ._bifurcation import parameter_names as parameter_names  # noqa: E402
from ._bifurcation import save as save  # noqa: E402
from ._bifurcation import sweep as sweep  # noqa: E402
from ._bifurcation import with_parameter as with_parameter  # noqa: E402
from ._continuation import continue_orbit as continue_orbit  # noqa: E402
from ._continuation import switch_branch as switch_branch  # noqa: E402
from ._diagnostics import Spectrum as Spectrum  # noqa: E402
from ._diagnostics import shaft_orders as shaft_orders  # noqa: E402
from ._diagnostics import spectrum as spectrum  # noqa: E402
from ._engine import Iterates as Iterates  # noqa: E402
from ._engine import Solver as Solver  # noqa: E402
from ._engine import Trajectory as Trajectory  # noqa: E402
from ._engine import auto_substeps as auto_substeps  # noqa: E402
from ._engine import iterate as iterate  # noqa: E402
from ._engine import macro_map as macro_map  # noqa: E402
from ._engine import mesh_map as mesh_map  # noqa: E402
from ._engine import simulate as simulate  # noqa: E402
from ._fit import FREE_FIELDS as FREE_FIELDS  # noqa: E402
from ._fit import Fit as Fit  # noqa: E402
from ._fit import first_guess as first_guess  # noqa: E402
from ._fit import fit as fit  # noqa: E402
from ._forced import ForcedSystem as ForcedSystem  # noqa: E402
from ._gearpair import GearPair as GearPair  # noqa: E402
from ._record import TERecord as TERecord  # noqa: E402
from ._record import load_record as load_record  # noqa: E402
from ._record import synthetic_record as synthetic_record  # noqa: E402
from ._stability import Floquet as Floquet  # noqa: E402
from ._stability import Lyapunov as Lyapunov  # noqa: E402
from ._stability import PeriodicOrbit as PeriodicOrbit  # noqa: E402
from ._tracking import track_attractors as track_attractors  # noqa: E402
from ._stability import find_periodic_orbit as find_periodic_orbit  # noqa: E402
from ._stability import floquet as floquet  # noqa: E402
from ._stability import largest_lyapunov as largest_lyapunov  # noqa: E402
from ._stability import lyapunov_spectrum as lyapunov_spectrum  # noqa: E402
from ._sections import Motion as Motion  # noqa: E402
from ._sections import Section as Section  # noqa: E402
from ._sections import analyse_points as analyse_points  # noqa: E402
from ._sections import classify as classify  # noqa: E402
from ._sections import poincare as poincare  # noqa: E402
from ._gearpair import stiffness_from_contact_ratio as stiffness_from_contact_ratio  # noqa: E402
from ._model import SI as SI  # noqa: E402
from ._model import Model as Model  # noqa: E402
from ._pitch import combination_period as combination_period  # noqa: E402
from ._pitch import mesh_errors as mesh_errors  # noqa: E402

__version__ = "0.1.0"


def __getattr__(name):
    # gj.plot is imported on first use, so `import gearjax` does not pull in matplotlib
    if name == "plot":
        import importlib

        return importlib.import_module(".plot", __name__)
    raise AttributeError(f"module 'gearjax' has no attribute {name!r}")
