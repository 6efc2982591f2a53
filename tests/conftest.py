import os
import tempfile

import pytest

# Compiled kernels are cached per plant structure; keep the tests' cache apart from a
# user's so that a stale cache can never hide a kernel change.
os.environ.setdefault("DESN_CACHE_DIR", os.path.join(tempfile.gettempdir(), "desn-test-cache"))


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(20240601)
