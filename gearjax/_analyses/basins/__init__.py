"""Basins of attraction: batched brute force with early stopping, cell mapping, an attractor
catalogue and basin metrics (MODEL.md §6).

Everything reaches the system through `gearjax._systems.base.AbstractSystem`: *n steps of
the map from step k for a batch of states, with status*. One compiled shape serves a whole run: a
working set of ``batch`` trajectories advances one section step per call, and finished
trajectories are replaced from the queue of grid points (a stream, not a shrinking batch,
so nothing recompiles).

**Brute force.** After every section step each unfinished trajectory's state is looked up
in a grid of cells on the section ("fate grid"): cells holding a point of a confirmed
attractor (for periodic attractors a finer grid of ``attractor_cell``), and cells of grid
points whose fate is already known and shared by all their grid neighbours. A trajectory stops when
``stop_after[0]`` consecutive states fall in cells of one attractor, or ``stop_after[1]``
in basin cells of one fate. Trajectories that have not stopped after ``discover_meshes``
meshes are candidates for new attractors: `classify_section` (the analysis of
`gj.classify`) runs on their own micro-section points, and a periodic, QP or chaotic verdict
is matched against the catalogue (section point sets within ``match_tol``) or enters it;
its cells are then marked. A cell claimed by two fates (two attractors, or an attractor
and another attractor's basin point) is marked *shared* and never stops a trajectory:
this is how the run detects the case where early stopping could mislabel, and the count
is reported (``attrs["shared_cells"]``).

**Cell mapping.** The grid's cells (centred on the grid points) are mapped one section
step from their centres; the cell-to-cell map's periodic groups are found by pointer
doubling; each group's representative is classified through the brute-force path (so
every attractor is confirmed and matched to the same catalogue); transient cells take the
fate of the group they lead to. Cells next to a change of fate are also sampled at their four
corners (shared with the neighbours): a cell whose corner images lead to another fate, or that
leads off the grid (the sink), is a boundary cell and is redone by brute force.
"""

from .api import basin_fractions as basin_fractions
from .api import basins as basins
from .grid import DIVERGED_FATE as DIVERGED_FATE
from .grid import UNRESOLVED_FATE as UNRESOLVED_FATE
from .metrics import basin_entropy as basin_entropy
from .metrics import uncertainty_exponent as uncertainty_exponent
from .settings import RunnerSettings as RunnerSettings

# isort: split
# the runner, its catalogue and helpers: the internal API of the basin tools, used by the
# tracking and the design layer (re-exported by `gearjax.internal`)
from .api import box_grid as box_grid
from .api import ic_coords as ic_coords
from .api import point_vars as point_vars
from .catalogue import Catalogue as Catalogue
from .runner import Runner as Runner
from .runner import check_section as check_section

# isort: split
# private names the tracking (of the same subpackage) uses
from .api import _axis, _fates  # noqa: E402,F401
from .catalogue import _hausdorff  # noqa: E402,F401
from .runner import ResolvedSettings, _check_choice, resolve_settings  # noqa: E402,F401
from .settings import settings_from  # noqa: E402,F401
