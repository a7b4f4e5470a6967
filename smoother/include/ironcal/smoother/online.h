// The online pair: the EKF on the real-time path, the sliding window beside
// it on a worker thread, each window solve handed back to the EKF.
//
//   real-time thread                          worker thread
//   Calibrator (filter + EKF) ── keyframes ──▶ WindowSolver (Ceres)
//        ▲        (bounded SPSC queue)              │ solve, do-no-harm check
//        └──────── W, V, cov (latest-value mailbox) ◀┘
//
// The window starts where the EKF knows V to 2 µT (from the EKF's W, V and
// the config's prior, as the window alone), hands back only once it holds
// a whole window length, and restarts after a change.
// The real-time side never blocks, locks or allocates: keyframes are built
// in storage reserved once (KeyframeAssembler) and copied into preallocated
// queue slots; a full queue drops the keyframe and merges its gyro link into
// the next (counted). A hand-back replaces the EKF's W, V and their
// covariance (MagEkf::set_calibration) at its next magnetometer reading —
// replaces, not fuses: both used the same readings.
//
// Do no harm: a solve is handed back only once the window has warmed up
// and fits its readings at least as well as the EKF's calibration does
// (WindowSolver::warmed_up, beats_frontend: the rule by which the
// SlidingWindowSmoother's output takes the window's calibration). Judged
// with the filter's attitudes for both, the EKF's calibration — fitted to
// those very rotations, their errors included — would win almost every
// comparison (docs/design.md, "The online pair"). After a change of the surroundings (the change
// detector re-opened or rolled back the EKF) the window starts again, and a
// hand-back solved before the change is not applied.
//
// The worker solves every smoother.window_solve_every keyframes (10: every
// 0.5 s at 20 Hz), as the SlidingWindowSmoother does: each keyframe enters
// the window as it comes, the solve covers those since the last.
// WorkerMode::kSynchronous runs the worker's step in the caller's thread at
// each keyframe: the same keyframes, solves and hand-backs run to run, bit
// for bit (whole logs, tests). kThread is the real-time arrangement; when
// the worker is behind it adds every keyframe waiting and solves once.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <memory>
#include <thread>
#include <vector>

#include "ironcal/online_run.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal::smoother {

// A bounded single-producer / single-consumer queue over slots constructed
// once: the producer fills producer_slot() in place and push()es, the
// consumer reads consumer_slot() and pop()s. Lock-free, no allocation.
template <class T>
class SpscRing {
 public:
  // capacity slots, each set up by init(T&) (e.g. to reserve storage).
  template <class Init>
  SpscRing(std::size_t capacity, Init init) : slots_(capacity + 1) {
    for (T& s : slots_) init(s);
  }
  T* producer_slot() {
    const std::size_t h = head_.load(std::memory_order_relaxed);
    if (next(h) == tail_.load(std::memory_order_acquire)) return nullptr;  // full
    return &slots_[h];
  }
  void push() { head_.store(next(head_.load(std::memory_order_relaxed)), std::memory_order_release); }
  T* consumer_slot() {
    const std::size_t t = tail_.load(std::memory_order_relaxed);
    if (t == head_.load(std::memory_order_acquire)) return nullptr;  // empty
    return &slots_[t];
  }
  void pop() { tail_.store(next(tail_.load(std::memory_order_relaxed)), std::memory_order_release); }

 private:
  std::size_t next(std::size_t i) const { return i + 1 == slots_.size() ? 0 : i + 1; }
  std::vector<T> slots_;
  std::atomic<std::size_t> head_{0}, tail_{0};
};

// The latest value from one writer to one reader (a triple buffer): the
// writer fills back() and publish()es; take() gives the newest value
// published since the last take(), or null. Lock-free, no allocation.
template <class T>
class Mailbox {
 public:
  T& back() { return buf_[back_]; }
  void publish() { back_ = mid_.exchange(back_ | kFresh, std::memory_order_acq_rel) & 3u; }
  const T* take() {
    if (!(mid_.load(std::memory_order_acquire) & kFresh)) return nullptr;
    front_ = mid_.exchange(front_, std::memory_order_acq_rel) & 3u;
    return &buf_[front_];
  }

 private:
  static constexpr unsigned kFresh = 4u;
  T buf_[3];
  std::atomic<unsigned> mid_{1u};
  unsigned back_ = 0u, front_ = 2u;
};

enum class WorkerMode { kThread, kSynchronous };

struct OnlineConfig {
  // The real-time path (filter + EKF), as the ekf method runs it; its
  // mag_time_offset is the EKF's.
  CalibratorConfig calibrator;
  // The window beside it (frontend_chi2_gate does not apply: the EKF's
  // screening is the calibrator's).
  SmootherSettings smoother;
  bool estimate_time_offset = true;  // the window estimates δ around calibrator.mag_time_offset
  // Off: the window runs and is reported, the EKF is never changed (its
  // output is then the EKF alone's, bit for bit).
  bool hand_back = true;
  WorkerMode worker = WorkerMode::kThread;
  int queue_keyframes = 64;  // keyframes waiting for the worker at most (kThread)
  // kThread, Linux: the worker thread's nice value (0–19 without
  // privileges): above the real-time thread's, so that on contended cores
  // the scheduler gives way to the EKF.
  int worker_nice = 10;
  void validate() const;     // throws std::invalid_argument
  SmootherConfig window_config() const;
};

// The window as a companion of a Calibrator (OnlineRun, OnlineCalibrator).
class SmootherWorker : public OnlineCompanion {
 public:
  explicit SmootherWorker(const OnlineConfig& config);
  ~SmootherWorker() override;  // stops and joins the worker thread
  SmootherWorker(const SmootherWorker&) = delete;
  SmootherWorker& operator=(const SmootherWorker&) = delete;

  void after_imu(double t, const Vec3d& gyr, const Vec3d& acc, UpdateStatus s, const Calibrator& cal) override;
  void before_mag(double t, Calibrator& cal) override;
  void after_mag(double t, const Vec3d& Bp, UpdateStatus s, const Calibrator& cal) override;
  // Sends the last keyframe, waits for the worker's last solve and applies
  // it; the worker thread has ended. Later samples reach only the EKF.
  void finish(Calibrator& cal) override;
  CalibrationResult::HandBacks counts() const override;
  // The window's estimate: after finish(), or at any time in kSynchronous.
  SmootherEstimate estimate() const;
  const OnlineConfig& config() const { return config_; }

 private:
  struct HandBack {
    std::uint64_t epoch = 0;
    // Prepared on the worker: the real-time thread only installs it.
    PreparedCalibration calibration;
  };
  struct Link {  // the gyro link of dropped keyframes, to merge into the next
    bool pending = false, linked = true;
    Eigen::Quaterniond dq = Eigen::Quaterniond::Identity();
    Mat3d J_b = Mat3d::Zero();
    double dt = 0.0;
  };
  void deliver(Keyframe& kf);  // kf's storage may be exchanged with a queue slot's
  void take(const Keyframe& kf);  // worker side
  // Worker side: a solve once smoother.window_solve_every keyframes have
  // entered the started window since the last (or whatever entered, if
  // last: the log's end), and the hand-back if it passes.
  void solve_and_offer(bool last = false);
  void run();                     // the worker thread
  void stop_worker();

  OnlineConfig config_;
  SmootherConfig window_config_;
  KeyframeAssembler assembler_;
  SpscRing<Keyframe> queue_;
  Mailbox<HandBack> mailbox_;
  Link carry_;
  std::unique_ptr<WindowSolver> window_;  // worker's
  std::uint64_t epoch_ = 0;               // worker's: the window's
  std::thread thread_;
  std::atomic<bool> stop_{false};
  bool finished_ = false;
  // Real-time side.
  std::uint64_t keyframes_ = 0, dropped_ = 0, applied_ = 0, stale_ = 0, rejected_ = 0;
  // Worker side.
  std::atomic<std::uint64_t> waiting_{0}, solves_{0}, warming_{0}, offered_{0}, refused_{0}, failed_{0};
};

// The pair as one object for a navigation stack: update_imu / update_mag on
// the real-time thread (never block, lock or allocate; the worker runs
// beside), calibrate() with the EKF's current calibration.
class OnlineCalibrator {
 public:
  explicit OnlineCalibrator(const OnlineConfig& config = OnlineConfig());
  UpdateStatus update_imu(double t, const Vec3d& gyr, const Vec3d& acc);
  UpdateStatus update_mag(double t, const Vec3d& Bp);
  // W⁻¹(Bp − V) with the EKF's calibration (MagEkf::calibrate).
  Vec3d calibrate(const Vec3d& Bp) const { return cal_.ekf().calibrate(Bp); }
  // End of stream (blocks until the worker's last solve, then applies it).
  void finish() { worker_.finish(cal_); }
  const Calibrator& calibrator() const { return cal_; }
  const MagEkf& ekf() const { return cal_.ekf(); }
  CalibrationResult::HandBacks counts() const { return worker_.counts(); }
  SmootherEstimate window_estimate() const { return worker_.estimate(); }

 private:
  Calibrator cal_;
  SmootherWorker worker_;
};

}  // namespace ironcal::smoother
