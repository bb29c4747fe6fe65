"""gearjax: nonlinear dynamics of a spur gear pair with backlash, time-varying mesh
stiffness and pitch deviation, in JAX.

Float64 is switched on when gearjax is imported (``jax_enable_x64``), because the
engine's accuracy target (1e-8) is beyond float32. To opt out, set the environment
variable ``GEARJAX_X64=0`` before importing.

The CPU's cores are exposed as JAX devices when gearjax is imported before JAX has started
(``GEARJAX_CPU_DEVICES=N`` sets how many, 1 turns it off), and batches are spread over the
devices (docs/scaling.md).

Compiled programs are kept on disk (JAX's persistent compilation cache) so that a second
run, another process or a notebook kernel does not compile the engine again (each analysis
embeds it; compiling it takes seconds on a CPU). The cache lives in
``$GEARJAX_CACHE_DIR`` or ``~/.cache/gearjax/jax-<jax version>-<host>`` (split by machine:
a cluster's nodes may differ in CPU features); set ``GEARJAX_COMPILATION_CACHE=0`` to turn
it off. A cache directory you set for JAX yourself (``JAX_COMPILATION_CACHE_DIR``) is left
as it is.
"""

import os as _os


def _cpu_devices():
    """Expose the CPU cores as JAX devices (before JAX starts its backends), so a batch is
    spread over all of them: XLA runs one program on about one core, and the engine's
    batches split cleanly (`gearjax._core.engine.sharded`). ``GEARJAX_CPU_DEVICES=N`` sets the
    count (1: off); a count already in ``XLA_FLAGS`` is left as it is. No effect on GPUs."""
    flags = _os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return None
    import sys

    if "jax" in sys.modules:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return None
    want = _os.environ.get("GEARJAX_CPU_DEVICES")
    try:
        n = int(want) if want else len(_os.sched_getaffinity(0))
    except (ValueError, AttributeError):
        n = _os.cpu_count() or 1
    if n > 1:
        _os.environ["XLA_FLAGS"] = (flags + f" --xla_force_host_platform_device_count={n}").strip()
    return n


_cpu_devices()

import jax as _jax  # noqa: E402

if _os.environ.get("GEARJAX_X64", "1") != "0":
    _jax.config.update("jax_enable_x64", True)


def _compilation_cache():
    from typing import Any, cast

    # jax sets its flags on Config at run time: its type stubs do not list them
    set_by_user = cast(Any, _jax.config).jax_compilation_cache_dir
    if _os.environ.get("GEARJAX_COMPILATION_CACHE", "1") == "0" or set_by_user:
        return None
    import platform
    import re

    path = _os.environ.get("GEARJAX_CACHE_DIR")
    if not path:
        base = (_os.environ.get("XDG_CACHE_HOME")
                or _os.path.join(_os.path.expanduser("~"), ".cache"))
        host = re.sub(r"[^A-Za-z0-9_.-]", "_", platform.node() or "host")
        path = _os.path.join(base, "gearjax", f"jax-{_jax.__version__}-{host}-{platform.machine()}")
    try:
        _os.makedirs(path, exist_ok=True)
    except OSError:  # a read-only home: run without the cache
        return None
    _jax.config.update("jax_compilation_cache_dir", path)
    _jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


_cache_dir = _compilation_cache()

from ._core import pitch  # noqa: E402,F401  (gj.pitch)
from ._systems import gear as _gear  # noqa: E402,F401  (registers gj.Model and gj.GearPair as systems)
from ._systems.gear import GearSystem as GearSystem  # noqa: E402
from ._systems.base import AbstractSystem as AbstractSystem  # noqa: E402
from ._systems.capabilities import AbstractClearances as AbstractClearances  # noqa: E402
from ._systems.capabilities import AbstractDenseOutput as AbstractDenseOutput  # noqa: E402
from ._systems.capabilities import AbstractDeviceStepper as AbstractDeviceStepper  # noqa: E402
from ._systems.capabilities import AbstractMeshing as AbstractMeshing  # noqa: E402
from ._systems.capabilities import AbstractObservable as AbstractObservable  # noqa: E402
from ._systems.capabilities import AbstractRefinable as AbstractRefinable  # noqa: E402
from ._systems.capabilities import AbstractSolved as AbstractSolved  # noqa: E402
from ._systems.capabilities import AbstractValueBatching as AbstractValueBatching  # noqa: E402
from ._systems.capabilities import AbstractVariableSpeed as AbstractVariableSpeed  # noqa: E402
from ._systems.capabilities import Clearance as Clearance  # noqa: E402
from . import presets  # noqa: E402,F401  (gj.presets)
from ._analyses.basins import basin_entropy as basin_entropy  # noqa: E402
from ._analyses.basins import basin_fractions as basin_fractions  # noqa: E402
from ._analyses.basins import basins as basins  # noqa: E402
from ._analyses.basins import RunnerSettings as RunnerSettings  # noqa: E402
from ._analyses.basins import uncertainty_exponent as uncertainty_exponent  # noqa: E402
from ._analyses.bifurcation import bifurcation as bifurcation  # noqa: E402
from ._io.files import load as load  # noqa: E402
from ._systems.base import parameter_names as parameter_names  # noqa: E402
from ._io.files import save as save  # noqa: E402
from ._analyses.bifurcation import sweep as sweep  # noqa: E402
from ._systems.base import with_parameter as with_parameter  # noqa: E402
from ._analyses.continuation import continue_orbit as continue_orbit  # noqa: E402
from ._analyses.continuation import switch_branch as switch_branch  # noqa: E402
from ._analyses.diagnostics import Spectrum as Spectrum  # noqa: E402
from ._analyses.diagnostics import shaft_orders as shaft_orders  # noqa: E402
from ._analyses.diagnostics import spectrum as spectrum  # noqa: E402
from ._core.engine import Iterates as Iterates  # noqa: E402
from ._core.engine import Solver as Solver  # noqa: E402
from ._core.status import Status as Status  # noqa: E402
from ._core.status import status_names as status_names  # noqa: E402
from ._core.engine import Trajectory as Trajectory  # noqa: E402
from ._core.engine import auto_substeps as auto_substeps  # noqa: E402
from ._core.engine import iterate as iterate  # noqa: E402
from ._core.engine import macro_map as macro_map  # noqa: E402
from ._core.engine import mesh_map as mesh_map  # noqa: E402
from ._core.engine import simulate as simulate  # noqa: E402
from ._identification.fit import FREE_FIELDS as FREE_FIELDS  # noqa: E402
from ._identification.fit import Fit as Fit  # noqa: E402
from ._identification.fit import first_guess as first_guess  # noqa: E402
from ._identification.fit import fit as fit  # noqa: E402
from ._systems.forced import ForcedSystem as ForcedSystem  # noqa: E402
from ._core.gearpair import GearPair as GearPair  # noqa: E402
from ._core.rotorbearing import RotorBearing as RotorBearing  # noqa: E402
from ._core.bearings import Bearing as Bearing  # noqa: E402
from ._core.bearings import RotorBearingPair as RotorBearingPair  # noqa: E402
from ._systems.rotorbearing import RotorBearingSystem as RotorBearingSystem  # noqa: E402
from ._identification.record import TERecord as TERecord  # noqa: E402
from ._identification.record import load_record as load_record  # noqa: E402
from ._identification.record import load_encoders as load_encoders  # noqa: E402
from ._identification.record import synthetic_record as synthetic_record  # noqa: E402
from ._analyses.stability import Floquet as Floquet  # noqa: E402
from ._analyses.stability import Lyapunov as Lyapunov  # noqa: E402
from ._analyses.stability import PeriodicOrbit as PeriodicOrbit  # noqa: E402
from ._analyses.tracking import track_attractors as track_attractors  # noqa: E402
from ._design import operating_map as operating_map  # noqa: E402
from ._design import assess_map as assess_map  # noqa: E402
from ._design import tolerance_study as tolerance_study  # noqa: E402
from ._design import shock_robustness as shock_robustness  # noqa: E402
from ._design import recovery_time as recovery_time  # noqa: E402
from ._design import run_up as run_up  # noqa: E402
from ._design import load_step as load_step  # noqa: E402
from ._design import Diagnosis as Diagnosis  # noqa: E402
from ._design import Signature as Signature  # noqa: E402
from ._design import diagnose as diagnose  # noqa: E402
from ._design import signature as signature  # noqa: E402
from ._design import synthetic_encoders as synthetic_encoders  # noqa: E402
from ._analyses.stability import find_periodic_orbit as find_periodic_orbit  # noqa: E402
from ._analyses.stability import floquet as floquet  # noqa: E402
from ._analyses.stability import largest_lyapunov as largest_lyapunov  # noqa: E402
from ._analyses.stability import lyapunov_spectrum as lyapunov_spectrum  # noqa: E402
from ._analyses.sections import Motion as Motion  # noqa: E402
from ._analyses.sections import Section as Section  # noqa: E402
from ._analyses.sections import analyse_points as analyse_points  # noqa: E402
from ._analyses.sections import classify as classify  # noqa: E402
from ._analyses.sections import poincare as poincare  # noqa: E402
from ._core.gearpair import stiffness_from_contact_ratio as stiffness_from_contact_ratio  # noqa: E402
from ._core.geometry import GearGeometry as GearGeometry  # noqa: E402
from ._core.geometry import UndercutWarning as UndercutWarning  # noqa: E402
from ._core.geometry import iso6336_stiffness as iso6336_stiffness  # noqa: E402
from ._core.geometry import mesh_stiffness_waveform as mesh_stiffness_waveform  # noqa: E402
from ._core.geometry import pitch_tolerances as pitch_tolerances  # noqa: E402
from ._core.geometry import stiffness_harmonics as stiffness_harmonics  # noqa: E402
from ._core.model import SI as SI  # noqa: E402
from ._core.model import Model as Model  # noqa: E402
from ._core.pitch import combination_period as combination_period  # noqa: E402
from ._core.pitch import mesh_errors as mesh_errors  # noqa: E402

from ._version import __version__  # noqa: E402,F401


def __getattr__(name):
    # gj.plot is imported on first use, so `import gearjax` does not pull in matplotlib;
    # gj.internal too (the internal API, above the design layer: the package never uses it)
    if name in ("plot", "internal"):
        import importlib

        return importlib.import_module("." + name, __name__)
    raise AttributeError(f"module 'gearjax' has no attribute {name!r}")
