"""OpenSim .trc marker files (ocpkit_osim.trc): what we write, we and OpenSim read back."""

from __future__ import annotations

import numpy as np
import pytest

from ocpkit_osim.trc import TrcError, read_trc, write_trc


def _trajectories():
    rng = np.random.default_rng(3)
    t = np.arange(5) / 100.0
    X = rng.normal(0.0, 500.0, (5, 3, 3))
    X[2, 1] = np.nan  # marker B missing in frame 3
    return t, X, ["A", "B", "C.dot"]


def test_write_then_read_gives_the_same_trajectories(tmp_path):
    t, X, names = _trajectories()
    p = write_trc(tmp_path / "m.trc", t, X, names, units="mm")
    back = read_trc(p)
    assert back.names == names and back.units == "mm" and back.rate == pytest.approx(100.0)
    np.testing.assert_array_equal(back.time, t)
    np.testing.assert_array_equal(back.frames, np.arange(1, 6))
    np.testing.assert_array_equal(np.isnan(back.positions), np.isnan(X))
    np.testing.assert_array_equal(back.positions[~np.isnan(X)], X[~np.isnan(X)])
    np.testing.assert_allclose(back.metres()[0], X[0] * 1e-3)


def test_opensim_reads_what_we_write(tmp_path):
    osim = pytest.importorskip("opensim")
    t, X, names = _trajectories()
    X[2, 1] = X[1, 1]  # OpenSim's adapter has no notion of a missing cell in this test
    p = write_trc(tmp_path / "m.trc", t, X, names, units="m")
    table = osim.TimeSeriesTableVec3(str(p))
    assert [table.getColumnLabel(j) for j in range(table.getNumColumns())] == names
    assert table.getNumRows() == 5
    times = table.getIndependentColumn()
    np.testing.assert_allclose([times[i] for i in range(5)], t)
    for j in range(3):
        col = table.getDependentColumnAtIndex(j)
        got = np.array([[col[i].get(k) for k in range(3)] for i in range(5)])
        np.testing.assert_allclose(got, X[:, j], rtol=1e-12)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"units": "inch"}, "units 'inch'"),
        ({"names": ["A", "A", "C"]}, "unique"),
        ({"time": [0.0, 0.01, 0.01, 0.03, 0.04]}, "increasing"),
        ({"positions": np.zeros((5, 2, 3))}, "shape"),
    ],
)
def test_bad_trajectories_are_one_line_errors_and_nothing_written(tmp_path, kw, match):
    t, X, names = _trajectories()
    args = {"time": t, "positions": X, "names": names, "units": "mm"} | kw
    with pytest.raises(TrcError, match=match) as e:
        write_trc(tmp_path / "bad.trc", **args)
    assert "\n" not in str(e.value) and not list(tmp_path.iterdir())
