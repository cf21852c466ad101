import pytest

from dctsim.dbc import Codec
from dctsim.ecu import load_calibration
from dctsim.plant import load_params


@pytest.fixture(scope="session")
def codec():
    return Codec()


@pytest.fixture(scope="session")
def cal():
    return load_calibration()


@pytest.fixture(scope="session")
def wet():
    return load_params(clutch="wet")


@pytest.fixture(scope="session")
def dry():
    return load_params(clutch="dry")
