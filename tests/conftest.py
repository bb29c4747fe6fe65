import os

# Under pytest-xdist the worker processes already occupy the CPU's cores: one JAX device per
# worker (gearjax would otherwise expose every core as a device in every worker). The
# several-device path is tested in tests/test_scaling.py, in subprocesses with the device
# count forced.
if os.environ.get("PYTEST_XDIST_WORKER") and "GEARJAX_CPU_DEVICES" not in os.environ:
    os.environ["GEARJAX_CPU_DEVICES"] = "1"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
