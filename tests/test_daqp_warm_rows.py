"""The warm start's 1-norm epigraph reduction (``DaqpBackend._epigraph_rows``, run at every
design switch) written with fewer numpy calls (issue #12) gives exactly the working sets of the
masked form it replaced, on a real design's data with random working sets and points (seed
printed), the points NaN included."""

from __future__ import annotations

import numpy as np
import pytest

from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.gcmpc.backend_daqp import _ACTIVE, _LOWER

GRID = dict(vx_grid=(15.0, 20.0, 25.0), alpha_grid_deg=(-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0),
            deadline=None, backup=None)
SEED = 11


@pytest.fixture(scope="module")
def backend(tmp_path_factory):
    ctrl = make_controller("gcmpc", cache_dir=tmp_path_factory.mktemp("gcmpc-cache"), **GRID)
    mpc = ctrl._mpc(ctrl.schedule.select(20.0, 0.0))
    return mpc.backend_of("daqp")


def _reference(b, start: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The reduction as written before: the blocks with a row in the set masked, cleared, and
    their largest row set."""
    form = b.form
    nt, nsig = form.cd.nt, form.nsig
    r0, nxs = form.nrows, b.A.shape[1]
    res = (b.A[r0:r0 + nsig, :] @ x - form.b_sig).reshape(nt, nsig // nt)
    out = start.copy()
    blk = out[nxs + r0:nxs + r0 + nsig].reshape(nt, nsig // nt)
    on = (blk & _ACTIVE).any(axis=1)
    blk[on] &= ~(_ACTIVE | _LOWER)
    rows = np.flatnonzero(on)
    blk[rows, res[rows].argmax(axis=1)] |= _ACTIVE
    return out


def test_epigraph_rows_equal_the_masked_reduction(backend) -> None:
    b = backend
    assert b.form.cd.nt and b.form.nsig and not b._ns  # the reduction applies
    rng = np.random.default_rng(SEED)
    print(f"seed {SEED}")
    n_sense, nx = b.sense.size, b.A.shape[1]
    for i in range(2000):
        start = rng.integers(0, 64, size=n_sense).astype(np.int32)
        start[rng.uniform(size=n_sense) < rng.choice([0.5, 0.9, 0.99])] &= ~_ACTIVE
        x = rng.normal(size=nx) * rng.choice([1e-3, 1.0, 1e3])
        if i % 50 == 0:
            x[rng.integers(0, nx)] = np.nan
        got = b._epigraph_rows(start, x)
        ref = _reference(b, start, x)
        assert got.dtype == ref.dtype and np.array_equal(got, ref), i
        assert not np.shares_memory(got, start)  # start itself is not changed
