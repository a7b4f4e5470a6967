#include "ironcal/smoother/online.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#ifdef __linux__
#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif

#include "ironcal/rotation.h"

namespace ironcal::smoother {

void OnlineConfig::validate() const {
  calibrator.validate();
  smoother.validate();
  if (worker_nice < -20 || worker_nice > 19) {
    throw std::invalid_argument("OnlineConfig.worker_nice must be in -20..19 (got " + std::to_string(worker_nice) + ")");
  }
  if (queue_keyframes < 1) {
    throw std::invalid_argument("OnlineConfig.queue_keyframes must be >= 1 (got " + std::to_string(queue_keyframes) +
                                ")");
  }
}

SmootherConfig OnlineConfig::window_config() const {
  SmootherConfig c;
  static_cast<SmootherSettings&>(c) = smoother;
  c.frontend = calibrator;
  c.estimate_time_offset = estimate_time_offset;
  return c;
}

SmootherWorker::SmootherWorker(const OnlineConfig& config)
    : config_(config),
      window_config_(config.window_config()),
      assembler_(config.smoother),
      queue_(static_cast<std::size_t>(std::max(1, config.queue_keyframes)),
             [](Keyframe& k) { k.readings.reserve(Keyframe::kMaxAttached); }) {
  config_.validate();
  window_config_.validate();
  if (config_.worker == WorkerMode::kThread) thread_ = std::thread([this] { run(); });
}

SmootherWorker::~SmootherWorker() { stop_worker(); }

void SmootherWorker::stop_worker() {
  stop_.store(true, std::memory_order_release);
  if (thread_.joinable()) thread_.join();
}

void SmootherWorker::after_imu(double t, const Vec3d& gyr, const Vec3d& acc, UpdateStatus s, const Calibrator&) {
  assembler_.imu(t, gyr, acc, s);
}

void SmootherWorker::before_mag(double, Calibrator& cal) {
  const HandBack* h = mailbox_.take();
  if (!h) return;
  const std::uint64_t epoch =
      cal.changes(ChangeEvent::Kind::kReopened) + cal.changes(ChangeEvent::Kind::kRolledBack);
  if (h->epoch != epoch) {
    ++stale_;
    return;
  }
  if (cal.ekf().set_calibration(h->calibration)) {
    ++applied_;
  } else {
    ++rejected_;
  }
}

void SmootherWorker::after_mag(double t, const Vec3d& Bp, UpdateStatus s, const Calibrator& cal) {
  if (finished_) return;
  if (assembler_.mag(t, Bp, s, cal)) deliver(assembler_.completed());
}

void SmootherWorker::deliver(Keyframe& kf) {
  if (config_.worker == WorkerMode::kSynchronous) {
    ++keyframes_;
    take(kf);
    solve_and_offer();
    return;
  }
  Keyframe* slot = queue_.producer_slot();
  if (!slot) {
    // The worker is behind: this keyframe is dropped, its gyro link carried
    // into the next (the composition of the right-multiplied increments,
    // J ← R(dq_next)ᵀ·J + J_next as in the preintegration).
    ++dropped_;
    if (!carry_.pending) {
      carry_ = Link{true, kf.linked, kf.dq_bar, kf.J_b, kf.dt};
    } else {
      carry_.J_b = kf.dq_bar.toRotationMatrix().transpose() * carry_.J_b + kf.J_b;
      carry_.dq = (carry_.dq * kf.dq_bar).normalized();
      carry_.dt += kf.dt;
      carry_.linked = carry_.linked && kf.linked;
    }
    return;
  }
  // Exchanged, not copied: the slot (free since the worker popped it) has
  // storage reserved for kMaxAttached readings like the assembler's, so
  // the real-time thread moves no readings and allocates nothing.
  std::swap(*slot, kf);
  if (carry_.pending) {
    slot->J_b = slot->dq_bar.toRotationMatrix().transpose() * carry_.J_b + slot->J_b;
    slot->dq_bar = (carry_.dq * slot->dq_bar).normalized();
    slot->dt = carry_.dt + slot->dt;
    slot->linked = carry_.linked && slot->linked;
    carry_.pending = false;
  }
  queue_.push();
  ++keyframes_;
}

void SmootherWorker::take(const Keyframe& kf) {
  if (!window_ || kf.epoch != epoch_) {
    // Other surroundings (or the first keyframe): a window of its own.
    window_ = std::make_unique<WindowSolver>(window_config_);
    epoch_ = kf.epoch;
  }
  window_->add(kf);
  if (!window_->started()) waiting_.fetch_add(1, std::memory_order_relaxed);
}

void SmootherWorker::solve_and_offer(bool last) {
  if (!window_ || !window_->solve_due(last)) return;
  window_->solve();
  solves_.fetch_add(1, std::memory_order_relaxed);
  if (!config_.hand_back) return;
  if (!window_->warmed_up()) {
    warming_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const SmootherEstimate e = window_->estimate();
  if (!e.usable || !e.cov_wV) {
    failed_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (!window_->learnt_V(*e.cov_wV)) {
    warming_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  if (!window_->beats_frontend(e.W, e.V, e.q_es)) {
    refused_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  HandBack& h = mailbox_.back();
  h.epoch = epoch_;
  h.calibration = MagEkf::prepare_calibration(config_.calibrator.ekf, e.W, e.V, *e.cov_wV);
  mailbox_.publish();
  offered_.fetch_add(1, std::memory_order_relaxed);
}

void SmootherWorker::run() {
#ifdef __linux__
  // A thread inherits its creator's scheduling policy: created from a
  // real-time thread (SCHED_FIFO or SCHED_RR, as a navigation stack runs
  // its estimator), the worker would compete with it at the same real-time
  // priority, and on a shared core the EKF would wait for whole solves.
  // The worker always runs under the normal policy.
  const sched_param normal{};
  pthread_setschedparam(pthread_self(), SCHED_OTHER, &normal);
  // Lower priority than the real-time thread: when the cores are contended,
  // the scheduler gives way to it (a nice value is per thread on Linux).
  if (config_.worker_nice != 0) setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), config_.worker_nice);
#endif
  for (;;) {
    bool got = false;
    while (Keyframe* k = queue_.consumer_slot()) {
      take(*k);
      queue_.pop();
      got = true;
    }
    if (got) {
      solve_and_offer();
      continue;
    }
    if (stop_.load(std::memory_order_acquire)) {
      if (!queue_.consumer_slot()) break;
      continue;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
}

void SmootherWorker::finish(Calibrator& cal) {
  if (finished_) return;
  if (Keyframe* kf = assembler_.flush(cal)) {
    if (config_.worker == WorkerMode::kThread) {
      // The worker drains the queue before it stops, so waiting for a slot
      // here cannot stall.
      while (!queue_.producer_slot()) std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    deliver(*kf);
  }
  stop_worker();
  solve_and_offer(true);  // the worker has stopped: the last keyframes in this thread
  finished_ = true;
  before_mag(0.0, cal);  // the last solve, if it was handed back
}

CalibrationResult::HandBacks SmootherWorker::counts() const {
  CalibrationResult::HandBacks c;
  c.keyframes = keyframes_;
  c.dropped = dropped_;
  c.waiting = waiting_.load(std::memory_order_relaxed);
  c.solves = solves_.load(std::memory_order_relaxed);
  c.warming = warming_.load(std::memory_order_relaxed);
  c.offered = offered_.load(std::memory_order_relaxed);
  c.refused = refused_.load(std::memory_order_relaxed);
  c.failed = failed_.load(std::memory_order_relaxed);
  c.applied = applied_;
  c.stale = stale_;
  c.rejected = rejected_;
  return c;
}

SmootherEstimate SmootherWorker::estimate() const {
  if (config_.worker == WorkerMode::kThread && !finished_) {
    SmootherEstimate e;
    e.message = "the worker is running: its estimate is read after finish()";
    return e;
  }
  if (!window_) {
    SmootherEstimate e;
    e.message = "no keyframe yet";
    return e;
  }
  return window_->estimate();
}

OnlineCalibrator::OnlineCalibrator(const OnlineConfig& config) : cal_(config.calibrator), worker_(config) {}

UpdateStatus OnlineCalibrator::update_imu(double t, const Vec3d& gyr, const Vec3d& acc) {
  const UpdateStatus s = cal_.update_imu(t, gyr, acc);
  worker_.after_imu(t, gyr, acc, s, cal_);
  return s;
}

UpdateStatus OnlineCalibrator::update_mag(double t, const Vec3d& Bp) {
  worker_.before_mag(t, cal_);
  const UpdateStatus s = cal_.update_mag(t, Bp);
  worker_.after_mag(t, Bp, s, cal_);
  return s;
}

}  // namespace ironcal::smoother
