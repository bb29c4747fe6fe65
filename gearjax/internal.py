"""The internal API: the names the design layer builds on, and an extension writer (a new
system, a new analysis) may build on too, in the manner of ``equinox.internal``.

**Stability.** Internal: these names are documented and tested, but they
may change between minor versions of gearjax, without a deprecation period. The public
API (``gj.*``) is what stays. The capability classes themselves are public
(``gj.AbstractClearances`` and the others); the seam functions that call them are here.
Everything here is defined in a subpackage of gearjax and re-exported; the package itself
imports them from there, never from this module (this module sits above the design layer in
the layers of docs/architecture.md).

**The basin runner** (`gearjax._analyses.basins`):

- `Runner`: batches of initial states through the early-stopping brute force, on one fate
  grid and one attractor catalogue (the engine of `gj.basins`, `gj.track_attractors`,
  `gj.operating_map`, the shock studies).
- `Catalogue`: the confirmed attractors of a run (label, periods, clusters, λ_max, section
  points), serialisable to JSON and back.
- `box_grid`: the fate grid of a run from given states (cells of a given size over their
  bounding box, doubled).
- `check_section`: checks a section name ('macro' or 'micro') for a method.
- `ic_coords`, `point_vars`: initial states and attractor points as dataset coordinates and
  variables.
- `DIVERGED_FATE`, `UNRESOLVED_FATE`: the fate codes of a diverged and of an unresolved state.
- `settings_from`: the `gj.RunnerSettings` a function runs with, from its ``settings=``,
  plain keywords and deprecated flat keywords (the DeprecationWarning given in one place).
- `resolve_settings`: a `gj.RunnerSettings` resolved for one system and number of states.
- `ResolvedSettings`: its result (meshes in section steps, ``batch`` and ``n_keep`` filled
  in), the ``attrs["settings"]`` of the results.

**Attractor tracking** (`gearjax._analyses.tracking`):

- `Tracker`: attractors followed across parameter values (global identities, events).
- `value_fates`, `seeded_fates`: the first and the second wave of the tracking at one value.
- `match_attractors`: one-to-one matching of attractors of neighbouring values.
- `check_tracking`: checks the tracking options (seeds, distances).
- `tracking_states`: the fixed initial states of a tracking run (ics or a grid).
- `fixed_step_of_values`: one automatic fixed step for the systems of every value.

**Sections and identification:**

- `clusters`: single-linkage clusters of point sets on a section (`gj.classify`'s).
- `mesh_layout`: the meshes of a transmission-error record (samples per mesh, first whole
  mesh, count).

**Shared analysis plumbing** (`gearjax._analyses.common`, `gearjax._core.distributed`):

- `Progress`: the progress bar the long analyses print.
- `ChunkStore`: finished chunks of a long run on disk, for resuming.
- `result_attrs`: the attributes every result records (kind, system, version, …).
- `describe`: the description of a system that results record.
- `initial_states`: initial states checked, or drawn from a system's default box.
- `check_values`, `check_step_tol`: checks of a parameter's values and of ``step_tol``.
- `client_from`, `check_client`, `as_completed_chunks`: a Dask client from a scheduler
  address, its check, and chunks computed on it as they finish.

**The engine's iteration entry points** (`gearjax._core.engine`):

- `resolve`: a model and solver as the engine takes them (substeps chosen).
- `check_state`, `finite_single`: the state checks of the engine.
- `iterate_jit`: `gj.iterate` without its checks, compiled; `mesh_count` gives its ``n``.
- `iterate_impl`: its body, with coefficient tables made elsewhere.
- `Tables`, `tables`: the coefficient tables of a model's mesh.
- `window`: a transient and then recorded meshes, in one loop.
- `dense`, `dense_smooth`: dense samples within meshes (exact, smoothed switch).
- `sharded`, `devices`, `inside_manual_mesh`: a batch spread over the devices.
- `pow2ceil`: the smallest power of two at least x (padded batch sizes).

**The system base helpers** (`gearjax._systems`):

- `as_system`: a system, a `gj.Model` or a `gj.GearPair` as an `AbstractSystem`.
- `check_parameter`, `parameter_setter`: a parameter name checked; a function setting it.
- `naming`: what names a system's parameters (the system, or its family's naming object,
  with the same members: one mechanism).
- `common_solver`: the one solver of several systems.
- `auto_fixed_step`, `with_steps`: the automatic fixed step of a `gj.ForcedSystem`, and
  the system with a given number of steps per period.
- `PAIR_SCALARS`: the scalar parameters of a `gj.GearPair`.
- `Setter`: sets one parameter inside a traced computation (a path to its leaf).

**The seam of the capabilities** (`gearjax._systems.capabilities`): what an analysis calls
so that a system with or without a capability gets the right thing.

- `require`, `has`: a system checked for a capability (a TypeError naming the one
  missing); whether it declares one. `CAPABILITIES`: the capability classes by name.
- `contact_block`: n steps of a batch with the contact statistics (the clearances' rows
  side by side; NaN without clearances); `contact_points`: the same for section points.
- `contact_columns`: the names of those columns; `GEAR_MESH`: the gear mesh's clearance.
- `observe`: the observable at states (the first component without one).
- `swing`, `step_extremes`: the observable's amplitude over a window, and its extremes
  over one step.
- `stepper`: the device loop's (prep, fn) of a system.
- `plan_values`, `sections_of_values`, `prewarm_after`: several parameter values per call.
"""

from ._analyses.basins import DIVERGED_FATE as DIVERGED_FATE
from ._analyses.basins import UNRESOLVED_FATE as UNRESOLVED_FATE
from ._analyses.basins import Catalogue as Catalogue
from ._analyses.basins import Runner as Runner
from ._analyses.basins import box_grid as box_grid
from ._analyses.basins import check_section as check_section
from ._analyses.basins import ic_coords as ic_coords
from ._analyses.basins import point_vars as point_vars
from ._analyses.basins.runner import ResolvedSettings as ResolvedSettings
from ._analyses.basins.runner import resolve_settings as resolve_settings
from ._analyses.basins.settings import settings_from as settings_from
from ._analyses.common import ChunkStore as ChunkStore
from ._analyses.common import Progress as Progress
from ._analyses.common import check_step_tol as check_step_tol
from ._analyses.common import check_values as check_values
from ._analyses.common import describe as describe
from ._analyses.common import initial_states as initial_states
from ._analyses.common import result_attrs as result_attrs
from ._analyses.sections import clusters as clusters
from ._analyses.tracking import Tracker as Tracker
from ._analyses.tracking import check_tracking as check_tracking
from ._analyses.tracking import fixed_step_of_values as fixed_step_of_values
from ._analyses.tracking import match_attractors as match_attractors
from ._analyses.tracking import seeded_fates as seeded_fates
from ._analyses.tracking import tracking_states as tracking_states
from ._analyses.tracking import value_fates as value_fates
from ._core.distributed import as_completed_chunks as as_completed_chunks
from ._core.distributed import check_client as check_client
from ._core.distributed import client_from as client_from
from ._core.engine import Tables as Tables
from ._core.engine import check_state as check_state
from ._core.engine import dense as dense
from ._core.engine import dense_smooth as dense_smooth
from ._core.engine import devices as devices
from ._core.engine import finite_single as finite_single
from ._core.engine import inside_manual_mesh as inside_manual_mesh
from ._core.engine import iterate_impl as iterate_impl
from ._core.engine import iterate_jit as iterate_jit
from ._core.engine import mesh_count as mesh_count
from ._core.engine import pow2ceil as pow2ceil
from ._core.engine import resolve as resolve
from ._core.engine import sharded as sharded
from ._core.engine import tables as tables
from ._core.engine import window as window
from ._identification.fit import mesh_layout as mesh_layout
from ._systems.base import Setter as Setter
from ._systems.base import as_system as as_system
from ._systems.base import check_parameter as check_parameter
from ._systems.base import common_solver as common_solver
from ._systems.base import naming as naming
from ._systems.base import parameter_setter as parameter_setter
from ._systems.capabilities import CAPABILITIES as CAPABILITIES
from ._systems.capabilities import GEAR_MESH as GEAR_MESH
from ._systems.capabilities import contact_block as contact_block
from ._systems.capabilities import contact_columns as contact_columns
from ._systems.capabilities import contact_points as contact_points
from ._systems.capabilities import has as has
from ._systems.capabilities import observe as observe
from ._systems.capabilities import plan_values as plan_values
from ._systems.capabilities import prewarm_after as prewarm_after
from ._systems.capabilities import require as require
from ._systems.capabilities import sections_of_values as sections_of_values
from ._systems.capabilities import step_extremes as step_extremes
from ._systems.capabilities import stepper as stepper
from ._systems.capabilities import swing as swing
from ._systems.forced import auto_fixed_step as auto_fixed_step
from ._systems.forced import with_steps as with_steps
from ._systems.gear import PAIR_SCALARS as PAIR_SCALARS
