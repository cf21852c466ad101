import threading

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


@pytest.fixture
def server():
    """The local bus server of this process on a thread of its own, shut down (its thread ended) after."""
    from dctsim.scenarios.transport.localbus import BusServer

    srv = BusServer()
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    thread.join(5)
    assert not thread.is_alive()
