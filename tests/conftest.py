import os

# Under pytest-xdist the worker processes already occupy the CPU's cores: one JAX device per
# worker (gearjax would otherwise expose every core as a device in every worker). The
# several-device path is tested in tests/test_scaling.py, in subprocesses with the device
# count forced.
if os.environ.get("PYTEST_XDIST_WORKER") and "GEARJAX_CPU_DEVICES" not in os.environ:
    os.environ["GEARJAX_CPU_DEVICES"] = "1"

import jax  # noqa: E402
from hypothesis import settings  # noqa: E402

jax.config.update("jax_enable_x64", True)

# property tests draw the same examples on every run (a CI gate must not pass or fail by
# chance; a failure found once is reproduced by the next run)
settings.register_profile("gearjax", derandomize=True)
settings.load_profile("gearjax")

# The longest files first: `--dist loadfile` hands files to the two workers in collection
# order, so the heaviest (the notebooks, each in its own kernel, ~4.5 min together) should
# start first, and the many shorter files fill the other worker and the tail.
# test_cli.py early: its demo test compiles the identification example's programs, which the
# identification notebook (run last, see test_notebooks.py) then finds in the disk cache
_FIRST = ("test_notebooks.py", "test_cli.py", "test_scaling.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda it: rank.get(os.path.basename(str(it.fspath)), len(_FIRST)))
