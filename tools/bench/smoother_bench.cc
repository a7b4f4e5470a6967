// Prints the smoother's speed on a real log (default: the shared BROAD trial
// 02, 3 min at 286 Hz, distorted with the paper's Table 2): the batch solve,
// and the sliding-window update (10 s window, 20 Hz keyframes) with and
// without readings attached between keyframes, all with the default options
// (no field strength, the time offset estimated). Medians over repetitions;
// run on an otherwise idle machine and compare ratios, not absolute times.
//   ironcal_bench_smoother [LOG.csv] [REPEATS]
//   ironcal_bench_smoother --sim-minutes M [REPEATS]   batch on a simulated
//       M-minute 100 Hz figure-8 log (Table 2 W, V): time, accuracy and the
//       process's peak RSS (run it alone: the peak is the whole process's).
//   ironcal_bench_smoother --latency LOG.csv [SPEED] [SECONDS] [ROUNDS]
//       the online pair's real-time side: rows replayed at SPEED × real time
//       (default 4: the worker is then busy most of the time), per-row
//       latency of the real-time calls (median, p99, p99.9, max) for the EKF
//       alone (Calibrator) and for the pair with its worker thread running,
//       in the same run, alternated ROUNDS times (default 5); over all rows
//       (the EKF's start-up window solves included) and over the rows where
//       the EKF runs recursively (after its start-up window), pooled, and
//       the median of the rounds' ratios.
//   ironcal_bench_smoother --latency LOG.csv SPEED SECONDS ROUNDS PRIORITY
//       the same with the real-time thread at SCHED_FIFO PRIORITY (1-99;
//       needs root or CAP_SYS_NICE), as a navigation stack runs it.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>

#include "ironcal/log_csv.h"
#include "ironcal/simulator.h"
#include "ironcal/smoother/online.h"
#include "ironcal/smoother/smoother.h"

using namespace ironcal;

namespace {
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}
double pct(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
}
double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // Linux: kB
}

int sim_batch(double minutes, int repeats) {
  SimConfig c;
  c.duration = 60.0 * minutes;
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  const double rss_before = peak_rss_mb();
  CalibrationOptions o;
  o.config.ekf.field_strength = c.field_strength;
  smoother::SmootherConfig sc;
  sc.estimate_time_offset = false;
  std::vector<double> total, solve;
  CalibrationResult r;
  int iterations = 0;
  for (int k = 0; k < repeats; ++k) {
    const double t0 = now();
    const smoother::SmootherRun run = smoother::calibrate_log_batch(log, o, sc);
    total.push_back(now() - t0);
    solve.push_back(run.estimate.solver.time_s);
    iterations = run.estimate.solver.iterations;
    r = run.result;
  }
  std::printf("sim batch: %.0f min at 100 Hz (%zu rows), median %.3f s total (frontend + solve + covariance), "
              "%.3f s Ceres solve (%d iterations), %d repeats; |V - V_true| %.4f uT, ||W - W_true||_F %.5f; "
              "peak RSS %.1f MB (%.1f MB before the batch, with the log)\n",
              minutes, log.size(), median(total), median(solve), iterations, repeats, (r.V - s.V).norm(),
              (r.W - s.W).norm(), peak_rss_mb(), rss_before);
  return 0;
}

// One paced replay of rows [0, n): the latency (ns) of each row's
// real-time calls. step(i) makes them.
template <typename Step, typename Recursive>
std::vector<double> paced(const SensorLog& log, std::size_t n, double speed, Step&& step, Recursive&& recursive,
                          std::vector<double>* lat_recursive) {
  std::vector<double> lat;
  lat.reserve(n);
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < n; ++i) {
    const auto due = start + std::chrono::duration<double>((log.t[i] - log.t[0]) / speed);
    while (std::chrono::steady_clock::now() < due) {
    }
    const auto t0 = std::chrono::steady_clock::now();
    step(i);
    lat.push_back(std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count());
    if (recursive()) lat_recursive->push_back(lat.back());
  }
  return lat;
}

int latency(const std::string& path, double speed, double seconds, int rounds, int fifo_priority) {
  SensorLog log = read_log_csv(path);
  std::size_t n = 0;
  while (n < log.size() && log.t[n] - log.t[0] <= seconds) ++n;
  std::printf("latency: %s, first %.0f s (%zu rows) at %.1fx real time, %d rounds\n", path.c_str(), seconds, n,
              speed, rounds);
  if (fifo_priority > 0) {
    // The real-time thread (this one, for the EKF alone and the pair alike)
    // at a real-time priority, as a navigation stack runs its estimator;
    // the pair's worker leaves that policy at its start (online.cc).
    const sched_param p{fifo_priority};
    const int err = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p);
    if (err != 0) {
      std::fprintf(stderr, "latency: SCHED_FIFO priority %d refused: %s\n", fifo_priority, std::strerror(err));
      return 1;
    }
    std::printf("real-time thread: SCHED_FIFO priority %d\n", fifo_priority);
  } else {
    std::printf("real-time thread: the normal policy\n");
  }
  std::vector<double> alone, pair, alone_rec, pair_rec;
  std::vector<std::size_t> pair_kind;  // per recursive row of the pair: 0 plain, 1 keyframe sent, 2 hand-back taken
  std::vector<double> round_p50, round_p99, round_p999;  // per round, pair / alone, recursive rows
  CalibrationResult::HandBacks last;
  for (int rep = 0; rep < rounds; ++rep) {
    std::vector<double> a_rec, p_rec;
    auto run_alone = [&] {
      Calibrator cal;
      const auto l = paced(log, n, speed, [&](std::size_t i) {
        if (log.has_imu[i]) cal.update_imu(log.t[i], log.gyr[i], log.acc[i]);
        if (log.has_mag[i]) cal.update_mag(log.t[i], log.mag[i]);
      }, [&] { return cal.ekf().initialized() && !cal.ekf().state().in_init_window; }, &a_rec);
      alone.insert(alone.end(), l.begin(), l.end());
    };
    auto run_pair = [&] {
      smoother::OnlineCalibrator oc;  // worker thread
      // Which recursive rows sent a keyframe or took a hand-back (read
      // outside the timed step).
      CalibrationResult::HandBacks before;
      const auto l = paced(log, n, speed, [&](std::size_t i) {
        if (log.has_imu[i]) oc.update_imu(log.t[i], log.gyr[i], log.acc[i]);
        if (log.has_mag[i]) oc.update_mag(log.t[i], log.mag[i]);
      }, [&] {
        const bool rec = oc.ekf().initialized() && !oc.ekf().state().in_init_window;
        const CalibrationResult::HandBacks c = oc.counts();
        const std::size_t kind = c.applied + c.stale + c.rejected > before.applied + before.stale + before.rejected
                                     ? 2
                                     : (c.keyframes + c.dropped > before.keyframes + before.dropped ? 1 : 0);
        before = c;
        if (rec) pair_kind.push_back(kind);
        return rec;
      }, &p_rec);
      oc.finish();
      pair.insert(pair.end(), l.begin(), l.end());
      last = oc.counts();
    };
    // Alternated, the order swapped each round: the machine's drift within a
    // run then falls on both sides alike.
    if (rep % 2 == 0) {
      run_alone();
      run_pair();
    } else {
      run_pair();
      run_alone();
    }
    round_p50.push_back(pct(p_rec, 0.5) / pct(a_rec, 0.5));
    round_p99.push_back(pct(p_rec, 0.99) / pct(a_rec, 0.99));
    round_p999.push_back(pct(p_rec, 0.999) / pct(a_rec, 0.999));
    alone_rec.insert(alone_rec.end(), a_rec.begin(), a_rec.end());
    pair_rec.insert(pair_rec.end(), p_rec.begin(), p_rec.end());
  }
  auto line = [](const char* what, const std::vector<double>& v) {
    std::printf("latency %s: median %.0f ns, p99 %.0f ns, p99.9 %.0f ns, max %.0f ns (%zu rows)\n", what,
                pct(v, 0.5), pct(v, 0.99), pct(v, 0.999), pct(v, 1.0), v.size());
  };
  line("ekf alone", alone);
  line("pair with worker", pair);
  line("ekf alone, recursive rows", alone_rec);
  line("pair with worker, recursive rows", pair_rec);
  const char* kinds[] = {"neither", "a keyframe sent", "a hand-back taken"};
  for (std::size_t k = 0; k < 3; ++k) {
    std::vector<double> v;
    for (std::size_t i = 0; i < pair_rec.size(); ++i) {
      if (pair_kind[i] == k) v.push_back(pair_rec[i]);
    }
    if (v.empty()) continue;
    std::printf("latency pair with worker, recursive rows with %s: median %.0f ns, p99 %.0f ns, p99.9 %.0f ns, "
                "max %.0f ns (%zu rows)\n",
                kinds[k], pct(v, 0.5), pct(v, 0.99), pct(v, 0.999), pct(v, 1.0), v.size());
  }
  std::printf("latency ratio pair/alone, recursive rows: median %.2f, p99 %.2f, p99.9 %.2f\n",
              pct(pair_rec, 0.5) / pct(alone_rec, 0.5), pct(pair_rec, 0.99) / pct(alone_rec, 0.99),
              pct(pair_rec, 0.999) / pct(alone_rec, 0.999));
  std::printf("latency ratio pair/alone, recursive rows, p99.9 per round:");
  for (double r : round_p999) std::printf(" %.2f", r);
  std::printf("\nlatency ratio pair/alone, recursive rows, median of the %d rounds' ratios: median %.2f, p99 %.2f, "
              "p99.9 %.2f\n",
              rounds, median(round_p50), median(round_p99), median(round_p999));
  std::printf("latency ratio pair/alone, all rows: median %.2f, p99 %.2f, p99.9 %.2f; last run: %llu keyframes, %llu dropped, "
              "%llu solves, %llu handed back\n",
              pct(pair, 0.5) / pct(alone, 0.5), pct(pair, 0.99) / pct(alone, 0.99), pct(pair, 0.999) / pct(alone, 0.999),
              static_cast<unsigned long long>(last.keyframes), static_cast<unsigned long long>(last.dropped),
              static_cast<unsigned long long>(last.solves), static_cast<unsigned long long>(last.applied));
  return 0;
}

int main(int argc, char** argv) {
  if (argc > 2 && std::string(argv[1]) == "--latency") {
    return latency(argv[2], argc > 3 ? std::atof(argv[3]) : 4.0, argc > 4 ? std::atof(argv[4]) : 60.0,
                   argc > 5 ? std::max(1, std::atoi(argv[5])) : 5, argc > 6 ? std::atoi(argv[6]) : 0);
  }
  if (argc > 2 && std::string(argv[1]) == "--sim-minutes") {
    return sim_batch(std::atof(argv[2]), argc > 3 ? std::atoi(argv[3]) : 3);
  }
  const std::string path = argc > 1 ? argv[1] : "../shared/data/broad/02_undisturbed_slow_rotation_B.csv";
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 3;
  SensorLog log = read_log_csv(path);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i]) log.mag[i] = paper_table2_W() * log.mag[i] + paper_table2_V();
  }
  std::printf("log %s: %zu rows, %.1f s\n", path.c_str(), log.size(), log.t.back() - log.t.front());
  // Defaults throughout, as a user's first run: no field strength, the time
  // offset estimated.
  const CalibrationOptions o;

  std::vector<double> total, solve;
  int iterations = 0;
  for (int r = 0; r < repeats; ++r) {
    const double t0 = now();
    const smoother::SmootherRun run = smoother::calibrate_log_batch(log, o, smoother::SmootherConfig());
    total.push_back(now() - t0);
    solve.push_back(run.estimate.solver.time_s);
    iterations = run.estimate.solver.iterations;
  }
  std::printf("batch (defaults, all readings, 20 Hz keyframes): median %.3f s total (frontend + solve + covariance), "
              "%.3f s Ceres solve (%d iterations), %d repeats\n", median(total), median(solve), iterations, repeats);

  const double duration = log.t.back() - log.t.front();
  Vec3d V_each = Vec3d::Zero();
  for (bool attach : {false, true}) {
    smoother::SmootherConfig c;
    c.attach_readings = attach;
    c.window_solve_every = 1;  // one solve per keyframe: each update's cost
    c.frontend = o.config;
    smoother::SlidingWindowSmoother sw(c);
    std::vector<double> per_update, per_solve;
    const double t_log = now();
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (log.has_imu[i]) sw.update_imu(log.t[i], log.gyr[i], log.acc[i]);
      if (!log.has_mag[i]) continue;
      const std::size_t before = sw.window_size();
      const double solves_before = sw.last_solve_seconds();
      const double t0 = now();
      sw.update_mag(log.t[i], log.mag[i]);
      const double dt = now() - t0;
      if (sw.window_size() != before || sw.last_solve_seconds() != solves_before) {
        per_update.push_back(dt);
        per_solve.push_back(sw.last_solve_seconds());
      }
    }
    sw.finish();
    const double whole = now() - t_log;
    std::printf("window update (10 s, 20 Hz keyframes, %s): median %.2f ms, p90 %.2f ms "
                "(of which Ceres solve median %.2f ms), %zu updates\n",
                attach ? "all readings attached" : "keyframe readings only", 1e3 * median(per_update),
                1e3 * pct(per_update, 0.9), 1e3 * median(per_solve), per_update.size());
    if (attach) {
      V_each = sw.estimate().V;
      std::printf("window over the whole log, all readings, a solve every keyframe: %.2f s for %.1f s of log "
                  "(%.1fx real time)\n", whole, duration, duration / whole);
    }
  }
  // The default: a solve every window_solve_every keyframes; the same
  // streaming loop, its final V against the solve-every-keyframe run's.
  {
    smoother::SmootherConfig c;
    c.frontend = o.config;
    std::vector<double> times;
    Vec3d V = Vec3d::Zero();
    for (int r = 0; r < repeats; ++r) {
      smoother::SlidingWindowSmoother sw(c);
      const double t0 = now();
      for (std::size_t i = 0; i < log.size(); ++i) {
        if (log.has_imu[i]) sw.update_imu(log.t[i], log.gyr[i], log.acc[i]);
        if (log.has_mag[i]) sw.update_mag(log.t[i], log.mag[i]);
      }
      sw.finish();
      times.push_back(now() - t0);
      V = sw.estimate().V;
    }
    std::printf("window over the whole log, all readings, a solve every %d keyframes (default): median %.2f s "
                "for %.1f s of log (%.1fx real time), |V - V(every keyframe)| %.4f uT, %d repeats\n",
                c.window_solve_every, median(times), duration, duration / median(times), (V - V_each).norm(),
                repeats);
  }
  return 0;
}
