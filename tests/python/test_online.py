"""The online pair from Python: calibrate(method="online") and the streaming OnlineCalibrator."""
import numpy as np
import pytest

import ironcal


@pytest.fixture(scope="module")
def log():
    return ironcal.simulate("phone_call", duration=30.0, seed=3)


def test_calibrate_online_counts_hand_backs_and_matches_the_ekf_when_off(log):
    on = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="online", mag_time_offset=0.0)
    off = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="online", mag_time_offset=0.0, hand_back=False)
    ekf = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="ekf", mag_time_offset=0.0)
    assert on.usable and on.hand_backs["applied"] > 10
    assert off.hand_backs["applied"] == 0 and off.hand_backs["solves"] > 10
    np.testing.assert_array_equal(off.V, ekf.V)
    np.testing.assert_array_equal(off.cal, ekf.cal)
    assert np.linalg.norm(on.V - log.truth["V"]) < 1.0
    with pytest.raises(ValueError, match="hand_back"):
        ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="ekf", hand_back=False)


def test_streaming_class_synchronous_equals_the_whole_log_run(log):
    cfg = ironcal.OnlineConfig(worker=ironcal.WorkerMode.SYNCHRONOUS, estimate_time_offset=False)
    oc = ironcal.OnlineCalibrator(cfg)
    half = len(log.t) // 2
    cal1 = oc.feed(log.t[:half], log.gyr[:half], log.acc[:half], log.mag[:half])
    cal2 = oc.feed(log.t[half:], log.gyr[half:], log.acc[half:], log.mag[half:])
    oc.finish()
    whole = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="online", mag_time_offset=0.0)
    cal = np.vstack([cal1, cal2])
    ok = ~np.isnan(whole.cal[:, 0])
    np.testing.assert_array_equal(cal[ok], whole.cal[ok])
    np.testing.assert_array_equal(oc.V, whole.V)
    assert oc.counts["applied"] == whole.hand_backs["applied"]


def test_streaming_class_threaded_sample_by_sample(log):
    oc = ironcal.OnlineCalibrator()  # worker thread
    assert oc.counts["keyframes"] == 0
    for k in range(len(log.t)):
        oc.update_imu(log.t[k], log.gyr[k], log.acc[k])
        oc.update_mag(log.t[k], log.mag[k])
    oc.finish()
    c = oc.counts
    assert c["keyframes"] + c["dropped"] > 100
    assert np.all(np.isfinite(oc.V)) and np.all(np.isfinite(oc.W))
    assert oc.calibrate(log.mag[-1]).shape == (3,)
