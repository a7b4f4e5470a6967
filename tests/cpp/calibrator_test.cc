#include "ironcal/calibrator.h"

#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>

#include "ironcal/simulator.h"

namespace ironcal {
namespace {

// A figure-8 log whose hard iron jumps by dV at t_change (a magnet attached)
// and, if t_back > t_change, returns at t_back (a transient disturbance).
struct ChangeRun {
  double detected = NAN, decided = NAN;
  ChangeEvent::Kind decision = ChangeEvent::Kind::kReopened;
  Vec3d V_end = Vec3d::Zero();
  std::uint64_t reopened = 0, rolled_back = 0;
  double t_reconverged = NAN;  // first time after the change that |V − V_now| < 0.5 µT and stays
};

ChangeRun run(const Vec3d& dV, double t_change, double t_back, double duration, bool enabled = true,
              double rest_before = 0.0) {
  SimConfig c;
  c.duration = duration;
  c.rest_before = rest_before;
  c.seed = 4;
  SimLog s = simulate(c);
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (s.t_mag[j] >= t_change && s.t_mag[j] < t_back) s.mag[j] += dV;
  }
  CalibratorConfig cfg;
  cfg.ekf.field_strength = c.field_strength;
  cfg.change.enabled = enabled;
  Calibrator cal(cfg);
  ChangeRun r;
  std::size_t j = 0;
  double last_bad = -1.0;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
      cal.update_mag(s.t_mag[j], s.mag[j]);
      const auto& e = cal.last_change();
      if (e && e->kind == ChangeEvent::Kind::kReopened && std::isnan(r.detected)) r.detected = e->t;
      if (e && e->kind != ChangeEvent::Kind::kReopened && std::isnan(r.decided)) {
        r.decided = e->t;
        r.decision = e->kind;
      }
      const double t = s.t_mag[j];
      const Vec3d V_now = s.V + (t >= t_change && t < t_back ? dV : Vec3d::Zero());
      if (t >= t_change && (!cal.ekf().initialized() || (cal.ekf().V() - V_now).norm() >= 0.5)) last_bad = t;
    }
  }
  r.t_reconverged = last_bad;
  r.V_end = cal.ekf().V();
  r.reopened = cal.changes(ChangeEvent::Kind::kReopened);
  r.rolled_back = cal.changes(ChangeEvent::Kind::kRolledBack);
  return r;
}

TEST(ChangeDetection, PersistentChangeIsDetectedWithinTwoSecondsAndReconverges) {
  const Vec3d dV(12.0, -6.0, 9.0);
  const ChangeRun r = run(dV, 60.0, INFINITY, 120.0);
  std::printf("magnet attached at 60 s: detected at %.2f s (delay %.2f s), decision %s at %.2f s, "
              "|V - V_new| < 0.5 uT from %.2f s on, |V_end - V_new| %.3f uT\n",
              r.detected, r.detected - 60.0, change_event_name(r.decision), r.decided, r.t_reconverged,
              (r.V_end - (SimConfig().V + dV)).norm());
  ASSERT_FALSE(std::isnan(r.detected));
  EXPECT_LT(r.detected - 60.0, 2.0);
  EXPECT_EQ(r.decision, ChangeEvent::Kind::kAccepted);
  EXPECT_LT((r.V_end - (SimConfig().V + dV)).norm(), 0.3);
  EXPECT_LT(r.t_reconverged - 60.0, 15.0);
  // Without the detector the EKF, sure of its old V, is still far off 60 s later.
  const ChangeRun off = run(dV, 60.0, INFINITY, 120.0, false);
  EXPECT_GT((off.V_end - (SimConfig().V + dV)).norm(), 1.0);
}

TEST(ChangeDetection, NoAlarmOnCleanDataAndATransientIsRolledBack) {
  const ChangeRun clean = run(Vec3d::Zero(), 1e9, 1e9, 120.0);
  EXPECT_EQ(clean.reopened, 0u);
  // 3 s near a magnet, then back: a change is declared, and rolled back once
  // the re-opened estimate agrees with the kept one.
  const Vec3d dV(12.0, -6.0, 9.0);
  const ChangeRun r = run(dV, 60.0, 63.0, 120.0);
  std::printf("transient 60-63 s: re-opened %llu, rolled back %llu, |V_end - V| %.3f uT\n",
              static_cast<unsigned long long>(r.reopened), static_cast<unsigned long long>(r.rolled_back),
              (r.V_end - SimConfig().V).norm());
  EXPECT_LT((r.V_end - SimConfig().V).norm(), 0.3);
  EXPECT_GE(r.reopened, 1u);
  EXPECT_EQ(r.rolled_back, 1u);
  EXPECT_EQ(r.decision, ChangeEvent::Kind::kRolledBack);
}

// The prior V a re-opening starts from, 1.5 s after it: the hard iron from
// before the change moved by the change's step, at rest (the estimate not
// yet determined: the config's prior, W = I against the log's Table 2 W) and
// in motion (the estimate determined), in the det W = 1 gauge.
Vec3d prior_V_after_a_magnet(const Vec3d& dV, double t_change, double rest_before, double* t_reopened) {
  SimConfig c;
  c.duration = 60.0;
  c.rest_before = rest_before;
  c.seed = 5;
  SimLog s = simulate(c);
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (s.t_mag[j] >= t_change) s.mag[j] += dV;
  }
  Calibrator cal{CalibratorConfig()};
  *t_reopened = NAN;
  std::size_t j = 0;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
      cal.update_mag(s.t_mag[j], s.mag[j]);
      const auto& e = cal.last_change();
      if (e && e->kind == ChangeEvent::Kind::kReopened && std::isnan(*t_reopened)) *t_reopened = e->t;
      if (s.t_mag[j] >= *t_reopened + 1.5) return cal.ekf().V0();
    }
  }
  return Vec3d::Constant(NAN);
}

TEST(ChangeDetection, AReopeningMovesThePriorByTheStepOfTheChange) {
  const Vec3d dV(12.0, -6.0, 9.0);
  double t_rest, t_motion;
  // At rest, 10 s before the motion: no hard iron before (W = I, V = 0, the
  // config's prior), so the step is the magnet's dV itself.
  const Vec3d V0_rest = prior_V_after_a_magnet(dV, 20.0, 30.0, &t_rest);
  // In figure-8 motion, the estimate determined: its V moved by dV.
  const Vec3d V0_motion = prior_V_after_a_magnet(dV, 40.0, 0.0, &t_motion);
  std::printf("magnet at rest (20 s): re-opened %.2f s, |V0 - dV| %.3f uT; in motion (40 s): re-opened %.2f s, "
              "|V0 - (V + dV)| %.3f uT\n",
              t_rest, (V0_rest - dV).norm(), t_motion, (V0_motion - (SimConfig().V + dV)).norm());
  ASSERT_LT(t_rest - 20.0, 2.0);
  ASSERT_LT(t_motion - 40.0, 2.0);
  EXPECT_LT((V0_rest - dV).norm(), 0.5);  // the reading noise left in the two 0.5-s means
  EXPECT_LT((V0_motion - (SimConfig().V + dV)).norm(), 0.5);
}

TEST(ChangeDetection, AChangeInTheStartUpWindowRestartsItFromThePrior) {
  // A magnet attached 2 s before the motion, while the start-up window is
  // still open at rest (V undetermined): the window's readings are watched
  // too, so the change restarts the window instead of being solved into it.
  const Vec3d dV(12.0, -6.0, 9.0);
  const ChangeRun r = run(dV, 28.0, INFINITY, 60.0, true, 30.0);
  std::printf("magnet attached at rest at 28 s, motion from 30 s: detected at %.2f s, |V - V_new| < 0.5 uT "
              "from %.2f s on, |V_end - V_new| %.3f uT\n",
              r.detected, r.t_reconverged, (r.V_end - (SimConfig().V + dV)).norm());
  ASSERT_FALSE(std::isnan(r.detected));
  EXPECT_GE(r.detected, 28.0);
  EXPECT_LT(r.detected - 28.0, 2.0);
  EXPECT_EQ(r.rolled_back, 0u);
  EXPECT_LT((r.V_end - (SimConfig().V + dV)).norm(), 0.3);
  // Solved into the window instead, the change held V off for 7 s of motion.
  EXPECT_LT(r.t_reconverged - 30.0, 5.0);
  // The same rest and motion with no change: no alarm in the window either.
  EXPECT_EQ(run(Vec3d::Zero(), 1e9, 1e9, 60.0, true, 30.0).reopened, 0u);
}

TEST(ChangeDetection, AMagnetTakenOffABareSensorReopensFromNoIron) {
  // A sensor with no iron of its own; a magnet on it from 40 s to 80 s, in
  // motion throughout. When it comes off, the calibration of the magnet
  // explains the readings' magnitude worse than no calibration at all: the
  // re-opened EKF starts from the config's prior (no iron), which is then
  // its output until the new estimate is determined.
  SimConfig c;
  c.duration = 120.0;
  c.seed = 4;
  c.W = Mat3d::Identity();
  c.V = Vec3d::Zero();
  SimLog s = simulate(c);
  const Vec3d dV(12.0, -6.0, 9.0);
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (s.t_mag[j] >= 40.0 && s.t_mag[j] < 80.0) s.mag[j] += dV;
  }
  CalibratorConfig cfg;
  Calibrator cal(cfg);
  std::vector<double> reopened;
  double sq = 0.0;
  int n = 0;
  std::size_t j = 0;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
      const std::uint64_t before = cal.changes(ChangeEvent::Kind::kReopened);
      cal.update_mag(s.t_mag[j], s.mag[j]);
      if (cal.changes(ChangeEvent::Kind::kReopened) > before) {
        reopened.push_back(s.t_mag[j]);
        if (s.t_mag[j] > 80.0) {
          // The prior in use is the config's W, not the magnet's, with V
          // moved by the step measured over the alarm (the magnet's −dV).
          EXPECT_LT((cal.ekf().W0() - Mat3d::Identity()).norm(), 1e-12);
          EXPECT_LT(cal.ekf().V0().norm(), 1.0);
        }
      }
      // The output over the 3 s after the re-opening: the truth's direction
      // and size, to the noise, against |dV| = 16 µT off with the magnet's
      // calibration.
      if (reopened.size() >= 2 && s.t_mag[j] < reopened.back() + 3.0) {
        sq += (cal.ekf().calibrate(s.mag[j]) - s.Bc[j]).squaredNorm();
        ++n;
      }
    }
  }
  ASSERT_GE(reopened.size(), 2u);
  EXPECT_LT(reopened[0] - 40.0, 2.0);
  EXPECT_GT(reopened.back(), 80.0);
  EXPECT_LT(reopened.back() - 80.0, 2.0);
  ASSERT_GT(n, 200);
  const double rms = std::sqrt(sq / n);
  std::printf("magnet off a bare sensor at 80 s: re-opened at %.2f s; output RMS error over the next 3 s %.2f uT\n",
              reopened.back(), rms);
  EXPECT_LT(rms, 2.5);
}

TEST(Calibrator, SaturatedOrStuckGyroReopensBc) {
  SimConfig c;
  c.duration = 30.0;
  const SimLog s = simulate(c);
  for (int mode = 0; mode < 2; ++mode) {
    Calibrator cal;
    std::size_t j = 0;
    UpdateStatus after = UpdateStatus::kAbsent;
    bool flagged = false, checked = false;
    for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
      Vec3d gyr = s.gyr[k], acc = s.acc[k];
      const bool bad = k >= 2000 && k < 2060;  // 0.6 s at 100 Hz
      if (bad && mode == 0) gyr.x() = 40.0;   // beyond the 34.9 rad/s range
      if (bad && mode == 1) {                  // a dead IMU repeating one sample
        gyr = s.gyr[2000];
        acc = s.acc[2000];
      }
      const UpdateStatus si = cal.update_imu(s.t_imu[k], gyr, acc);
      flagged = flagged || si == UpdateStatus::kSaturated || si == UpdateStatus::kSkippedStuck;
      if (k == 2059) {
        EXPECT_EQ(si, mode == 0 ? UpdateStatus::kSaturated : UpdateStatus::kSkippedStuck);
      }
      for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
        const UpdateStatus sm = cal.update_mag(s.t_mag[j], s.mag[j]);
        if (flagged && !checked) {
          after = sm;
          checked = true;
        }
      }
    }
    EXPECT_GT(cal.filter().state().rotation_lost, 0u);
    // The first reading after the first flagged sample re-derived Bc instead of
    // propagating it through a rotation the gyro did not measure.
    EXPECT_EQ(after, UpdateStatus::kInitialized) << "mode " << mode;
    EXPECT_GT(cal.filter().stats()[mode == 0 ? UpdateStatus::kSaturated : UpdateStatus::kSkippedStuck], 0u);
  }
}

TEST(ChangeDetectionConfig, Validates) {
  CalibratorConfig c;
  c.change.hold = 0.0;
  EXPECT_THROW(Calibrator{c}, std::invalid_argument);
  c.change.hold = 0.5;
  c.change.short_tau = 40.0;
  EXPECT_THROW(Calibrator{c}, std::invalid_argument);
}

TEST(Calibrator, SaveRestoreAtAnySampleContinuesBitIdentically) {
  // Saved in the start-up window, after a magnet is attached (re-opened,
  // rollback pending) and later: a restored Calibrator continues exactly.
  SimConfig c;
  c.duration = 80.0;
  c.attach_time = 40.0;
  const SimLog s = simulate(c);
  Calibrator a;
  std::size_t j = 0;
  std::vector<std::pair<std::size_t, CalibratorState>> saved;
  bool saved_pending = false, saved_window = false;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    a.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) a.update_mag(s.t_mag[j], s.mag[j]);
    const bool in_window = a.ekf().state().in_init_window && a.ekf().state().window.n > 5;
    const bool save = (!saved_window && in_window) || k == 6000 || (!saved_pending && a.rollback_pending());
    if (save) saved.emplace_back(k, a.state());
    saved_window = saved_window || in_window;
    saved_pending = saved_pending || a.rollback_pending();
  }
  ASSERT_EQ(saved.size(), 3u);
  EXPECT_TRUE(saved[0].second.ekf.in_init_window);
  EXPECT_GE(a.changes(ChangeEvent::Kind::kReopened), 1u);
  for (const auto& [k0, st] : saved) {
    Calibrator b;
    b.set_state(st);
    std::size_t jb = 0;
    while (jb < s.t_mag.size() && s.t_mag[jb] <= s.t_imu[k0]) ++jb;
    for (std::size_t k = k0 + 1; k < s.t_imu.size(); ++k) {
      b.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
      for (; jb < s.t_mag.size() && s.t_mag[jb] <= s.t_imu[k]; ++jb) b.update_mag(s.t_mag[jb], s.mag[jb]);
    }
    EXPECT_EQ(b.ekf().state().x, a.ekf().state().x) << "restored at IMU sample " << k0;
    EXPECT_EQ(b.ekf().state().P, a.ekf().state().P) << k0;
    EXPECT_EQ(b.mag_stats().total(), a.mag_stats().total()) << k0;
    EXPECT_EQ(b.changes(ChangeEvent::Kind::kReopened), a.changes(ChangeEvent::Kind::kReopened)) << k0;
    EXPECT_EQ(b.filter().state().q_es.coeffs(), a.filter().state().q_es.coeffs()) << k0;
  }
}

}  // namespace
}  // namespace ironcal
