"""Design and diagnosis tools built on the analyses: safe operating zones over two
parameters (`operating_map`), the effect of accuracy grades (`tolerance_study`), shocks and
transients (`shock_robustness`, `run_up`), and diagnosis from rig records (`signature`,
`diagnose`)."""

from .diagnosis import Diagnosis as Diagnosis  # noqa: F401
from .diagnosis import Signature as Signature  # noqa: F401
from .diagnosis import diagnose as diagnose  # noqa: F401
from .diagnosis import signature as signature  # noqa: F401
from .diagnosis import synthetic_encoders as synthetic_encoders  # noqa: F401
from .operating import assess_map as assess_map  # noqa: F401
from .operating import operating_map as operating_map  # noqa: F401
from .runup import load_step as load_step  # noqa: F401
from .runup import run_up as run_up  # noqa: F401
from .tolerance import tolerance_study as tolerance_study  # noqa: F401
from .transients import recovery_time as recovery_time  # noqa: F401
from .transients import shock_robustness as shock_robustness  # noqa: F401
