import pytest

from magbrake_sim import load_config, simulate


@pytest.fixture(scope="session")
def default_cfg():
    return load_config(None)


@pytest.fixture(scope="session")
def default_run(default_cfg):
    """The default configuration's full detachment test (stiff integrator)."""
    return simulate(default_cfg, method="stiff")
