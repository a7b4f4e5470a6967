// Per-sample costs of the core (Google Benchmark): the filter step, EKF
// predict, EKF magnetometer update, the whole per-sample step (filter +
// EKF, the Calibrator), and the ellipsoid fit on 1 000 and 100 000 points.
// The per-sample benchmarks replay a real log (IRONCAL_BENCH_LOG, default
// the shared BROAD trial 02: 3 min at 286 Hz, distorted with the paper's
// Table 2), continuing it with shifted time when it runs out.
//   ironcal_bench_core --benchmark_repetitions=5 --benchmark_format=json
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

#include "ironcal/calibrator.h"
#include "ironcal/ellipsoid_fit.h"
#include "ironcal/log_csv.h"
#include "ironcal/simulator.h"

namespace ironcal {
namespace {

struct Replay {
  SensorLog log;
  double duration = 0.0;
  // For the EKF-only benchmarks: the filter's dR and dt between readings,
  // and the readings, in steady state (after the start-up window).
  std::vector<Mat3d> dR;
  std::vector<double> dt;
  std::vector<Vec3d> Bp;
  EkfState steady;  // EKF state after the whole log, to start from
};

const Replay& replay() {
  static const Replay r = [] {
    Replay out;
    const char* env = std::getenv("IRONCAL_BENCH_LOG");
    const std::string path = env ? env : "../shared/data/broad/02_undisturbed_slow_rotation_B.csv";
    out.log = read_log_csv(path);
    for (std::size_t i = 0; i < out.log.size(); ++i) {
      if (out.log.has_mag[i]) out.log.mag[i] = paper_table2_W() * out.log.mag[i] + paper_table2_V();
    }
    out.duration = out.log.t.back() - out.log.t.front() + 1.0 / 286.0;
    MahonyFilter f;
    MagEkf ekf;
    Eigen::Quaterniond q_prev;
    double t_prev = 0.0;
    bool have = false;
    for (std::size_t i = 0; i < out.log.size(); ++i) {
      if (out.log.has_imu[i]) f.update(out.log.t[i], out.log.gyr[i], out.log.acc[i]);
      if (!out.log.has_mag[i] || !f.initialized() || !out.log.mag[i].allFinite()) continue;
      const Eigen::Quaterniond q = f.attitude_at(out.log.t[i]);
      if (have) {
        out.dR.push_back(MahonyFilter::delta_R(q_prev, q));
        out.dt.push_back(out.log.t[i] - t_prev);
        out.Bp.push_back(out.log.mag[i]);
        ekf.predict(out.dR.back(), out.dt.back());
      }
      ekf.update(out.log.mag[i]);
      q_prev = q;
      t_prev = out.log.t[i];
      have = true;
    }
    out.steady = ekf.state();
    std::fprintf(stderr, "replaying %s: %zu rows, %.1f s, %zu magnetometer epochs\n", path.c_str(),
                 out.log.size(), out.duration, out.Bp.size());
    return out;
  }();
  return r;
}

void BM_FilterStep(benchmark::State& state) {
  const Replay& r = replay();
  MahonyFilter f;
  std::size_t i = 0;
  double shift = 0.0;
  for (auto _ : state) {
    while (!r.log.has_imu[i]) i = (i + 1) % r.log.size();
    benchmark::DoNotOptimize(f.update(r.log.t[i] + shift, r.log.gyr[i], r.log.acc[i]));
    if (++i == r.log.size()) {
      i = 0;
      shift += r.duration;
    }
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_FilterStep);

// Predict and update each start from the steady state and are reset to it
// every 1 000 calls (amortised: a 1.3 kB copy), so the covariance stays in
// the range it has in use.
void BM_EkfPredict(benchmark::State& state) {
  const Replay& r = replay();
  MagEkf ekf;
  ekf.set_state(r.steady);
  std::size_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(ekf.predict(r.dR[k], r.dt[k]));
    if (++k % 1000 == 0) ekf.set_state(r.steady);
    if (k == r.dR.size()) k = 0;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_EkfPredict);

void BM_EkfUpdate(benchmark::State& state) {
  const Replay& r = replay();
  MagEkf ekf;
  ekf.set_state(r.steady);
  std::size_t k = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(ekf.update(r.Bp[k]));
    if (++k % 1000 == 0) ekf.set_state(r.steady);
    if (k == r.Bp.size()) k = 0;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_EkfUpdate);

void BM_EkfPredictUpdate(benchmark::State& state) {
  const Replay& r = replay();
  MagEkf ekf;
  ekf.set_state(r.steady);
  std::size_t k = 0;
  for (auto _ : state) {
    ekf.predict(r.dR[k], r.dt[k]);
    benchmark::DoNotOptimize(ekf.update(r.Bp[k]));
    if (++k == r.Bp.size()) k = 0;
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_EkfPredictUpdate);

// The whole per-sample step: one log row = an IMU sample and a magnetometer
// reading through the Calibrator (filter, dR, EKF predict and update).
void BM_WholeStep(benchmark::State& state) {
  const Replay& r = replay();
  Calibrator cal;
  std::size_t i = 0;
  double shift = 0.0;
  for (std::size_t j = 0; j < r.log.size(); ++j) {  // past the start-up window first
    if (r.log.has_imu[j]) cal.update_imu(r.log.t[j], r.log.gyr[j], r.log.acc[j]);
    if (r.log.has_mag[j]) cal.update_mag(r.log.t[j], r.log.mag[j]);
  }
  shift = r.duration;
  for (auto _ : state) {
    if (r.log.has_imu[i]) cal.update_imu(r.log.t[i] + shift, r.log.gyr[i], r.log.acc[i]);
    if (r.log.has_mag[i]) benchmark::DoNotOptimize(cal.update_mag(r.log.t[i] + shift, r.log.mag[i]));
    if (++i == r.log.size()) {
      i = 0;
      shift += r.duration;
    }
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_WholeStep);

void BM_EllipsoidFit(benchmark::State& state) {
  SimConfig c;
  c.duration = static_cast<double>(state.range(0)) / 100.0;
  const SimLog s = simulate(c);
  for (auto _ : state) benchmark::DoNotOptimize(ellipsoid_fit(s.mag, 52.6));
  state.SetItemsProcessed(state.iterations() * state.range(0));
}
BENCHMARK(BM_EllipsoidFit)->Arg(1000)->Arg(100000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace ironcal

BENCHMARK_MAIN();
