import pathlib

import numpy as np
import pytest

import ironcal

DATA = pathlib.Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="session")
def broad02():
    return ironcal.load_csv(DATA / "broad02_slow_rotation_35-85s.csv")


def rows(log, t0, t1):
    """The rows of a Log with t0 <= t < t1."""
    s = (log.t >= t0) & (log.t < t1)
    return ironcal.Log(log.t[s], log.gyr[s], log.acc[s], log.mag[s], None if log.ref_q is None else log.ref_q[s])


def distort(log, W, V):
    mag = log.mag.copy()
    ok = ~np.isnan(mag).all(axis=1)
    mag[ok] = mag[ok] @ np.asarray(W).T + np.asarray(V)
    return ironcal.Log(log.t, log.gyr, log.acc, mag, log.ref_q)


TABLE2_W = np.array([[0.9880, -0.0373, 0.0009], [-0.0373, 1.0344, -0.0154], [0.0009, -0.0154, 0.9800]])
TABLE2_V = np.array([-8.3567, -11.7763, -70.5351])
