import os

import pytest

# keep CoACD's cache of the test run away from the user's
os.environ.setdefault("GKB_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "gkb-coacd"))


@pytest.fixture(scope="session")
def hand():
    from gkb.hands import get_hand

    return get_hand("barrett")
