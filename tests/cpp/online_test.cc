// The online pair (smoother/online.h): the EKF with the window beside it.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include <dirent.h>
#include <pthread.h>
#include <sched.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/metrics.h"
#include "ironcal/pipeline.h"
#include "ironcal/simulator.h"
#include "ironcal/smoother/online.h"
#include "malloc_count.h"

namespace ironcal::smoother {
namespace {

constexpr double kRadPerDeg = M_PI / 180.0;

SimLog sim(Motion m, double duration, std::uint32_t seed, double rest_before = 0.0, double bias_dps = 0.0) {
  SimConfig c;
  c.motion = m;
  c.duration = duration;
  c.rest_before = rest_before;
  c.seed = seed;
  c.gyro_bias = Vec3d::Constant(bias_dps * kRadPerDeg);
  return simulate(c);
}

RunOptions online_options(bool hand_back = true) {
  RunOptions o;
  o.method = Method::kOnline;
  o.estimate_time_offset = false;  // keeps the tests short; the search is the EKF's (calibrate_test)
  o.hand_back = hand_back;
  return o;
}

// Per-row world-direction RMS (rad) of a result's causal output from row t0 on.
double per_row_direction(const SensorLog& log, const CalibrationResult& r, double t0 = -INFINITY) {
  std::vector<Vec3d> cal;
  std::vector<Eigen::Quaterniond> q;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.t[i] < t0 || !r.has_cal[i] || !log.has_ref[i] || r.mag_status[i] != UpdateStatus::kUsed) continue;
    cal.push_back(r.cal[i]);
    q.push_back(log.ref_q_es[i]);
  }
  return world_field_stats(cal, q).rms_angle;
}

// Feeds a simulated log to an OnlineCalibrator in time order, pacing the
// rows at `speed` × real time (0: as fast as possible).
void feed(OnlineCalibrator& oc, const SimLog& s, double speed) {
  const auto start = std::chrono::steady_clock::now();
  std::size_t j = 0;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    if (speed > 0.0) {
      // Sleeping, not spinning: a spinning feeder takes a core from the
      // worker, and with ctest running another test beside it on two cores
      // the worker then fell behind and dropped keyframes.
      const auto due = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                   std::chrono::duration<double>((s.t_imu[k] - s.t_imu[0]) / speed));
      std::this_thread::sleep_until(due);
    }
    oc.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) oc.update_mag(s.t_mag[j], s.mag[j]);
  }
  oc.finish();
}

TEST(SpscRing, KeepsOrderRefusesWhenFullAndCrossesThreads) {
  SpscRing<int> q(3, [](int& x) { x = -1; });
  for (int i = 0; i < 3; ++i) {
    int* s = q.producer_slot();
    ASSERT_NE(s, nullptr);
    *s = i;
    q.push();
  }
  EXPECT_EQ(q.producer_slot(), nullptr);  // full
  for (int i = 0; i < 3; ++i) {
    int* s = q.consumer_slot();
    ASSERT_NE(s, nullptr);
    EXPECT_EQ(*s, i);
    q.pop();
  }
  EXPECT_EQ(q.consumer_slot(), nullptr);  // empty
  // Two threads, 200 000 values through 8 slots: every one arrives, in order.
  SpscRing<long> r(8, [](long& x) { x = 0; });
  constexpr long kN = 200000;
  std::thread producer([&] {
    for (long i = 0; i < kN;) {
      if (long* s = r.producer_slot()) {
        *s = i++;
        r.push();
      }
    }
  });
  long expect = 0;
  while (expect < kN) {
    if (long* s = r.consumer_slot()) {
      ASSERT_EQ(*s, expect);
      ++expect;
      r.pop();
    }
  }
  producer.join();
}

TEST(Mailbox, GivesTheNewestValueOnceAcrossThreads) {
  Mailbox<long> m;
  EXPECT_EQ(m.take(), nullptr);
  m.back() = 1;
  m.publish();
  m.back() = 2;
  m.publish();
  const long* v = m.take();
  ASSERT_NE(v, nullptr);
  EXPECT_EQ(*v, 2);  // the newest, not the first
  EXPECT_EQ(m.take(), nullptr);  // once
  // Across threads: values taken never go backwards and the last one arrives.
  std::thread writer([&] {
    for (long i = 3; i <= 100000; ++i) {
      m.back() = i;
      m.publish();
    }
  });
  long last = 2;
  while (last < 100000) {
    if (const long* x = m.take()) {
      ASSERT_GT(*x, last);
      last = *x;
    }
  }
  writer.join();
}

TEST(WindowMisfit, TheTrueCalibrationFitsBetterThanAPerturbedOne) {
  const SimLog s = sim(Motion::kFigure8, 10.0, 3);
  std::deque<Keyframe> kf;
  for (std::size_t j = 0; j < s.t_mag.size(); j += 5) {
    Keyframe k;
    k.Bp = s.mag[j];
    // truth attitude at the reading (IMU and magnetometer share the rate here)
    k.q_init = s.q_es_imu[std::min(j, s.q_es_imu.size() - 1)];
    kf.push_back(k);
  }
  const SimConfig c;
  const double truth = window_misfit(kf, c.W, c.V);
  EXPECT_LT(truth, 2.0 * c.sigma_m);  // noise only
  EXPECT_GT(window_misfit(kf, c.W, c.V + Vec3d(3, 0, 0)), truth + 1.0);
  Mat3d W = c.W;
  W(0, 1) = W(1, 0) = W(0, 1) + 0.05;
  EXPECT_GT(window_misfit(kf, W, c.V), truth + 0.5);
  // Gauge-free: W·Bc is, so a scaled W fits as well.
  EXPECT_NEAR(window_misfit(kf, 1.05 * c.W, c.V), truth, 1e-9);
}

TEST(WindowSolver, ASolveThatFitsOnlyUnderItsOwnAttitudesDoesNotBeatTheFrontend) {
  // The EKF's calibration is the truth. A window given the filter's
  // attitudes (a heading drift of 1 °/s, or none) and a solve (W, V and
  // attitudes q) is asked whether the solve beats the EKF.
  const SimLog s = sim(Motion::kFigure8, 9.0, 3);
  const SimConfig c;
  std::vector<std::size_t> rows;
  for (std::size_t j = 0; j < s.t_mag.size(); j += 5) rows.push_back(j);
  auto truth_q = [&](std::size_t j) { return s.q_es_mag[j]; };
  auto window = [&](double drift_dps) {
    auto w = std::make_unique<WindowSolver>(SmootherConfig());
    for (std::size_t j : rows) {
      Keyframe k;
      k.t = s.t_mag[j];
      k.Bp = s.mag[j];
      k.q_init = Eigen::AngleAxisd(drift_dps * k.t * M_PI / 180.0, Vec3d::UnitZ()) * truth_q(j);
      k.frontend.converged = true;
      k.frontend.W = k.frontend.W_out = c.W;
      k.frontend.V = k.frontend.V_out = c.V;
      k.frontend.cov_V = 0.01 * Mat3d::Identity();
      w->add(k);
    }
    return w;
  };
  // A solve that corrects the filter's drift, with the true W, V: it beats the EKF.
  std::vector<Eigen::Quaterniond> truth;
  for (std::size_t j : rows) truth.push_back(truth_q(j));
  const auto drifting = window(1.0);
  ASSERT_EQ(drifting->keyframes().size(), rows.size());
  EXPECT_TRUE(drifting->beats_frontend(c.W, c.V, truth));
  // A solve with V 2 µT off and each attitude turned so that its reading's
  // direction fits (only the magnitude is left to misfit): under its own
  // attitudes it fits as well as the EKF, under the filter's — the
  // rotations of the EKF's innovations — far worse. It does not beat the EKF.
  const Vec3d V_off = c.V + Vec3d(2.0, 0.0, 0.0);
  std::vector<Eigen::Quaterniond> turned;
  for (std::size_t j : rows) {
    const Vec3d u = c.W.inverse() * (s.mag[j] - V_off);
    const Vec3d b = truth_q(j).conjugate() * s.m_e;
    turned.push_back(truth_q(j) * Eigen::Quaterniond::FromTwoVectors(u, b));
  }
  const auto exact = window(0.0);
  const double own = window_misfit(exact->keyframes(), c.W, V_off, &turned);
  const double ekf = window_misfit(exact->keyframes(), c.W, c.V);
  std::printf("misfit (uT): the EKF's %.3f; the solve under its own attitudes %.3f, under the filter's %.3f\n", ekf,
              own, window_misfit(exact->keyframes(), c.W, V_off));
  ASSERT_LE(own, ekf);  // its own attitudes' misfit alone would let it through
  EXPECT_FALSE(exact->beats_frontend(c.W, V_off, turned));
}

TEST(OnlinePair, ReplayIsBitIdenticalRunToRun) {
  const SimLog s = sim(Motion::kPhoneCall, 30.0, 2, 5.0);
  const SensorLog log = to_sensor_log(s);
  const ironcal::Run a = calibrate(log, online_options());
  const ironcal::Run b = calibrate(log, online_options());
  ASSERT_TRUE(a.result.usable) << a.result.message;
  ASSERT_TRUE(a.result.hand_backs);
  EXPECT_GT(a.result.hand_backs->applied, 10u);
  EXPECT_EQ(a.result.W, b.result.W);
  EXPECT_EQ(a.result.V, b.result.V);
  EXPECT_EQ(*a.result.cov_wV, *b.result.cov_wV);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (a.result.has_cal[i]) {
      ASSERT_EQ(a.result.cal[i], b.result.cal[i]) << "row " << i;
    }
  }
  EXPECT_EQ(a.result.hand_backs->applied, b.result.hand_backs->applied);
}

TEST(OnlinePair, HandBackOffIsTheEkfAloneBitForBit) {
  const SimLog s = sim(Motion::kWalking, 30.0, 4, 5.0);
  const SensorLog log = to_sensor_log(s);
  RunOptions ekf = online_options();
  ekf.method = Method::kEkf;
  const ironcal::Run e = calibrate(log, ekf);
  const ironcal::Run p = calibrate(log, online_options(/*hand_back=*/false));
  ASSERT_TRUE(p.result.hand_backs);
  EXPECT_GT(p.result.hand_backs->solves, 40u);  // the window did run: a solve every 10 keyframes
  EXPECT_EQ(p.result.hand_backs->applied, 0u);
  EXPECT_EQ(p.result.W, e.result.W);
  EXPECT_EQ(p.result.V, e.result.V);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (e.result.has_cal[i]) {
      ASSERT_EQ(p.result.cal[i], e.result.cal[i]) << "row " << i;
    }
  }
}

TEST(OnlinePair, HandBackBeatsTheEkfAloneUnderGyroBias) {
  // 0.5 °/s gyro bias, which the EKF has no state for and the window
  // estimates: the pair's per-row output and final V are better.
  double ekf_dir = 0, pair_dir = 0, ekf_V = 0, pair_V = 0;
  for (std::uint32_t seed = 1; seed <= 2; ++seed) {
    SimConfig c;
    const SimLog s = sim(Motion::kPhoneCall, 40.0, seed, 0.0, 0.5);
    const SensorLog log = to_sensor_log(s);
    RunOptions ekf = online_options();
    ekf.method = Method::kEkf;
    const ironcal::Run e = calibrate(log, ekf);
    const ironcal::Run p = calibrate(log, online_options());
    ASSERT_TRUE(e.result.usable && p.result.usable);
    ekf_dir += per_row_direction(log, e.result, 10.0);
    pair_dir += per_row_direction(log, p.result, 10.0);
    ekf_V += (e.result.V - c.V).norm();
    pair_V += (p.result.V - c.V).norm();
  }
  EXPECT_LT(pair_dir, 0.9 * ekf_dir);
  EXPECT_LT(pair_V, ekf_V);
}

TEST(OnlinePair, SolvesThatStandOnTheirPriorOnVAreNotHandedBack) {
  // The window starts with the EKF's V under a widened σ
  // (frontend_V_prior_scale). Its first solves after warm_up can pass the
  // fit test with V off in a direction their few seconds of readings do not
  // show; handed back, they make the EKF worse for seconds. Held back until
  // V's σ is at most warm_up_V_sigma_ratio of the prior's (learnt_V), the
  // pair's per-row output over the motion is better than with every solve
  // after warm_up offered (ratio 1).
  double held = 0.0, offered = 0.0;
  std::uint64_t warming_held = 0, warming_offered = 0;
  for (Motion m : {Motion::kPhoneCall, Motion::kWalking}) {
    const SimLog s = sim(m, 60.0, 1, 10.0);
    const SensorLog log = to_sensor_log(s);
    RunOptions o = online_options();
    const ironcal::Run a = calibrate(log, o);
    o.smoother.warm_up_V_sigma_ratio = 1.0;
    const ironcal::Run b = calibrate(log, o);
    ASSERT_TRUE(a.result.hand_backs && b.result.hand_backs);
    held += per_row_direction(log, a.result, 10.0);
    offered += per_row_direction(log, b.result, 10.0);
    warming_held += a.result.hand_backs->warming;
    warming_offered += b.result.hand_backs->warming;
  }
  std::printf("per-row direction over the motion (sum of two logs): %.4f deg held back, %.4f deg every solve offered; "
              "solves warming %llu against %llu\n",
              held / kRadPerDeg, offered / kRadPerDeg, static_cast<unsigned long long>(warming_held),
              static_cast<unsigned long long>(warming_offered));
  EXPECT_GT(warming_held, warming_offered);
  EXPECT_LT(held, offered);
}

TEST(OnlinePair, SolvesThatFitWorseThanTheEkfAreNotHandedBack) {
  // A window made to trust a biased gyro (bias held at 0, rotations held
  // exact): its attitudes drift by 1 °/s, and many of its solves fit the
  // readings worse than the EKF's calibration does — refused. The rule
  // judges each solve against the EKF as it is (which took the previous
  // hand-backs), so a window biased consistently still leads the EKF
  // astray: measured 7 % worse per row than the EKF alone here, 31 of 77
  // solves refused (the bound below holds that figure, it does not bless it).
  const SimLog s = sim(Motion::kFigure8, 40.0, 6, 0.0, 1.0);
  const SensorLog log = to_sensor_log(s);
  RunOptions o = online_options();
  o.smoother.sigma_bias = 1e-7;
  o.smoother.rotation_floor = 1e-6;
  o.smoother.gyro_noise = 1e-6;
  o.smoother.sigma_gravity = 10.0;  // no help from the accelerometer either
  const ironcal::Run p = calibrate(log, o);
  RunOptions ekf = online_options();
  ekf.method = Method::kEkf;
  const ironcal::Run e = calibrate(log, ekf);
  ASSERT_TRUE(p.result.hand_backs);
  const auto& h = *p.result.hand_backs;
  EXPECT_GT(h.refused, h.solves / 5) << "solves " << h.solves << ", applied " << h.applied;
  const double ratio = per_row_direction(log, p.result, 5.0) / per_row_direction(log, e.result, 5.0);
  std::printf("per-row world direction, pair / EKF alone: %.3f (%llu of %llu solves refused)\n", ratio,
              static_cast<unsigned long long>(h.refused), static_cast<unsigned long long>(h.solves));
  EXPECT_LT(ratio, 1.15);
}

TEST(OnlinePair, AChangeOfSurroundingsStartsTheWindowAgain) {
  // A magnet attached at 40 s: the change detector re-opens the EKF, the
  // window restarts, hand-backs from before are not applied, and the end
  // result is the new V.
  SimConfig c;
  c.motion = Motion::kPhoneCall;
  c.duration = 90.0;
  c.attach_time = 40.0;
  c.V_before_attach = c.V + Vec3d(25, -15, 10);
  c.seed = 3;
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  const ironcal::Run p = calibrate(log, online_options());
  ASSERT_TRUE(p.result.usable) << p.result.message;
  EXPECT_FALSE(p.result.change_events.empty());
  EXPECT_GT(p.result.hand_backs->applied, 10u);
  EXPECT_LT((p.result.V - c.V).norm(), 1.0);
}

TEST(OnlineCalibrator, ThreadedStaysWithinSigmaOfReplay) {
  const SimLog s = sim(Motion::kPhoneCall, 40.0, 7, 2.0);
  OnlineConfig cfg;
  cfg.worker = WorkerMode::kSynchronous;
  OnlineCalibrator replay(cfg);
  feed(replay, s, 0.0);
  cfg.worker = WorkerMode::kThread;
  OnlineCalibrator threaded(cfg);
  // 10× real time (2× under the sanitizers, which slow the worker ~5×): the
  // worker merges keyframes, and drops some if slowed down.
  feed(threaded, s, IRONCAL_COUNT_MALLOC ? 10.0 : 2.0);
  const auto hr = replay.counts(), ht = threaded.counts();
  EXPECT_GT(ht.applied, 10u);
  EXPECT_LT(ht.dropped, hr.keyframes / 20);
  EXPECT_EQ(ht.keyframes + ht.dropped, hr.keyframes);  // every keyframe sent or counted
  const Vec3d sV = replay.ekf().sigma_V();
  const Vec3d dV = (threaded.ekf().V() - replay.ekf().V()).cwiseAbs();
  for (int i = 0; i < 3; ++i) EXPECT_LT(dV[i], sV[i]) << i << ": " << dV.transpose() << " sigma " << sV.transpose();
  const Mat3d sW = replay.ekf().sigma_W();
  EXPECT_LT((threaded.ekf().W() - replay.ekf().W()).cwiseQuotient(sW).cwiseAbs().maxCoeff(), 1.0);
}

TEST(OnlineCalibrator, AWorkerFarBehindDropsKeyframesAndSaysSo) {
  // As fast as possible into a one-keyframe queue: most keyframes find it
  // full. Each is counted, their gyro links merged; the EKF never waits.
  const SimLog s = sim(Motion::kFigure8, 30.0, 8);
  OnlineConfig cfg;
  cfg.queue_keyframes = 1;
  OnlineCalibrator oc(cfg);
  feed(oc, s, 0.0);
  const auto h = oc.counts();
  EXPECT_GT(h.dropped, 0u);
  EXPECT_GT(h.keyframes, 0u);
  EXPECT_TRUE(oc.ekf().W().allFinite() && oc.ekf().V().allFinite());
  EXPECT_TRUE(oc.window_estimate().W.allFinite());
}

// The process's threads (Linux task ids) and, for one, its scheduling policy
// and nice value from /proc (stat fields 41 and 19).
std::set<int> tasks() {
  std::set<int> ids;
  if (DIR* d = opendir("/proc/self/task")) {
    while (const dirent* e = readdir(d)) {
      if (e->d_name[0] != '.') ids.insert(std::stoi(e->d_name));
    }
    closedir(d);
  }
  return ids;
}
struct Scheduling {
  int policy = -1, nice = 0;
};
Scheduling scheduling_of(int tid) {
  std::ifstream f("/proc/self/task/" + std::to_string(tid) + "/stat");
  std::string stat((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::istringstream rest(stat.substr(stat.rfind(')') + 2));  // from field 3 on
  std::vector<std::string> field(3);
  for (std::string x; rest >> x;) field.push_back(x);
  Scheduling s;
  if (field.size() > 41) {
    s.nice = std::stoi(field[19]);
    s.policy = std::stoi(field[41]);
  }
  return s;
}

TEST(OnlineCalibrator, AWorkerCreatedFromARealTimeThreadRunsUnderTheNormalPolicy) {
  // A navigation stack runs its estimator at SCHED_FIFO; a thread inherits
  // its creator's policy, and a worker at the estimator's real-time
  // priority would hold a shared core for whole solves.
  Scheduling creator, worker;
  bool fifo = false;
  std::size_t created = 0;
  std::thread rt([&] {
    const sched_param p{sched_get_priority_min(SCHED_FIFO)};
    fifo = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
    if (!fifo) return;
    creator = scheduling_of(static_cast<int>(syscall(SYS_gettid)));
    const std::set<int> before = tasks();
    OnlineCalibrator oc;  // threaded
    std::set<int> now;
    for (int k = 0; k < 200; ++k) {  // until the worker has set its own scheduling (at its start)
      now = tasks();
      for (int id : now) {
        if (before.count(id) == 0) worker = scheduling_of(id);
      }
      if (worker.policy == SCHED_OTHER && worker.nice != 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    created = now.size() - before.size();
  });
  rt.join();
  if (!fifo) GTEST_SKIP() << "no permission for SCHED_FIFO here";
  EXPECT_EQ(creator.policy, SCHED_FIFO);
  ASSERT_EQ(created, 1u);
  EXPECT_EQ(worker.policy, SCHED_OTHER);
  EXPECT_EQ(worker.nice, OnlineConfig().worker_nice);
}

TEST(OnlineCalibrator, TheRealTimeSideAllocatesNothingWithTheWorkerRunning) {
  if (!IRONCAL_COUNT_MALLOC) GTEST_SKIP() << "malloc belongs to the sanitizer here";
  const SimLog s = sim(Motion::kPhoneCall, 30.0, 9, 2.0);
  OnlineCalibrator oc;  // threaded
  std::size_t j = 0, k = 0;
  // Warm-up (the first samples start the filter and the EKF) not counted.
  for (; k < 50; ++k) oc.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
  const long n = test::allocations_in([&] {
    for (; k < s.t_imu.size(); ++k) {
      oc.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
      for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
        oc.update_mag(s.t_mag[j], s.mag[j]);
        (void)oc.calibrate(s.mag[j]);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));  // 10× real time: the worker keeps up
    }
  });
  oc.finish();
  EXPECT_EQ(n, 0);
  const auto h = oc.counts();
  EXPECT_GT(h.applied, 0u) << h.keyframes << " keyframes, " << h.waiting << " waiting, " << h.solves << " solves, "
                           << h.warming << " warming, " << h.refused << " refused";  // hand-backs taken on the counted path
}

}  // namespace
}  // namespace ironcal::smoother
